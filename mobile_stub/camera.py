"""The phone's camera: frames arrive on the camera's own clock, whether the app is ready or not.

`SimulatedCamera` reads a frame source in a thread and delivers frame i at ``i / fps`` seconds after
`start` into a one-frame slot. The app takes the newest frame when it is ready; a frame still in the
slot when the next one arrives is dropped and counted, as a phone camera pipeline does when the
consumer falls behind. Frames the source cannot decode are delivered too (with their error), so the
app writes a record for them.
"""

from __future__ import annotations

import itertools
import threading
import time
from dataclasses import dataclass

from fogsight.runtime.sources import FrameSource, SourceFrame


@dataclass(frozen=True)
class Delivery:
    """A frame taken from the camera: the frame, when it arrived (perf_counter s), and how many
    frames were dropped since the app last took one."""

    frame: SourceFrame
    arrived: float
    dropped: int


class SimulatedCamera:
    """Delivers ``source``'s frames at ``fps`` (default the source's) on a clock of its own; with
    ``limit``, only its first ``limit`` frames."""

    def __init__(self, source: FrameSource, fps: float | None = None, limit: int | None = None):
        self.source = source
        self.limit = limit
        self.fps = float(fps or source.fps)
        self.delivered = 0  # frames that reached the slot
        self.dropped = 0  # frames overwritten before the app took them
        self.error: BaseException | None = None  # what stopped the reader, if anything did
        self._slot: Delivery | None = None
        self._dropped_since_take = 0
        self._ended = False
        self._stop = threading.Event()
        self._ready = threading.Condition()
        self._thread = threading.Thread(target=self._deliver, name="camera", daemon=True)

    def start(self) -> SimulatedCamera:
        self._started = time.perf_counter()
        self._thread.start()
        return self

    def _deliver(self) -> None:
        try:
            for i, frame in enumerate(itertools.islice(self.source, self.limit)):
                due = self._started + i / self.fps
                # Sleep in short steps so that stop() is honoured quickly.
                while not self._stop.is_set() and (wait := due - time.perf_counter()) > 0:
                    self._stop.wait(min(wait, 0.05))
                if self._stop.is_set():
                    break
                with self._ready:
                    if self._slot is not None:
                        self.dropped += 1
                        self._dropped_since_take += 1
                    self._slot = Delivery(frame, time.perf_counter(), 0)
                    self.delivered += 1
                    self._ready.notify()
        except BaseException as error:  # a source failing mid-stream ends the drive, said at the end
            self.error = error
        finally:
            self.source.close()
            with self._ready:
                self._ended = True
                self._ready.notify_all()

    def take(self, timeout: float | None = None) -> Delivery | None:
        """The newest frame (waiting for one to arrive); None once the source has ended and every
        delivered frame has been taken, or after ``timeout`` seconds without a frame."""
        with self._ready:
            if not self._ready.wait_for(lambda: self._slot is not None or self._ended, timeout):
                return None
            if self._slot is None:
                return None
            taken = Delivery(self._slot.frame, self._slot.arrived, self._dropped_since_take)
            self._slot, self._dropped_since_take = None, 0
            return taken

    @property
    def ended(self) -> bool:
        with self._ready:
            return self._ended and self._slot is None

    def stop(self) -> None:
        """Stop delivering (the reader thread ends at its next frame)."""
        self._stop.set()
        self._thread.join(timeout=5.0)
