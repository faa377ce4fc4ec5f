"""Device time -> the cell's clock: one offset, measured at the first frame."""

from __future__ import annotations

from vision_rc.camera.clock import ClockMap


def test_the_offset_is_measured_at_the_first_frame_and_kept():
    readings = iter([5_000_000_000, 9_999_999_999])
    clock = ClockMap(lambda: next(readings))
    assert clock(1_000) == 5_000_000_000  # the first frame is stamped "now"
    assert clock.offset_ns == 5_000_000_000 - 1_000
    # later frames keep the device's spacing, whatever the wall clock reads then
    assert clock(34_001_000) == 5_000_000_000 + 34_000_000
    assert clock.offset_ns == 5_000_000_000 - 1_000


def test_a_camera_clock_maps_to_wall_time_by_default():
    import time

    before = time.time_ns()
    stamp = ClockMap()(123)
    assert before <= stamp <= time.time_ns()
