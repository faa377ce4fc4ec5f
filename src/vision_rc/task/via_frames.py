"""Which camera frame measures which via-point, for a camera that runs on its own clock.

The sim renders a frame exactly at every via-point instant; a real camera (30 Hz, its
stamps mapped to the cell's clock) never does. A frame whose stamp is within a tolerance
of a via-point instant (:meth:`~vision_rc.task.schedule.Schedule.nearest_via`) is a
candidate for that via-point; of the candidates of one via-point the **nearest** is its
measurement (docs/architecture.md §4, "a free-running camera"). The others are ordinary
free-running frames.

Nearest, not a fusion of the candidates: the tracker takes each frame's error against
the desired path at the frame's own instant, so every candidate estimates the same
via-point error, but the one nearest the instant is the one for which "the error now is
the error at the via-point" holds best (the error itself drifts along the path), and it
can be handed on as soon as it is known to be the nearest; with the default tolerance
(half the frame period) there is at most one candidate anyway.

:class:`ViaFrameSelector` decides on a stream of stamps, in arrival order: a frame on or
after its via-point's instant is the nearest at once (every later frame is farther); a
frame before it is held until the next frame shows whether that one is nearer.
Only stamps decide, never the wall clock, so a run in lockstep is repeatable: the sim's
frame on the instant always supersedes an earlier one that was held.
:meth:`ViaFrameSelector.flush` hands on a held frame when a stream ends. The default
tolerance is half the camera's frame period, measured from the frames' own stamps
(:class:`FramePeriod`), so the tracker needs to be told nothing about the camera; until
a period is known only frames exactly on an instant count.

:class:`ViaFrameWindow` is the other way (``[tracker] via_window_ms``): **every** frame
within the window of an instant measures that via-point, and :func:`fuse_window` makes
one error of theirs. Each frame's error is already taken against the desired path at its
own instant, so each estimates the via-point error, with its own noise and -- the marker
having moved across the pixel grid between them -- a bias of its own; the fused error is
the intercept at the instant of a straight line fitted to the errors against the frames'
offsets (the mean, for frames placed symmetrically about the instant), so a slope of the
error along the path does not bias it. A window is closed -- its frames all handed on --
by the first frame stamped past its end (stamps only again), or by :meth:`flush`.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import Generic, TypeVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from vision_rc.errors import ConfigError, ShapeError
from vision_rc.task.schedule import Schedule

__all__ = ["FramePeriod", "ViaFrameSelector", "ViaFrameWindow", "ViaMatch", "WindowClosed",
           "WindowFrames", "fuse_window"]

Item = TypeVar("Item")


@dataclass(frozen=True)
class ViaMatch:
    """A frame taken as the measurement of via-point ``via_index`` of ``cycle``, taken
    ``offset_ns`` after that via-point's instant (negative: before it)."""

    cycle: int
    via_index: int
    offset_ns: int

    @property
    def key(self) -> tuple[int, int]:
        return self.cycle, self.via_index

    @property
    def exact(self) -> bool:
        """The frame is on the instant (the sim's frames): offset 0."""
        return self.offset_ns == 0


class FramePeriod:
    """The camera's frame period (ns): the median of the last ``window`` gaps between
    successive stamps (dropped frames and jitter do not move a median)."""

    def __init__(self, window: int = 15) -> None:
        if window < 1:
            raise ConfigError(f"FramePeriod window must be >= 1 gap, got {window}")
        self._gaps: deque[int] = deque(maxlen=window)
        self._last: int | None = None

    def add(self, stamp_ns: int) -> None:
        if self._last is not None and stamp_ns > self._last:
            self._gaps.append(stamp_ns - self._last)
        if self._last is None or stamp_ns > self._last:
            self._last = stamp_ns

    @property
    def period_ns(self) -> int | None:
        """None until two frames were seen."""
        return int(np.median(self._gaps)) if self._gaps else None


