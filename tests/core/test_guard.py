"""Deviation limit and divergence guard."""

from __future__ import annotations

import math

import numpy as np
import pytest

from vision_rc.core.guard import DeviationLimit, DivergenceGuard


def test_workspace_limit_scales_back_position_and_rotation_separately() -> None:
    limit = DeviationLimit.workspace(0.05, math.radians(5))
    nominal = np.zeros((3, 6))
    P = nominal.copy()
    P[0, :3] = [0.06, 0.08, 0.0]  # 100 mm: over
    P[1, 3:] = [0.0, 0.0, math.radians(3)]  # 3 deg: fine
    P[2, 3:] = [math.radians(10), 0.0, 0.0]  # 10 deg: over
    out, hit = limit.clamp(P, nominal)
    np.testing.assert_allclose(np.linalg.norm(out[0, :3]), 0.05)
    np.testing.assert_allclose(out[0, :3] / 0.05, [0.6, 0.8, 0.0])  # same direction
    np.testing.assert_array_equal(out[1], P[1])
    np.testing.assert_allclose(out[2, 3], math.radians(5))
    assert hit.tolist() == [True, False, True]


def test_limit_refuses_bad_shapes_and_values() -> None:
    with pytest.raises(ValueError, match="positive finite limit"):
        DeviationLimit(((0, 3, -1.0),))
    with pytest.raises(ValueError, match="must be equal"):
        DeviationLimit.workspace().clamp(np.zeros((3, 6)), np.zeros((4, 6)))
    with pytest.raises(ValueError, match="NaN"):
        DeviationLimit.per_axis(0.1, 2).clamp(np.full((3, 2), np.nan), np.zeros((3, 2)))


def test_guard_freezes_after_two_growing_cycles_and_restores_best() -> None:
    guard = DivergenceGuard(patience=2)
    metrics = [10.0, 3.0, 1.0, 1.5, 2.5, 4.0]
    decisions = []
    for cycle, value in enumerate(metrics):
        decisions.append(guard.observe(cycle, value, np.full((2, 1), float(cycle))))
    assert [d.frozen for d in decisions] == [False, False, False, False, True, True]
    restored = decisions[4].restored
    assert restored is not None
    np.testing.assert_array_equal(restored, np.full((2, 1), 2.0))  # cycle 2 was best
    assert "cycle 2" in decisions[4].reason
    assert decisions[5].restored is None  # restored once
    guard.reset()
    assert not guard.observe(6, 0.5, np.zeros((2, 1))).frozen


def test_guard_ignores_growth_within_tolerance() -> None:
    guard = DivergenceGuard(patience=2, tolerance=0.1)
    for cycle, value in enumerate([1.0, 1.05, 1.09, 1.0, 1.08]):
        assert not guard.observe(cycle, value, np.zeros(1)).frozen


def test_step_detector_confirms_a_lasting_step_and_ignores_outliers() -> None:
    from vision_rc.core.guard import StepDetector

    rng = np.random.default_rng(0)
    det = StepDetector(threshold=0.005, persist=4)
    n = 20
    events = []
    step = np.array([0.02, -0.01, 0.0])
    for cycle in range(4):
        for i in range(n):
            e = rng.normal(0, 0.0003, size=3)
            if cycle == 1 and i == 7:
                e = e + np.array([0.0, 0.05, 0.0])  # one outlier
            if cycle == 2 and i >= 10:
                e = e + step  # the camera moved at via 10 of cycle 2 ...
            if cycle == 3:
                e = e + step  # ... and stayed there
            event = det.observe(cycle, i, e)
            if event is not None:
                events.append(event)
    assert len(events) == 1
    assert (events[0].cycle, events[0].via_index) == (2, 10)
    np.testing.assert_allclose(events[0].step, step, atol=0.001)


def test_step_detector_is_not_fooled_by_learning() -> None:
    from vision_rc.core.guard import StepDetector

    det = StepDetector(threshold=0.003, persist=4)
    e0 = np.full(3, 0.02)
    for cycle in range(5):
        for i in range(12):
            error = e0 * 0.1**cycle  # the RC removes 90 % per cycle
            applied = e0 * 0.1 ** (cycle - 1) * 0.9 if cycle else None
            assert det.observe(cycle, i, error, correction=applied) is None


def test_the_persistence_rule_confirms_aligned_jumps_and_names_the_run() -> None:
    from vision_rc.core.guard import StepPersistence

    rule = StepPersistence(persist=3)
    jump = np.array([0.01, 0.0, 0.0])
    assert rule.push(2, 4, jump) is None
    assert rule.push(2, 5, -jump) is None  # against the run: a new run starts here
    assert rule.push(2, 6, -jump) is None
    confirmed = rule.push(2, 7, -1.1 * jump)
    assert confirmed is not None
    event, vias = confirmed
    assert (event.cycle, event.via_index) == (2, 5) and vias == {5, 6, 7}
    np.testing.assert_allclose(event.step, np.mean([-jump, -jump, -1.1 * jump], axis=0))


def test_a_jump_within_the_gate_breaks_the_run() -> None:
    from vision_rc.core.guard import StepPersistence

    rule = StepPersistence(persist=2)
    jump = np.array([0.0, 0.02])
    assert rule.push(0, 0, jump) is None
    rule.clear()
    assert rule.push(0, 2, jump) is None
