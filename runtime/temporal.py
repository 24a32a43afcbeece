"""Temporal integration of the per-frame estimates (numpy only): the horizon and the inflection row.

Negru & Nedevschi integrate the vanishing point over N frames by its consensus score; a single frame's
inflection point is noisy (a vehicle, a shadow, a missed band), so it is filtered too. Both hold their
value through frames that give no estimate, and say how old that value is.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass


@dataclass(frozen=True)
class Horizon:
    row: float  # v_h, px
    consensus: float  # the consensus score of the vanishing point it came from (0: the calibration)
    from_calibration: bool
    age_frames: int  # frames since the chosen vanishing point was seen


class HorizonFilter:
    """v_h from the vanishing point with the highest consensus score among the last `window` frames.

    Until a frame gives a vanishing point with a score of at least `min_consensus`, the horizon is the
    calibrated one (v_h = v0 − α·tan θ). A frame without a vanishing point still counts as a frame,
    so an old estimate leaves the window after `window` frames.
    """

    def __init__(self, calibrated_row: float, window: int = 75, min_consensus: float = 3.0):
        if window < 1:
            raise ValueError(f"window must be at least 1 frame, got {window}")
        self.calibrated_row = float(calibrated_row)
        self.min_consensus = float(min_consensus)
        self._seen: deque[tuple[int, float, float]] = deque()  # (frame, score, row)
        self._window = window
        self._frame = -1

    def update(self, row: float | None, consensus: float | None) -> Horizon:
        """Feed one frame's vanishing-point row and consensus score (None when it found none)."""
        self._frame += 1
        while self._seen and self._seen[0][0] <= self._frame - self._window:
            self._seen.popleft()
        if _finite(row) and _finite(consensus) and consensus >= self.min_consensus:
            self._seen.append((self._frame, float(consensus), float(row)))
        if not self._seen:
            return Horizon(self.calibrated_row, 0.0, True, 0)
        # Highest score wins; on equal scores the newer one.
        frame, score, best_row = max(self._seen, key=lambda seen: (seen[1], seen[0]))
        return Horizon(best_row, score, False, self._frame - frame)


@dataclass(frozen=True)
class Inflection:
    row: float | None  # filtered v_i, px; None until a first valid value
    valid_in_window: int  # how many of the last values were valid
    age_frames: int  # frames since the last valid per-frame value (0: this frame)
    spread: float | None = None  # 1.4826 × the median absolute deviation of the window's values, px


class InflectionFilter:
    """Median of the last `window` valid per-frame inflection rows.

    Robust to outliers (the median) and to missing frames (they are skipped, and the estimate holds);
    after `max_hold` frames without a valid value the estimate is dropped, since the fog may have
    changed. An estimate is only reported (and held) once `min_valid` of the last `window` frames
    gave a value: one frame's spurious inflection point is never held through the frames after it.
    """

    def __init__(self, window: int = 15, max_hold: int = 125, min_valid: int = 1):
        if window < 1 or max_hold < 1 or min_valid < 1:
            raise ValueError(
                f"window, max_hold and min_valid must be at least 1, got {window}, {max_hold}, {min_valid}"
            )
        self._values: deque[float] = deque(maxlen=window)
        self._valid_frames: deque[bool] = deque(maxlen=window)
        self._min_valid = min_valid
        self._established = False
        self._max_hold = max_hold
        self._age = 0

    def update(self, row: float | None) -> Inflection:
        """Feed one frame's inflection row (None or NaN when the frame gave none)."""
        valid = _finite(row)
        self._valid_frames.append(valid)
        if valid:
            self._values.append(float(row))
            self._age = 0
        else:
            self._age += 1
            if self._age > self._max_hold:
                self._values.clear()
                self._established = False
        if sum(self._valid_frames) >= self._min_valid:
            self._established = True
        if not self._values or not self._established:
            return Inflection(None, len(self._values), self._age)
        median = _median(self._values)
        spread = MAD_TO_SIGMA * _median([abs(value - median) for value in self._values])
        return Inflection(median, len(self._values), self._age, spread)


MAD_TO_SIGMA = 1.4826  # the median absolute deviation of a normal distribution is 0.6745 σ


def _median(values) -> float:
    ordered = sorted(values)
    middle = len(ordered) // 2
    return ordered[middle] if len(ordered) % 2 else 0.5 * (ordered[middle - 1] + ordered[middle])


def _finite(value: float | None) -> bool:
    return value is not None and math.isfinite(value)


