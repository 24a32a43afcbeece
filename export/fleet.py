"""Fleet drives and per-image host work, spread over Ray workers or run in this process.

`map_items(fn, items, ray=...)` is the engine: one Ray task of one CPU per item on a local Ray (this
machine's cores) or on a cluster given by its address; without ``ray`` the items run here, one after
the other, through the same function, so both give the same results. A task whose worker process
dies is run again by Ray; the functions it runs write nothing themselves, so a retried item is done
once. Ray (the ``fleet`` extra) is imported only when asked for.

``fogsight batch`` runs every drive through the per-frame pipeline (`FogPipeline` inside the app
loop's `PhoneApp`, every frame in order, no camera clock), writes each drive's JSON Lines records
atomically (a temporary file renamed into place: a file that is there is complete), a fleet summary
table and a plot of each drive's visibility over time. ``fogsight tune --per-image --ray`` spreads the
images of a per-image tuning over the workers.
"""

from __future__ import annotations

import contextlib
import csv
import hashlib
import importlib.util
import io
import itertools
import json
import math
import os
import sys
import tempfile
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from fogsight.mobile_stub.app import PhoneApp, StatusLine, camera_for, parse_friction
from fogsight.mobile_stub.sources import open_source
from fogsight.runtime.advisory import FogCategory
from fogsight.runtime.camera import load_camera
from fogsight.runtime.errors import FogsightError
from fogsight.runtime.models import pipeline_models
from fogsight.runtime.params import DehazeParams, load_params
from fogsight.runtime.pipeline import FogPipeline
from fogsight.runtime.session import first_line, share_sessions

LOCAL = "local"  # --ray without an address: a Ray started on this machine
RETRIES = 3  # runs of a task again after its worker process died
_NOTHING = object()
CLASSES = tuple(category.value for category in FogCategory)


# ---------------------------------------------------------------- the engine


def connect(address: str = LOCAL, workers: int | None = None):
    """The ray module, connected: to the running Ray of this process, else to a new local one with
    ``workers`` CPUs (default all cores), else to the cluster at ``address``."""
    try:
        import ray
    except ModuleNotFoundError:
        raise FogsightError("--ray needs the fleet extra (ray): pip install 'fogsight[fleet]'") from None
    if not ray.is_initialized():
        options = {"include_dashboard": False, "logging_level": "ERROR", "log_to_driver": False}
        try:
            if address == LOCAL:
                ray.init(num_cpus=workers or os.cpu_count() or 1, **options)
            else:
                ray.init(address=address, **options)
        except (ConnectionError, RuntimeError, ValueError) as error:
            raise FogsightError(f"cannot start or join Ray at {address}: {first_line(error)}") from None
    return ray


def in_processes(ray: str | None, workers: int | None) -> bool:
    """Whether `map_items` runs the items in local processes: no Ray, more than one worker."""
    return ray is None and workers is not None and workers > 1


def where(ray: str | None, workers: int | None) -> str:
    """Where `map_items` runs the items, for a message."""
    if ray is not None:
        return f"Ray ({ray})"
    return f"{workers} local processes" if in_processes(ray, workers) else "this process"


def _call(fn: Callable, item: Any, shared: Any = _NOTHING) -> Any:
    return fn(item) if shared is _NOTHING else fn(item, shared)


