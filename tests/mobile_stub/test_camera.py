"""SimulatedCamera: frames on the camera's own clock, the newest one taken, the others dropped and counted.

Timing margins are generous (a loaded two-core machine): lower bounds on times are exact (a frame is
never delivered before it is due), upper bounds are loose.
"""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from fogsight.mobile_stub.camera import SimulatedCamera
from fogsight.runtime.sources import FrameSource, SourceFrame


class Frames(FrameSource):
    """``count`` tiny frames; ``fail_at`` raises there; ``errors`` are frames without an image."""

    def __init__(self, count: int, fps: float = 25.0, fail_at: int | None = None, errors=()):
        super().__init__()
        self.name, self.fps, self.announced = "frames", fps, count
        self.count, self.fail_at, self.errors = count, fail_at, set(errors)
        self.closed = threading.Event()
        self.read = 0

    def __iter__(self):
        for i in range(self.count):
            if i == self.fail_at:
                raise OSError("the decoder died")
            self.read += 1
            if i in self.errors:
                yield SourceFrame(i, i / self.fps, None, "empty file", f"{i}.png")
            else:
                yield SourceFrame(i, i / self.fps, np.full((2, 2, 3), i % 256, np.uint8))

    def close(self):
        self.closed.set()


def take_all(camera: SimulatedCamera, work_s: float = 0.0, timeout: float = 10.0):
    taken = []
    deadline = time.perf_counter() + timeout
    while time.perf_counter() < deadline:
        delivery = camera.take(timeout=1.0)
        if delivery is None:
            if camera.ended:
                return taken
            continue
        taken.append(delivery)
        time.sleep(work_s)
    raise AssertionError("the camera did not end")


def test_a_consumer_that_keeps_up_gets_every_frame_on_the_clock():
    source = Frames(4, fps=5.0)  # 200 ms between frames: time enough to take each one
    camera = SimulatedCamera(source).start()
    started = camera._started
    taken = take_all(camera)
    assert [d.frame.index for d in taken] == list(range(4))
    assert all(d.dropped == 0 for d in taken) and camera.dropped == 0 and camera.delivered == 4
    for i, delivery in enumerate(taken):
        assert delivery.arrived >= started + i / 5.0 - 1e-6  # never before it is due
    assert taken[-1].arrived - started < 0.6 + 2.0  # and not far behind the clock
    assert source.closed.is_set() and camera.ended


def test_a_slow_consumer_takes_the_newest_frame_and_the_rest_are_counted_as_dropped():
    source = Frames(30, fps=100.0)
    camera = SimulatedCamera(source).start()
    taken = take_all(camera, work_s=0.05)  # 5 frame periods of work per frame
    indices = [d.frame.index for d in taken]
    assert indices == sorted(set(indices))
    assert indices[-1] == 29  # the last frame waits in the slot until it is taken
    assert camera.delivered == 30 == len(taken) + camera.dropped
    assert camera.dropped == sum(d.dropped for d in taken) > 0
    previous = -1
    for delivery in taken:  # each delivery says how many frames were lost just before it
        assert delivery.frame.index - previous - 1 == delivery.dropped
        previous = delivery.frame.index


def test_the_cameras_fps_overrides_the_sources_and_a_limit_cuts_it():
    source = Frames(100, fps=1.0)
    camera = SimulatedCamera(source, fps=50.0, limit=5).start()
    started = time.perf_counter()
    taken = take_all(camera)
    assert camera.fps == 50.0
    assert camera.delivered == 5 == len(taken) + camera.dropped and source.read == 5
    assert taken[-1].frame.index == 4
    assert time.perf_counter() - started < 3.0  # at 50 fps, not the source's 1 fps


def test_frames_without_an_image_are_delivered_with_their_error():
    camera = SimulatedCamera(Frames(4, fps=5.0, errors={1, 2})).start()
    taken = take_all(camera)
    assert [(d.frame.index, d.frame.error) for d in taken] == [
        (0, None),
        (1, "empty file"),
        (2, "empty file"),
        (3, None),
    ]


def test_a_source_failing_mid_stream_ends_the_camera_with_the_error():
    source = Frames(10, fps=100.0, fail_at=3)
    camera = SimulatedCamera(source).start()
    taken = take_all(camera)
    assert [d.frame.index for d in taken] == [0, 1, 2]
    assert isinstance(camera.error, OSError) and "decoder died" in str(camera.error)
    assert camera.ended and source.closed.is_set()
    assert camera.take(timeout=0.01) is None


def test_take_times_out_between_frames_without_ending():
    camera = SimulatedCamera(Frames(3, fps=2.0)).start()  # a frame every 0.5 s
    assert camera.take(timeout=2.0).frame.index == 0
    assert camera.take(timeout=0.01) is None  # the next one is not due yet
    assert not camera.ended
    camera.stop()


def test_stop_ends_a_long_source_quickly():
    source = Frames(10_000, fps=1.0)
    camera = SimulatedCamera(source).start()
    assert camera.take(timeout=2.0).frame.index == 0
    started = time.perf_counter()
    camera.stop()
    assert time.perf_counter() - started < 2.0  # it sleeps in short steps
    assert source.closed.is_set() and camera.ended
    assert camera.delivered == 1 and source.read <= 2


@pytest.mark.parametrize("fps", [None, 0])
def test_no_fps_means_the_sources(fps):
    assert SimulatedCamera(Frames(1, fps=12.5), fps=fps).fps == 12.5
