"""The grid that chose the guarded objective's box and floor (README, "Reproducing Padmini & Shankar").

Not a test; run it to reproduce the candidate table: `.venv/bin/python -m tests.model.measure_guard_grid
[--frida ../shared/data/frida]` (about 40 s a pair on one thread). For 16 FRIDA pairs (all four fogs)
and every (W_d, ω, t0) of the grid: the restored frame's FADE, its mean BT.601 luma over the input's and
its newly saturated share (what the guarded objective reads, model/objectives.py) and PSNR against the
clear image; then, for each candidate objective, each pair's best grid point, with SSIM there, and the
means over the pairs.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

from fogsight.export.evaluation.paper import fog_density, restore
from fogsight.model import fitness
from fogsight.model.dehaze import frame_to_image
from fogsight.model.fade import FadeDensity
from fogsight.model.modules import Dehaze
from fogsight.model.objectives import _LUMA, guard_stats
from fogsight.model.quality import psnr, ssim
from fogsight.runtime.images import read_image
from fogsight.runtime.params import DehazeParams

PAIRS = (
    "M080-000001 U080-000001 K080-000002 L080-000003 M080-000005 U080-000006 K080-000007 L080-000008 "
    "M080-000010 U080-000011 K080-000012 L080-000013 M080-000014 U080-000016 K080-000017 L080-000018"
).split()
WD = np.array([0, 0.1, 0.2, 0.3, 0.4, 0.5])
OMEGA = np.array([0.3, 0.4, 0.5, 0.55, 0.6, 0.65, 0.7, 0.75, 0.8, 0.85, 0.9, 0.95, 0.99])
T0 = np.array([1e-4, 0.05, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.85, 1.0])
# label: (brightness floor, W_d upper bound, t0 upper bound, saturation weight, brightness from W_d = 0)
CANDIDATES = {
    "full box, floor 0.85 (previous)": (0.85, 0.5, 1.0, 2.0, False),
    "full box, brightness at W_d = 0, floor 0.80": (0.80, 0.5, 1.0, 2.0, True),
    "W_d = 0, floor 0.80": (0.80, 0.0, 1.0, 2.0, False),
    "W_d <= 0.1, floor 0.80": (0.80, 0.1, 1.0, 2.0, False),
    "t0 <= 0.1, floor 0.76": (0.76, 0.5, 0.1, 2.0, False),
    "W_d = 0, t0 <= 0.3, floor 0.80": (0.80, 0.0, 0.3, 2.0, False),
    "W_d <= 0.1, t0 <= 0.1, floor 0.74": (0.74, 0.1, 0.1, 2.0, False),
    "W_d <= 0.1, t0 <= 0.1, floor 0.76 (chosen)": (0.76, 0.1, 0.1, 2.0, False),
    "W_d <= 0.1, t0 <= 0.1, floor 0.78": (0.78, 0.1, 0.1, 2.0, False),
    "W_d <= 0.1, t0 <= 0.1, floor 0.76, saturation 10": (0.76, 0.1, 0.1, 10.0, False),
}
DARK_WEIGHT = 30.0


def grid(frame: np.ndarray, clear: np.ndarray, dehaze: Dehaze, fade: FadeDensity) -> dict[str, np.ndarray]:
    """FADE, luma ratio, newly saturated share and PSNR at every grid point, each (W_d, ω, t0)."""
    image = frame_to_image(torch.from_numpy(frame))
    planes = np.ascontiguousarray(frame.transpose(2, 0, 1))
    total = planes.sum(axis=0, dtype=np.uint16)
    saturated_input = (total == 0) | (total == 765)
    pixels = frame.shape[0] * frame.shape[1]
    input_luma = planes.reshape(3, -1).sum(axis=1) @ _LUMA / pixels
    w_d, omega = (torch.tensor(v.ravel(), dtype=torch.float32) for v in np.meshgrid(WD, OMEGA, indexing="ij"))
    with torch.no_grad():
        transmission, light, _ = dehaze.transmission(image, w_d, omega)
    shape = (len(WD) * len(OMEGA), len(T0))
    out = {key: np.zeros(shape) for key in ("fade", "luma", "saturated", "psnr")}
    for k, t0 in enumerate(T0):
        levels = fitness.restored_levels(image, transmission, light, torch.full((len(w_d),), float(t0)))
        out["fade"][:, k] = fitness.fog_density_of_levels(levels, fade.fade_parameters()).numpy()
        sums, newly = guard_stats(levels, saturated_input)
        out["luma"][:, k] = (sums @ _LUMA / pixels) / input_luma
        out["saturated"][:, k] = newly / pixels
        out["psnr"][:, k] = [psnr(clear, level.transpose(1, 2, 0)) for level in levels]
    return {key: value.reshape(len(WD), len(OMEGA), len(T0)) for key, value in out.items()}


def best_point(values: dict[str, np.ndarray], candidate: tuple) -> tuple[int, int, int]:
    floor, wd_max, t0_max, saturation_weight, from_wd0 = candidate
    luma = np.broadcast_to(values["luma"][:1], values["luma"].shape) if from_wd0 else values["luma"]
    cost = (
        values["fade"] + DARK_WEIGHT * np.maximum(0.0, floor - luma) + saturation_weight * values["saturated"]
    )
    cost = np.where((WD[:, None, None] <= wd_max + 1e-9) & (T0[None, None, :] <= t0_max + 1e-9), cost, np.inf)
    return np.unravel_index(np.argmin(cost), cost.shape)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frida", default="../shared/data/frida")
    parser.add_argument("--pairs", type=int, default=len(PAIRS), help="the first N of the 16 pairs")
    args = parser.parse_args()
    frida, pairs = Path(args.frida), PAIRS[: args.pairs]
    fitness.load()
    dehaze, fade = Dehaze(), FadeDensity()
    rows: dict[str, list[tuple[float, float, float]]] = {label: [] for label in CANDIDATES}
    inputs, defaults = [], []
    for name in pairs:
        fog, number = name.split("-")
        frame = read_image(frida / f"hazy_{fog}" / f"{name}.png")
        clear = read_image(frida / "clear" / f"LIma-{number}.png")
        values, input_fade = grid(frame, clear, dehaze, fade), fog_density(frame, fade)
        inputs.append((psnr(clear, frame), ssim(clear, frame)))
        default = restore(frame, DehazeParams(), dehaze)
        defaults.append((psnr(clear, default), ssim(clear, default), fog_density(default, fade) / input_fade))
        for label, candidate in CANDIDATES.items():
            i, j, k = best_point(values, candidate)
            restored = restore(frame, DehazeParams(float(WD[i]), float(OMEGA[j]), float(T0[k])), dehaze)
            rows[label].append(
                (values["psnr"][i, j, k], ssim(clear, restored), values["fade"][i, j, k] / input_fade)
            )
        print(f"{name} done", flush=True)
    print(f"\n{len(pairs)} pairs; input PSNR, SSIM" + "".join(f"{v:>9.3f}" for v in np.mean(inputs, axis=0)))
    print(f"{'defaults':<52}" + "".join(f"{v:>9.3f}" for v in np.mean(defaults, axis=0)))
    print(f"{'candidate (each pair best grid point)':<52}{'PSNR':>9}{'SSIM':>9}{'FADE/in':>9}")
    for label, values in rows.items():
        print(f"{label:<52}" + "".join(f"{v:>9.3f}" for v in np.mean(values, axis=0)))


if __name__ == "__main__":
    main()