def map_items(
    fn: Callable,
    items: Iterable,
    *,
    ray: str | None = None,
    workers: int | None = None,
    shared: Any = _NOTHING,
    on_result: Callable[[int, Any], None] | None = None,
    max_in_flight: int | None = None,
    errors: str = "raise",
) -> list:
    """``fn(item)`` — or ``fn(item, shared)`` — for every item; the results in the items' order.

    ray: None runs here, item after item, or with ``workers`` > 1 in that many processes of this
        machine (no Ray needed; a worker that dies is not retried); "local" a Ray on this machine
        with ``workers`` CPUs (default all cores); anything else is the address of a Ray cluster
        ("auto", "ray://head:10001").
        Each item is a task of one CPU; one whose worker process dies runs again (up to 3 times), so
        ``fn`` must write nothing, or only atomically. ``fn`` must be importable (a module's function).
    shared: one object every call receives (put into Ray's object store once, e.g. the model files).
    on_result(index, result): called here as each item finishes, in the order they finish.
    max_in_flight: on Ray, at most this many items submitted at a time (default: all at once).
    errors: "raise" — the first failure is raised (a FogsightError as one, in one line) and the rest
        cancelled; "return" — a failed item's result is a FogsightError saying why, the others go on.
    """
    if workers is not None and workers < 1:
        raise FogsightError(f"--workers must be at least 1 (got {workers})")
    items = list(items)
    results: list = [None] * len(items)

    def finish(index: int, result: Any) -> None:
        results[index] = result
        if on_result:
            on_result(index, result)

    if in_processes(ray, workers):
        return _map_in_processes(fn, items, workers, shared, finish, errors, results)
    if ray is None:
        for index, item in enumerate(items):
            try:
                result = _call(fn, item, shared)
            except Exception as error:
                if errors == "raise":
                    raise
                result = _one_line(error)
            finish(index, result)
        return results
    module = connect(ray, workers)
    remote = module.remote(num_cpus=1, max_retries=RETRIES)(_call)
    extra = () if shared is _NOTHING else (module.put(shared),)
    queue = iter(enumerate(items))
    pending: dict = {}

    def submit() -> None:
        for index, item in queue:
            pending[remote.remote(fn, item, *extra)] = index
            if max_in_flight and len(pending) >= max_in_flight:
                return

    try:
        submit()
        while pending:
            done, _ = module.wait(list(pending), num_returns=1)
            index = pending.pop(done[0])
            try:
                result = _get(module, done[0])
            except Exception as error:
                if errors == "raise":
                    raise
                result = _one_line(error)
            finish(index, result)
            submit()
    finally:
        for ref in pending:  # Ctrl-C or a failure: what still runs is stopped
            module.cancel(ref, force=True)
    return results


def _map_in_processes(fn, items, workers, shared, finish, errors, results) -> list:
    """`map_items` over ``workers`` local processes (spawned: the workers start clean of this
    process's threads and sessions)."""
    import concurrent.futures
    import multiprocessing

    context = multiprocessing.get_context("spawn")
    with concurrent.futures.ProcessPoolExecutor(workers, mp_context=context) as pool:
        extra = () if shared is _NOTHING else (shared,)  # the sentinel would not survive pickling
        futures = {pool.submit(_call, fn, item, *extra): index for index, item in enumerate(items)}
        try:
            for future in concurrent.futures.as_completed(futures):
                try:
                    result = future.result()
                except concurrent.futures.process.BrokenProcessPool as error:
                    raise FogsightError(f"a worker process died: {first_line(error)}") from None
                except Exception as error:
                    if errors == "raise":
                        raise
                    result = _one_line(error)
                finish(futures[future], result)
        finally:
            for future in futures:  # Ctrl-C or a failure: what has not started is dropped
                future.cancel()
    return results


def _get(ray, ref) -> Any:
    """A task's result. Its FogsightError comes back as one here; another error as the task's own
    (a bug shows its traceback); a worker lost on every try as a FogsightError."""
    try:
        return ray.get(ref)
    except ray.exceptions.RayTaskError as error:
        cause = getattr(error, "cause", None)
        if isinstance(cause, KeyboardInterrupt):
            raise KeyboardInterrupt from None
        if isinstance(cause, FogsightError):
            raise FogsightError(str(cause)) from None
        raise
    except ray.exceptions.RayError as error:  # the worker died on every try, the node went away
        raise FogsightError(f"{type(error).__name__}: {first_line(error)}") from None


def _one_line(error: Exception) -> FogsightError:
    """A failed item's result with errors="return"."""
    if isinstance(error, FogsightError):
        return error
    cause = getattr(error, "cause", None) or error  # a RayTaskError carries the task's exception
    return FogsightError(f"{type(cause).__name__}: {first_line(cause)}")


# ---------------------------------------------------------------- drives


@dataclass(frozen=True)
class Drive:
    name: str  # the stem of its outputs, unique in the batch
    spec: str  # the video file or image folder


@dataclass(frozen=True)
class DriveSettings:
    """What every drive of a batch shares: sent to each worker once."""

    models: dict  # graph → its file here, or (sha256, bytes) for workers elsewhere
    camera: str | None = None  # camera.toml for all drives (default: each folder's)
    params: DehazeParams | None = None
    fade_every: int = 25  # FADE of the dehazed view every N frames (0 never)
    friction: float | str = "wet"
    fps: float | None = None  # frame rate of image folders (default 25)


