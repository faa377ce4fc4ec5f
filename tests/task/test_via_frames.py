"""Which frame of a free-running camera measures which via-point (Schedule.nearest_via,
ViaFrameSelector)."""

from __future__ import annotations

import pytest

from vision_rc.errors import ConfigError, ShapeError
from vision_rc.task.schedule import Schedule
from vision_rc.task.via_frames import FramePeriod, ViaFrameSelector, ViaMatch

MS = 1_000_000
#: 12 via-points, 100 ms knots (N = 100 samples of 1 ms), 3 knots of lead-in, 2 of warm-up
S = Schedule(n=12, N=100, degree=3, lead_in_knots=3, Ts_ns=MS, warm_up_knots=2)


def test_a_stamp_on_a_via_point_instant_has_offset_zero_and_agrees_with_via_at_stamp():
    for cycle in range(3):
        for via in range(S.n):
            stamp = S.via_stamp(cycle, via)
            assert S.nearest_via(stamp, 0) == (cycle, via, 0)
            assert S.via_at_stamp(stamp) == (cycle, via)


def test_stamps_around_an_instant_give_that_via_point_and_their_offset():
    at = S.via_stamp(1, 4)
    for offset in (-16 * MS, -1, 1, 7 * MS + 3, 16 * MS):
        assert S.nearest_via(at + offset, 16 * MS) == (1, 4, offset)


def test_the_tolerance_is_inclusive_and_a_stamp_beyond_it_is_no_via_point():
    at = S.via_stamp(0, 7)
    assert S.nearest_via(at + 10 * MS, 10 * MS) == (0, 7, 10 * MS)
    assert S.nearest_via(at - 10 * MS, 10 * MS) == (0, 7, -10 * MS)
    assert S.nearest_via(at + 10 * MS + 1, 10 * MS) is None
    assert S.nearest_via(at - 10 * MS - 1, 10 * MS) is None


def test_half_way_between_two_instants_goes_to_the_earlier_one():
    at = S.via_stamp(0, 2)
    assert S.nearest_via(at + 50 * MS, 50 * MS) == (0, 2, 50 * MS)
    assert S.nearest_via(at + 50 * MS + 1, 50 * MS) == (0, 3, -50 * MS + 1)


def test_the_lead_in_and_warm_up_have_no_via_points_but_a_frame_just_before_cycle_0_does():
    first = S.via_stamp(0, 0)
    assert first == S.first_via_knot * S.knot_ns
    assert S.nearest_via(first - 3 * MS, 10 * MS) == (0, 0, -3 * MS)
    assert S.nearest_via(first - S.knot_ns, 10 * MS) is None  # the last warm-up knot
    assert S.nearest_via(first - S.knot_ns + 4 * MS, 10 * MS) is None
    assert S.nearest_via(0, 10 * MS) is None
    assert S.nearest_via(-5 * MS, 10 * MS) is None


def test_cycle_boundaries_wrap_the_via_index_into_the_next_cycle():
    last = S.via_stamp(0, S.n - 1)
    assert S.nearest_via(last + 6 * MS, 10 * MS) == (0, S.n - 1, 6 * MS)
    assert S.nearest_via(last + S.knot_ns - 6 * MS, 10 * MS) == (1, 0, -6 * MS)
    assert S.via_stamp(1, 0) == last + S.knot_ns


def test_a_negative_tolerance_is_refused():
    with pytest.raises(ShapeError, match="tolerance_ns"):
        S.nearest_via(0, -1)


def _run(selector, stamps):
    """Offer each stamp (the stamp is the item); the decisions in the order made."""
    out = []
    for stamp in stamps:
        out += selector.offer(stamp, stamp)
    return out + selector.flush()


def test_of_several_frames_within_the_tolerance_the_nearest_is_the_measurement():
    at = S.via_stamp(0, 5)
    decided = _run(ViaFrameSelector(S, 20 * MS), [at - 15 * MS, at - 4 * MS, at + 6 * MS,
                                                  at + 18 * MS])
    assert [stamp for stamp, _ in decided] == [at - 15 * MS, at - 4 * MS, at + 6 * MS,
                                               at + 18 * MS]
    assert dict(decided) == {at - 15 * MS: None, at - 4 * MS: ViaMatch(0, 5, -4 * MS),
                             at + 6 * MS: None, at + 18 * MS: None}


