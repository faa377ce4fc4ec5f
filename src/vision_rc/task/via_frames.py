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
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import Generic, TypeVar

import numpy as np

from vision_rc.errors import ConfigError
from vision_rc.task.schedule import Schedule

__all__ = ["FramePeriod", "ViaFrameSelector", "ViaMatch"]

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