@dataclass
class DriveResult:
    drive: Drive
    records: list[dict] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    error: str | None = None
    compute_s: float = 0.0  # the drive's wall time in the worker
    cpu_s: float = 0.0  # the CPU time the worker spent on it (all its threads)
    resumed: bool = False  # read back from an earlier batch's output


def list_drives(sources: Iterable[str]) -> list[Drive]:
    """The drives named on the command line; a .txt file lists drives one a line (# comments; paths
    relative to the file). Output names are the files' stems, made unique by -2, -3, … in order."""
    specs: list[str] = []
    for source in sources:
        path = Path(source)
        if path.suffix.lower() == ".txt" and path.is_file():
            for line in path.read_text(encoding="utf-8").splitlines():
                line = line.strip()
                if line and not line.startswith("#"):
                    listed = Path(line)
                    specs.append(str(listed if listed.is_absolute() else path.parent / listed))
        else:
            specs.append(source)
    if not specs:
        raise FogsightError("no drives: the lists given are empty")
    drives, taken = [], set()
    for spec in specs:
        path = Path(spec)
        stem = (path.stem if path.suffix else path.name) or path.resolve().name or "drive"
        name, n = stem, 1
        while name in taken:
            n += 1
            name = f"{stem}-{n}"
        taken.add(name)
        drives.append(Drive(name, spec))
    return drives


def model_files(paths: dict[str, Path], remote: bool) -> dict:
    """The models for the workers: their paths here, or their bytes (with a hash) for a Ray cluster,
    whose nodes need not see this machine's files."""
    if not remote:
        return {graph: str(path) for graph, path in paths.items()}
    files = {}
    for graph, path in paths.items():
        data = Path(path).read_bytes()
        files[graph] = (hashlib.sha256(data).hexdigest(), data)
    return files


def local_models(models: dict) -> dict[str, str]:
    """A worker's model files: the paths as sent, or the bytes written once to its temporary folder."""
    paths = {}
    for graph, model in models.items():
        if isinstance(model, str):
            paths[graph] = model
            continue
        digest, data = model
        path = Path(tempfile.gettempdir()) / "fogsight-fleet" / f"{graph}-{digest[:16]}.onnx"
        if not path.is_file():
            path.parent.mkdir(parents=True, exist_ok=True)
            write_atomic(path, data)
        paths[graph] = str(path)
    return paths


def process_drive(drive: Drive, settings: DriveSettings) -> DriveResult:
    """One drive through the app loop, every frame in order; its records, or why it could not run.
    Writes nothing, so running it again (a retried task) gives the same result."""
    started, cpu = time.perf_counter(), time.process_time()
    share_sessions()  # the worker's next drives reuse the sessions
    result = DriveResult(drive)
    try:
        result.records, result.notes = _run_drive(drive.spec, settings)
    except FogsightError as error:
        result.error = str(error)
    result.compute_s = time.perf_counter() - started
    result.cpu_s = time.process_time() - cpu
    return result


def _run_drive(spec: str, settings: DriveSettings) -> tuple[list[dict], list[str]]:
    camera = load_camera(settings.camera) if settings.camera else None
    source = open_source(spec, camera, settings.fps)
    try:
        with contextlib.redirect_stderr(io.StringIO()):  # camera_for names the folder's camera.toml
            camera = camera or camera_for(spec, None)
    except FogsightError:
        source.close()
        raise
    models = local_models(settings.models)
    pipeline = FogPipeline(
        camera,
        models["visibility"],
        threads=1,
        dehaze_model=models.get("dehaze"),
        fade_model=models.get("fade"),
        params=settings.params,
        fade_every=max(1, settings.fade_every),
        fps=source.fps,
        friction=settings.friction,
    )
    records: list[dict] = []
    summary = PhoneApp(pipeline, on_frame=lambda r: records.append(r.record.to_dict())).run(source)
    if summary.interrupted:  # the app loop ends cleanly on Ctrl-C; a batch drops the partial drive
        raise KeyboardInterrupt
    return records, source.notes


def write_atomic(path: Path, data: str | bytes) -> None:
    """Write ``path`` so that it is either absent or complete: a temporary file, synced, renamed."""
    path = Path(path)
    temporary = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with temporary.open("wb") as file:
            file.write(data.encode("utf-8") if isinstance(data, str) else data)
            file.flush()
            os.fsync(file.fileno())
        os.replace(temporary, path)
    except OSError as error:
        raise FogsightError(f"{path}: cannot write ({error.strerror or error})") from None
    finally:
        temporary.unlink(missing_ok=True)