def test_a_frame_on_or_after_the_instant_is_handed_on_at_once_an_early_one_waits():
    at = S.via_stamp(2, 0)
    selector: ViaFrameSelector[int] = ViaFrameSelector(S, 20 * MS)
    assert selector.offer(at, at) == [(at, ViaMatch(2, 0, 0))]
    assert selector.offer(at + 5 * MS, 0) == [(0, None)]  # that via-point is done
    nxt = S.via_stamp(2, 1)
    assert selector.offer(nxt - 9 * MS, 1) == []  # a nearer frame may still come
    assert selector.offer(nxt + 12 * MS, 2) == [(1, ViaMatch(2, 1, -9 * MS)), (2, None)]


def test_flush_hands_on_a_held_frame_when_the_camera_stops():
    at = S.via_stamp(0, 1)
    selector: ViaFrameSelector[str] = ViaFrameSelector(S, 20 * MS)
    assert selector.offer(at - 2 * MS, "last") == []
    assert selector.flush() == [("last", ViaMatch(0, 1, -2 * MS))]
    assert selector.flush() == []


def test_frames_outside_the_tolerance_are_free_running_frames():
    at = S.via_stamp(0, 3)
    decided = _run(ViaFrameSelector(S, 10 * MS), [at - 30 * MS, at + 11 * MS, at + 40 * MS])
    assert all(match is None for _, match in decided)


def test_a_camera_at_30_hz_gives_every_via_point_its_nearest_frame_once():
    period = 33_333_333  # ns: 30 Hz, not commensurate with the 100 ms knots
    start = S.via_stamp(0, 0) - 200 * MS + 1234567
    stamps = [start + k * period for k in range(3 * S.n * 3 + 12)]
    decided = _run(ViaFrameSelector(S), stamps)
    assert sorted(stamp for stamp, _ in decided) == stamps  # every frame once
    matches = [(stamp, m) for stamp, m in decided if m is not None]
    keys = [m.key for _, m in matches]
    assert len(set(keys)) == len(keys)
    for stamp, m in matches:
        assert stamp - S.via_stamp(*m.key) == m.offset_ns
        assert abs(m.offset_ns) <= period // 2
        # no other frame is nearer that via-point's instant
        nearest = min(stamps, key=lambda s, m=m: abs(s - S.via_stamp(*m.key)))
        assert abs(nearest - S.via_stamp(*m.key)) == abs(m.offset_ns)
    # the first two frames (before the period is known) aside, every via-point of the
    # stream has its frame
    covered = {(c, v) for c in range(3) for v in range(S.n)
               if S.via_stamp(c, v) + period // 2 < stamps[-1]}
    assert covered <= set(keys)


def test_the_default_tolerance_is_half_the_measured_frame_period():
    period = FramePeriod()
    assert period.period_ns is None
    stamp = 1000 * MS
    period.add(stamp)
    for gap in [33, 33, 66, 33, 34, 33]:  # one dropped frame
        stamp += gap * MS
        period.add(stamp)
    period.add(stamp - 5 * MS)  # out of order: no gap
    assert period.period_ns == 33 * MS
    selector: ViaFrameSelector[int] = ViaFrameSelector(S, period=FramePeriod())
    assert selector.tolerance_ns == 0  # nothing seen: only frames on an instant count
    for k in range(8):
        selector.offer(k * 33 * MS, k)
    assert selector.tolerance_ns == 33 * MS // 2


def test_the_measured_tolerance_is_capped_and_a_configured_one_checked_at_half_a_knot():
    selector: ViaFrameSelector[int] = ViaFrameSelector(S)
    for k in range(4):
        selector.offer(k * 400 * MS, k)  # 2.5 Hz, slower than the knots
    assert selector.tolerance_ns == 50 * MS
    assert ViaFrameSelector(S, 50 * MS).tolerance_ns == 50 * MS
    with pytest.raises(ConfigError, match="at most half the knot span"):
        ViaFrameSelector(S, 50 * MS + 1)


def test_the_sims_stream_takes_exactly_its_frames_on_the_instants():
    """The sim at 30 Hz: frames every 33 samples plus one on every via-point instant, some
    1-16 ms before an instant (held, then superseded): the via-point frames are exactly
    those on the instants, so a sim run's errors are those of before."""
    via_samples = {S.via_sample(c, v) for c in range(2) for v in range(S.n)}
    end = S.via_sample(2, 0)
    samples = sorted(set(range(0, end, 33)) | via_samples)
    decided = _run(ViaFrameSelector(S), [k * S.Ts_ns for k in samples])
    taken = {stamp // S.Ts_ns: match for stamp, match in decided if match is not None}
    assert set(taken) == via_samples
    assert all(match.exact for match in taken.values())
    early = [k for k in samples if k not in via_samples
             and S.nearest_via(k * S.Ts_ns, 16 * MS) is not None]
    assert early  # the stream did offer early candidates
