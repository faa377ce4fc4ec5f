"""Every frame of a via-point's window measures it (ViaFrameWindow), their errors are
fused into one (fuse_window), and where a sim renders those frames (WindowFrames)."""

from __future__ import annotations

import numpy as np
import pytest

from vision_rc.errors import ConfigError, ShapeError
from vision_rc.task.schedule import Schedule
from vision_rc.task.via_frames import (
    ViaFrameWindow,
    ViaMatch,
    WindowClosed,
    WindowFrames,
    fuse_window,
)

MS = 1_000_000
#: 12 via-points, 100 ms knots (N = 100 samples of 1 ms), 3 knots of lead-in, 2 of warm-up
S = Schedule(n=12, N=100, degree=3, lead_in_knots=3, Ts_ns=MS, warm_up_knots=2)


def _run(window: ViaFrameWindow[int], stamps: list[int]) -> list[object]:
    out: list[object] = []
    for stamp in stamps:
        out.extend(window.offer(stamp, stamp))
    out.extend(window.flush())
    return out


def test_every_frame_in_the_window_measures_the_via_point_and_the_next_frame_closes_it():
    at = S.via_stamp(1, 4)
    stamps = [at - 45 * MS, at - 30 * MS, at - 1, at, at + 29 * MS, at + 30 * MS,
              at + 30 * MS + 1]
    out = _run(ViaFrameWindow(S, 30 * MS), stamps)
    assert out == [
        (at - 45 * MS, None),  # outside: a free-running frame
        (at - 30 * MS, ViaMatch(1, 4, -30 * MS)),  # the edges are inside
        (at - 1, ViaMatch(1, 4, -1)),
        (at, ViaMatch(1, 4, 0)),
        (at + 29 * MS, ViaMatch(1, 4, 29 * MS)),
        (at + 30 * MS, ViaMatch(1, 4, 30 * MS)),
        WindowClosed(1, 4),  # the first frame past the end closes the window, before it
        (at + 30 * MS + 1, None),
    ]


def test_windows_close_in_order_and_a_late_frame_of_a_closed_window_is_free_running():
    a, b = S.via_stamp(0, 2), S.via_stamp(0, 3)
    out = _run(ViaFrameWindow(S, 20 * MS), [a - 5 * MS, a + 5 * MS, b - 20 * MS, a + 10 * MS,
                                            b, b + 20 * MS])
    assert out == [
        (a - 5 * MS, ViaMatch(0, 2, -5 * MS)),
        (a + 5 * MS, ViaMatch(0, 2, 5 * MS)),
        WindowClosed(0, 2),  # b - 20 ms is past a's end (a + 20 ms)
        (b - 20 * MS, ViaMatch(0, 3, -20 * MS)),
        (a + 10 * MS, None),  # out of order and late: a's window is closed
        (b, ViaMatch(0, 3, 0)),
        (b + 20 * MS, ViaMatch(0, 3, 20 * MS)),
        WindowClosed(0, 3),  # at the end of the stream
    ]


def test_a_window_of_half_a_knot_or_more_is_refused():
    with pytest.raises(ConfigError, match="less than half the knot span"):
        ViaFrameWindow(S, 50 * MS)
    with pytest.raises(ConfigError, match="less than half the knot span"):
        ViaFrameWindow(S, 0)


def test_symmetric_frames_fuse_to_their_mean():
    rng = np.random.default_rng(0)
    errors = rng.normal(size=(5, 6))
    offsets = np.array([-66, -33, 0, 33, 66]) * MS
    np.testing.assert_allclose(fuse_window(offsets, errors), errors.mean(0), atol=1e-12)


def test_a_slope_along_the_path_does_not_bias_the_fused_error():
    # the frames of an unequal window (one lost) on an error that drifts along the path
    offsets = np.array([-66, -33, 0, 33]) * MS
    at_instant, slope = np.array([1e-4, -2e-4, 3e-4, 1e-3, 0.0, -1e-3]), np.linspace(1, 6, 6)
    errors = at_instant + np.outer(offsets * 1e-9, slope) * 1e-3
    np.testing.assert_allclose(fuse_window(offsets, errors), at_instant, atol=1e-15)
    assert np.abs(errors.mean(0) - at_instant).max() > 1e-6  # the plain mean would be off


def test_frames_on_one_side_of_the_instant_give_the_nearest_one_not_an_extrapolation():
    errors = np.array([[3.0], [2.0], [1.0]])
    assert fuse_window(np.array([-66, -33, -5]) * MS, errors) == pytest.approx([1.0])
    assert fuse_window([12 * MS], [[7.0]]) == pytest.approx([7.0])
    with pytest.raises(ShapeError):
        fuse_window([], np.zeros((0, 6)))
    with pytest.raises(ShapeError):
        fuse_window([0, 1], np.zeros((3, 6)))


def test_window_frames_are_due_every_period_out_to_the_reach_from_cycle_0_on():
    frames = WindowFrames(S, reach=30, period=15)
    first = S.via_sample(0, 0)
    end = S.via_sample(2, 0)
    due = [k for k in range(0, end) if frames.due(k)]
    instants = range(first, end + S.N, S.N)
    expected = sorted(t + d for t in instants for d in (-30, -15, 15, 30) if t + d < end)
    assert due == expected  # none before cycle 0's window, none on an instant
    # next_due agrees with stepping through the samples one by one
    for k in range(0, end - 40):
        assert frames.next_due(k) == next(j for j in range(k, end) if frames.due(j)), k


def test_window_frames_refuse_a_reach_that_is_no_whole_number_of_periods_or_too_wide():
    with pytest.raises(ConfigError, match="whole number"):
        WindowFrames(S, reach=20, period=15)
    with pytest.raises(ConfigError, match="less than half"):
        WindowFrames(S, reach=50, period=25)