def jsonl_text(records: list[dict]) -> str:
    """Records as `fogsight run --jsonl` writes them."""
    return "".join(json.dumps(record, ensure_ascii=False) + "\n" for record in records)


def read_records(path: Path) -> list[dict] | None:
    """The records of a drive written before (--resume); None when there is no such file or it is not
    a drive's records (a file written by a batch is complete: it was renamed into place)."""
    try:
        records = [json.loads(line) for line in path.read_text(encoding="utf-8").splitlines()]
    except (OSError, ValueError):
        return None
    complete = records and all(isinstance(r, dict) and "frame" in r and "t" in r for r in records)
    return records if complete else None


# ---------------------------------------------------------------- the fleet summary


SUMMARY_COLUMNS = (
    "drive",
    "source",
    "frames",
    "minutes",
    *(f"min_{name}" for name in CLASSES),
    "lowest_visibility_m",
    "lowest_at_s",
    "no_estimate",
    "bad_frames",
    "error",
    "notes",
)


def frame_durations(records: list[dict]) -> list[float]:
    """Each record's share of the drive in seconds: the time to the next frame (the last frame as the
    one before it; a drive of one frame has no duration)."""
    times = [record["t"] for record in records]
    steps = [b - a for a, b in itertools.pairwise(times)]
    return [*steps, steps[-1]] if steps else [0.0] * len(times)


def summary_row(result: DriveResult) -> dict:
    """One drive's line of the fleet summary."""
    records = result.records
    minutes = dict.fromkeys(CLASSES, 0.0)
    for record, seconds in zip(records, frame_durations(records), strict=True):
        minutes[record["category"]] += seconds / 60.0
    shown = [(r["visibility_m"], r["t"]) for r in records if r.get("visibility_m") is not None]
    lowest = min(shown, default=(None, None))
    return {
        "drive": result.drive.name,
        "source": result.drive.spec,
        "frames": len(records),
        "minutes": round(sum(minutes.values()), 4),
        **{f"min_{name}": round(value, 4) for name, value in minutes.items()},
        "lowest_visibility_m": lowest[0],
        "lowest_at_s": lowest[1],
        "no_estimate": sum(r["status"] == "no_estimate" for r in records),
        "bad_frames": sum(r["status"] == "bad_frame" for r in records),
        "error": result.error or "",
        "notes": "; ".join(result.notes),
    }