class AdvisoryHold:
    """The advisory shown to the driver: a lower speed applies once it is confirmed, a higher one
    only after it has held for ``hold_s`` seconds, so one frame never sets the advisory and the
    class and speed do not flicker from frame to frame.

    Advisories are ranked by their speed (no limit ranks above any limit), then by the fog class
    (denser ranks lower). A step down (fog onset, denser fog, a lower speed) is taken once the median
    rank of the frames of the last ``confirm_s`` seconds (the less severe of the two middle ones; at
    least 3 frames, and not before the hold has seen ``confirm_s`` of frames) ranks below the shown
    advisory, and goes to that median frame's advisory: more than half of the last ``confirm_s`` must
    agree, so a frame that disagrees with its neighbours is rejected, never held, and a thickening fog
    (or an onset whose first frames said otherwise) is followed within about half of ``confirm_s``.
    A frame of the shown class whose speed is within ``margin`` (a fraction) of the shown one is shown
    with its own figures (its estimate, range and bound), the shown speed staying the reference: the
    hold would not move for it, and the figures are the newest evidence. The shown advisory rises to
    the lowest-ranked advisory of the last ``hold_s`` seconds only once its own frame has left that
    window, and only when the speed rises by more than ``margin`` or the class changes — so noise of a
    few per cent in the visibility does not move the speed up and down by more than that. Time is the
    frames' time, so dropped frames do not stretch the hold or the confirmation. ``initial`` is shown
    until a first step is confirmed (without it, the first frame's advisory is shown at once).
    """

    MIN_CONFIRM_FRAMES = 3  # a median of fewer frames is no confirmation across frames

    def __init__(self, hold_s: float = 3.0, margin: float = 0.05, confirm_s: float = 0.5, initial=None):
        for value in (hold_s, margin, confirm_s):
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(
                    f"hold_s, margin and confirm_s must be >= 0, got {hold_s}, {margin}, {confirm_s}"
                )
        self.hold_s = float(hold_s)
        self.margin = float(margin)
        self.confirm_s = float(confirm_s)
        self._recent: deque = deque()  # (t_s, rank, advisory) over the last max(hold_s, confirm_s)
        # (t_s, rank, advisory) of the shown advisory: t_s when its rank was set, the rank the reference
        self._shown = None if initial is None else (-math.inf, self.rank(initial), initial)
        self._start: float | None = None  # the first frame's time

    @staticmethod
    def rank(advisory) -> tuple[float, int]:
        speed = math.inf if advisory.speed_ms is None else advisory.speed_ms
        return speed, -_DENSITY.index(advisory.category.value)

    def _alike(self, rank: tuple[float, int], advisory) -> bool:
        """The shown class and a speed within ``margin`` of the shown one (both none: alike)."""
        shown_rank, shown = self._shown[1], self._shown[2]
        if advisory.category != shown.category:
            return False
        if math.isinf(rank[0]) or math.isinf(shown_rank[0]):  # no limit: alike only to no limit
            return rank[0] == shown_rank[0]
        return abs(rank[0] - shown_rank[0]) <= self.margin * shown_rank[0]

    def update(self, t_s: float, advisory):
        """Feed the frame's advisory (at time t_s, s); returns the advisory to show."""
        entry = (float(t_s), self.rank(advisory), advisory)
        self._start = entry[0] if self._start is None else self._start
        self._recent.append(entry)
        while self._recent[0][0] < entry[0] - max(self.hold_s, self.confirm_s):
            self._recent.popleft()
        shown = self._shown
        if shown is None:
            self._shown = entry
            return advisory
        if self._alike(entry[1], advisory):  # the frame's own figures; the shown rank stays the reference
            self._shown = (shown[0], shown[1], advisory)
            return advisory
        window = [e for e in self._recent if e[0] >= entry[0] - self.confirm_s]
        confirmable = self.confirm_s == 0 or len(window) >= self.MIN_CONFIRM_FRAMES
        if entry[0] - self._start >= self.confirm_s and confirmable:
            chosen = sorted(window, key=lambda e: (e[1], e[0]))[len(window) // 2]
            if chosen[1] < shown[1]:  # confirmed: more than half of the last confirm_s rank below
                self._shown = (entry[0], chosen[1], chosen[2])  # the hold counts from now
                return chosen[2]
        if entry[1] < shown[1]:  # below, not yet confirmed
            return shown[2]
        recent = [e for e in self._recent if e[0] >= entry[0] - self.hold_s]
        lowest = min(recent, key=lambda e: (e[1], -e[0]))  # the newest of the lowest rank
        if shown[0] < entry[0] - self.hold_s and lowest[1] > shown[1]:
            rises = lowest[1][0] > shown[1][0] * (1.0 + self.margin)
            if rises or lowest[2].category != shown[2].category:
                self._shown = lowest
        return self._shown[2]


# Fog classes from clear to densest (FogCategory values), for ranking advisories. "unknown" (nothing
# measured) ranks above "no fog": showing "no fog" after it is a step that needs confirmation, and a
# shown "no fog" gives way to "unknown" only after hold_s of frames without evidence.
_DENSITY = ("unknown", "none", "low", "moderate", "dense", "very_dense")