class ViaFrameSelector(Generic[Item]):
    """Routes frames (any payload, by stamp) to their via-point or to the free-running
    stream; see the module doc.

    ``tolerance_ns`` None: half the measured frame period. It is at most half a knot span
    (else one frame would be near two via-points): a larger configured value is refused,
    a larger measured one capped.
    """

    def __init__(self, schedule: Schedule, tolerance_ns: int | None = None,
                 period: FramePeriod | None = None) -> None:
        half_knot = schedule.knot_ns // 2
        if tolerance_ns is not None and not 0 <= tolerance_ns <= half_knot:
            raise ConfigError(
                f"via-point tolerance {tolerance_ns * 1e-6:g} ms; it must be in [0, "
                f"{half_knot * 1e-6:g}] ms (at most half the knot span "
                f"{schedule.knot_ns * 1e-6:g} ms; half the camera's frame period is usual)")
        self.schedule = schedule
        self.configured_ns = tolerance_ns
        self.period = period if period is not None else FramePeriod()
        self._half_knot = half_knot
        self._held: tuple[int, Item, ViaMatch] | None = None
        self._done: tuple[int, int] | None = None  # the last via-point handed on

    @property
    def tolerance_ns(self) -> int:
        if self.configured_ns is not None:
            return self.configured_ns
        period = self.period.period_ns
        return 0 if period is None else min(period // 2, self._half_knot)

    def offer(self, stamp_ns: int, item: Item) -> list[tuple[Item, ViaMatch | None]]:
        """One frame in; out: the frames now decided, in order, each with its via-point
        (a measurement) or None (a free-running frame). Every frame comes out once."""
        self.period.add(stamp_ns)
        found = self.schedule.nearest_via(stamp_ns, self.tolerance_ns)
        match = None if found is None else ViaMatch(*found)
        if match is not None and self._done is not None and match.key <= self._done:
            match = None  # that via-point has its measurement already
        out: list[tuple[Item, ViaMatch | None]] = []
        held = self._held
        if held is not None:
            if (match is not None and match.key == held[2].key
                    and abs(match.offset_ns) < abs(held[2].offset_ns)):
                out.append((held[1], None))  # superseded by a nearer frame
                self._held = None
            elif stamp_ns > held[0]:  # a later frame, not nearer: the held one is nearest
                out.extend(self.flush())
                if match is not None and self._done is not None and match.key <= self._done:
                    match = None
            elif match is not None and match.key == held[2].key:
                return [*out, (item, None)]  # an earlier frame, not nearer
        if match is None:
            out.append((item, None))
        elif match.offset_ns >= 0:  # no later frame can be nearer
            self._done = match.key
            out.append((item, match))
        else:
            if self._held is not None:  # a frame before another via-point's held one
                out.extend(self.flush())
            self._held = (stamp_ns, item, match)
        return out

    def flush(self) -> list[tuple[Item, ViaMatch | None]]:
        """Hand on the frame held for being before its instant (the stream has stopped)."""
        if self._held is None:
            return []
        _stamp, item, match = self._held
        self._held = None
        self._done = match.key
        return [(item, match)]


@dataclass(frozen=True)
class WindowClosed:
    """Every frame of the window of via-point ``via_index`` of ``cycle`` has been handed on:
    its measurement can be made."""

    cycle: int
    via_index: int

    @property
    def key(self) -> tuple[int, int]:
        return self.cycle, self.via_index


class ViaFrameWindow(Generic[Item]):
    """Routes frames (any payload, by stamp) to the window of their via-point or to the
    free-running stream, and says when a window is complete; see the module doc.

    ``window_ns``: frames at most this far from an instant are in its window; less than
    half a knot span (one frame, one window).
    """

    def __init__(self, schedule: Schedule, window_ns: int) -> None:
        half_knot = schedule.knot_ns // 2
        if not 0 < window_ns < half_knot:
            raise ConfigError(f"via-point window {window_ns * 1e-6:g} ms; it must be in (0, "
                              f"{half_knot * 1e-6:g}) ms (less than half the knot span)")
        self.schedule = schedule
        self.window_ns = window_ns
        self._open: tuple[tuple[int, int], int] | None = None  # (key, the window's end ns)
        self._done: tuple[int, int] | None = None  # the last window closed

    def offer(self, stamp_ns: int, item: Item
              ) -> list[tuple[Item, ViaMatch | None] | WindowClosed]:
        """One frame in; out, in order: a window this frame's stamp closes, then the frame
        with its via-point (in a window) or None (a free-running frame)."""
        out: list[tuple[Item, ViaMatch | None] | WindowClosed] = []
        if self._open is not None and stamp_ns > self._open[1]:
            out.extend(self.flush())
        found = self.schedule.nearest_via(stamp_ns, self.window_ns)
        match = None if found is None else ViaMatch(*found)
        if match is not None and self._done is not None and match.key <= self._done:
            match = None  # late: that window is closed
        if match is not None and (self._open is None or self._open[0] != match.key):
            out.extend(self.flush())  # a frame of a later window closes the open one
            self._open = (match.key, stamp_ns - match.offset_ns + self.window_ns)
        out.append((item, match))
        return out

    def flush(self) -> list[WindowClosed]:
        """Close the open window (the stream has stopped, or its end has passed)."""
        if self._open is None:
            return []
        key = self._open[0]
        self._open = None
        self._done = key
        return [WindowClosed(*key)]


def fuse_window(offsets_ns: ArrayLike, errors: ArrayLike) -> NDArray[np.float64]:
    """One via-point error from the errors ``(k, dim)`` of the frames of its window, taken
    ``offsets_ns`` (``(k,)``) after its instant: the intercept at offset 0 of the
    least-squares line through them, coordinate by coordinate (the mean when the offsets
    are symmetric about 0). Frames all on one side of the instant (the others lost) give
    the nearest frame's error: a line would be extrapolated."""
    t = np.asarray(offsets_ns, dtype=float).reshape(-1)
    e = np.asarray(errors, dtype=float)
    if e.ndim != 2 or e.shape[0] != t.size or t.size == 0:
        raise ShapeError(f"need k >= 1 offsets and a (k, dim) stack of errors, got "
                         f"{t.shape} and {e.shape}")
    if not (t.min() <= 0.0 <= t.max()) or np.ptp(t) == 0.0:
        out: NDArray[np.float64] = e[int(np.argmin(np.abs(t)))].copy()
        return out
    A = np.column_stack([np.ones_like(t), t / np.ptp(t)])
    coef = np.linalg.lstsq(A, e, rcond=None)[0]
    fused: NDArray[np.float64] = coef[0]
    return fused


@dataclass(frozen=True)
class WindowFrames:
    """Where a sim that is the cell's camera renders the frames of the via-point windows:
    every ``period`` samples from each via-point instant (of a cycle >= 0) out to
    ``reach`` samples on either side, the instant itself excluded (its frame is rendered
    anyway). ``reach`` is a whole number of periods, less than half a knot span."""

    schedule: Schedule
    reach: int
    period: int

    def __post_init__(self) -> None:
        if self.period < 1 or self.reach < self.period or self.reach % self.period:
            raise ConfigError(f"window frames every {self.period} samples out to {self.reach}: "
                              "the reach must be a whole number >= 1 of periods >= 1 sample")
        if not 2 * self.reach < self.schedule.N:
            raise ConfigError(f"window reach {self.reach} samples; it must be less than half "
                              f"the knot span ({self.schedule.N} samples)")

    def _offset(self, k: int) -> int:
        """Sample ``k`` less its nearest via-point instant (of any knot)."""
        N = self.schedule.N
        offset = (k - self.schedule.first_via_knot * N) % N
        return offset - N if 2 * offset > N else offset

    def due(self, k: int) -> bool:
        """A window frame is due at sample ``k``."""
        offset = self._offset(k)
        return (0 < abs(offset) <= self.reach and offset % self.period == 0
                and k - offset >= self.schedule.first_via_knot * self.schedule.N)

    def next_due(self, k: int) -> int:
        """The first sample >= ``k`` at which a window frame is due."""
        N = self.schedule.N
        instant = k - self._offset(k)
        first = self.schedule.first_via_knot * N
        if instant < first:  # before cycle 0: the first window's earliest frame
            return first - self.reach
        for step in range(-self.reach, self.reach + 1, self.period):
            if step and instant + step >= k:
                return instant + step
        return instant + N - self.reach
