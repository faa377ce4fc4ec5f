"""Device time -> cell time: a fixed offset measured at the first frame.

The sim stamps frames with integer ns of simulation time; for a real camera the cell's
clock is wall time (``time.time_ns()``, the clock the other services of a realtime cell
stamp with). A device clock (a RealSense's hardware clock, a file's position) runs from
its own origin, so :class:`ClockMap` measures ``offset = wall_ns - device_ns`` once, at
the first frame, and maps every frame as ``cell_ns = device_ns + offset``. The offset is
never re-measured: intervals between frames are exactly the device's (no jitter of the
host's arrival times), the device clock's drift against the wall clock (a few ppm, some
tens of microseconds a minute) is left in, and a stamp is never out of order unless the
device's are.
"""

from __future__ import annotations

import time
from collections.abc import Callable

__all__ = ["ClockMap"]


class ClockMap:
    """Maps device stamps to the cell's clock with the offset seen at the first one."""

    def __init__(self, now_ns: Callable[[], int] = time.time_ns) -> None:
        self._now_ns = now_ns
        self.offset_ns: int | None = None

    def __call__(self, device_ns: int) -> int:
        if self.offset_ns is None:
            self.offset_ns = self._now_ns() - int(device_ns)
        return int(device_ns) + self.offset_ns