def write_summary(rows: list[dict], out: Path) -> list[Path]:
    """summary.csv (and summary.parquet where pyarrow is installed), each written atomically."""
    text = io.StringIO()
    writer = csv.DictWriter(text, SUMMARY_COLUMNS, lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    written = [out / "summary.csv"]
    write_atomic(written[0], text.getvalue())
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ModuleNotFoundError:
        return written
    sink = pa.BufferOutputStream()
    pq.write_table(pa.Table.from_pylist(rows), sink)
    written.append(out / "summary.parquet")
    write_atomic(written[1], sink.getvalue().to_pybytes())
    return written


def has_matplotlib() -> bool:
    """The plot needs matplotlib (the host extra); a batch on the base and fleet extras goes without."""
    return importlib.util.find_spec("matplotlib") is not None


def plot_visibility(results: list[DriveResult], path: Path) -> Path | None:
    """Each drive's shown visibility over time (log scale, the class bounds dotted); needs matplotlib."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axes = plt.subplots(figsize=(8, 4), dpi=110)
    for result in results:
        t = [r["t"] / 60.0 for r in result.records]
        visibility = [math.nan if r["visibility_m"] is None else r["visibility_m"] for r in result.records]
        axes.plot(t, visibility, linewidth=1, label=result.drive.name)
    for bound in (50, 100, 300, 1000):
        axes.axhline(bound, color="grey", linestyle=":", linewidth=0.8)
    axes.set_yscale("log")
    axes.set_xlabel("time in the drive (min)")
    axes.set_ylabel("visibility shown (m)")
    axes.set_title(f"{len(results)} drives; gaps: no fog or beyond the resolved range", fontsize=9)
    if len(results) <= 12:
        axes.legend(fontsize=7)
    axes.grid(alpha=0.3)
    figure.tight_layout()
    write_atomic(path, _png(figure))
    plt.close(figure)
    return path


def _png(figure) -> bytes:
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png")
    return buffer.getvalue()


# ---------------------------------------------------------------- the batch


@dataclass
class Batch:
    results: list[DriveResult]  # the drives done (this run or before), in the drives' order
    wall_s: float
    interrupted: bool = False

    @property
    def failed(self) -> list[DriveResult]:
        return [r for r in self.results if r.error]


def run_batch(
    drives: list[Drive],
    out: Path,
    settings: DriveSettings,
    *,
    ray: str | None = None,
    workers: int | None = None,
    resume: bool = False,
    max_in_flight: int | None = None,
    progress: Callable[[DriveResult, int, int], None] | None = None,
    drive_fn: Callable = process_drive,
) -> Batch:
    """Every drive through ``drive_fn`` (on Ray with ``ray``); each one's records written to
    ``out/<name>.jsonl`` as it finishes. With ``resume`` a drive whose file is there is read back
    instead. Ctrl-C stops the batch: the files written stay, the batch says it was interrupted."""
    out.mkdir(parents=True, exist_ok=True)
    done: dict[int, DriveResult] = {}
    todo = []
    for index, drive in enumerate(drives):
        records = read_records(out / f"{drive.name}.jsonl") if resume else None
        if records is not None:
            done[index] = DriveResult(drive, records, resumed=True)
        else:
            todo.append(index)
    if ray is not None and todo:
        connect(ray, workers)  # Ray's start-up is not the batch's time
    started = time.perf_counter()

    def finished(position: int, result: DriveResult | FogsightError) -> None:
        index = todo[position]
        if isinstance(result, FogsightError):  # the worker died on every try
            result = DriveResult(drives[index], error=f"failed: {result}")
        if not result.error:
            write_atomic(out / f"{result.drive.name}.jsonl", jsonl_text(result.records))
        done[index] = result
        if progress:
            progress(result, len(done), len(drives))

    interrupted = False
    try:
        map_items(
            drive_fn,
            [drives[i] for i in todo],
            ray=ray,
            workers=workers,
            shared=settings,
            on_result=finished,
            max_in_flight=max_in_flight,
            errors="return",
        )
    except KeyboardInterrupt:
        interrupted = True
    wall = time.perf_counter() - started
    return Batch([done[i] for i in sorted(done)], wall, interrupted)


class BatchProgress:
    """One status line for the batch on a terminal (drives and frames done, fps); a line per drive
    otherwise."""

    def __init__(self, stream=sys.stderr):
        self.status = StatusLine(stream)
        self.stream = stream
        self.started = time.perf_counter()
        self.frames = self.failed = 0

    def __call__(self, result: DriveResult, done: int, total: int) -> None:
        if not result.resumed:
            self.frames += len(result.records)
        self.failed += bool(result.error)
        wall = time.perf_counter() - self.started
        fps = self.frames / wall if wall > 0 else 0.0
        line = (
            f"drives {done}/{total} ({self.failed} failed) | frames {self.frames} | {fps:.1f} fps"
            f" | {wall:.0f} s"
        )
        if result.error:
            self.status.clear()
            print(f"failed: {result.error}", file=self.stream)
        if self.status.live:
            self.status.show(line, force=True)
        elif not result.error:
            how = "read back" if result.resumed else f"{result.compute_s:.1f} s"
            print(f"{line} | {result.drive.name}: {len(result.records)} frames ({how})", file=self.stream)

    def close(self) -> None:
        self.status.clear()


def summary_table(rows: list[dict]) -> str:
    """The fleet summary for the terminal."""
    head = f"{'drive':<20} {'frames':>7} {'min':>7} " + " ".join(f"{c[:9]:>9}" for c in CLASSES)
    head += f" {'lowest m':>9} {'at s':>8} {'no est':>6} {'bad':>5}  error"
    lines = [head]
    for row in rows:
        lowest = row["lowest_visibility_m"]
        at = row["lowest_at_s"]
        line = f"{row['drive'][:20]:<20} {row['frames']:>7} {row['minutes']:>7.2f} "
        line += " ".join(f"{row[f'min_{c}']:>9.2f}" for c in CLASSES)
        line += f" {'-' if lowest is None else f'{lowest:.1f}':>9} {'-' if at is None else f'{at:.2f}':>8}"
        line += f" {row['no_estimate']:>6} {row['bad_frames']:>5}  {row['error']}"
        lines.append(line)
    return "\n".join(lines)


def batch_settings(
    *,
    camera: str | None = None,
    dehaze: bool = False,
    params: str | None = None,
    fps: float | None = None,
    fade_every: int = 25,
    friction: str = "wet",
    model: str | None = None,
    dehaze_model: str | None = None,
    fade_model: str | None = None,
    ray: str | None = None,
) -> DriveSettings:
    """The settings of `fogsight batch`: the models resolved once, here."""
    if fade_every < 0:
        raise FogsightError(f"--fade-every must be >= 0 (got {fade_every})")
    paths = pipeline_models(dehaze, fade_every, model, dehaze_model, fade_model)
    remote = ray is not None and ray != LOCAL
    settings = DriveSettings(
        model_files(paths, remote),
        camera=camera,
        params=load_params(params) if params else None,
        fade_every=fade_every,
        friction=parse_friction(friction),
        fps=fps,
    )
    if camera:
        load_camera(camera)  # a broken camera.toml is one error, not one per drive
    return settings


def batch_drives(
    sources: list[str],
    out: str | Path,
    *,
    resume: bool = False,
    ray: str | None = None,
    workers: int | None = None,
    **pipeline,
) -> int:
    """``fogsight batch SOURCE... --out DIR``: 0 when every drive ran, 2 when one failed, 130 on Ctrl-C.

    ``pipeline``: the keyword arguments of `batch_settings` (camera, dehaze, params, fps, fade_every,
    friction and the model files)."""
    if workers is not None and workers < 1:
        raise FogsightError(f"--workers must be at least 1 (got {workers})")
    drives = list_drives(sources)
    settings = batch_settings(ray=ray, **pipeline)
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise FogsightError(f"{out}: exists and is not a folder")
    if ray is not None:
        connect(ray, workers)  # before the clock starts: Ray takes seconds to come up
    print(f"{len(drives)} drives on {where(ray, workers)}; records into {out}", file=sys.stderr)
    progress = BatchProgress()
    try:
        batch = run_batch(drives, out, settings, ray=ray, workers=workers, resume=resume, progress=progress)
    finally:
        progress.close()
    rows = [summary_row(result) for result in batch.results]
    written = write_summary(rows, out)
    plot, plotted = None, [r for r in batch.results if r.records]
    if plotted and not has_matplotlib():
        print("note: no visibility plot: it needs matplotlib (pip install 'fogsight[host]')", file=sys.stderr)
    elif plotted:
        plot = plot_visibility(plotted, out / "visibility.png")
    print(summary_table(rows))
    noted = sum(bool(result.notes) for result in batch.results)
    if noted:
        print(f"note: {noted} drives have notes (the notes column of {written[0]})", file=sys.stderr)
    frames = sum(len(r.records) for r in batch.results if not r.resumed)
    print(
        f"{len(batch.results) - len(batch.failed)} of {len(drives)} drives done, {len(batch.failed)} failed; "
        f"{frames} frames in {batch.wall_s:.1f} s ({frames / batch.wall_s if batch.wall_s else 0:.1f} fps)"
        + ("; stopped by Ctrl-C" if batch.interrupted else "")
    )
    print("wrote " + ", ".join(str(p) for p in [*written, *([plot] if plot else [])]))
    if batch.interrupted:
        return 130
    return 2 if batch.failed else 0


# ---------------------------------------------------------------- host work


def tune_files(
    *, ray: str | None = None, workers: int | None = None, per_image: bool = False, **options
) -> int:
    """``fogsight tune``: with ``per_image`` and ``ray`` the images are tuned on the Ray workers, with
    ``workers`` > 1 and no ``ray`` in that many local processes; ``options``: the other keyword
    arguments of `fogsight.model.tuning.tune_files`."""
    from fogsight.model import tuning

    if ray is None and not in_processes(ray, workers):
        return tuning.tune_files(per_image=per_image, **options)
    if not per_image:
        raise FogsightError(
            "--ray and --workers spread the images of --per-image over the workers: add --per-image"
        )

    def mapper(fn, jobs):
        return map_items(fn, jobs, ray=ray, workers=workers)

    return tuning.tune_files(per_image=True, map_items=mapper, **options)
