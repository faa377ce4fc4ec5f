"""The decreasing learning gain, against the scalar noisy plant whose answer is known.

The oracle: per via-point a scalar plant ``y_j = d - u_j + v_j`` (the error the camera
measures: the periodic error ``d`` not yet learned plus noise of variance ``sigma^2``),
learned with ``u_{j+1} = u_j + k_j y_j``. At ``k = 1`` the true error ``d - u`` keeps one
frame's noise (variance ``sigma^2``); with ``k_j = 1 / m`` it is the running mean of the
measurements, variance ``sigma^2 / m``.
"""

from __future__ import annotations

import numpy as np
import pytest

from vision_rc.core.gain import (
    ConstantGain,
    DecreasingGain,
    GainPhase,
    GainSchedule,
    gain_schedule,
)
from vision_rc.errors import ShapeError

SIGMA = 1.0
N = 400  # via-points: independent scalar plants, so variances are seen across them


def learn(schedule: ConstantGain | DecreasingGain, d: np.ndarray, cycles: int,
          rng: np.random.Generator, step_at: int | None = None, step: float = 0.0
          ) -> tuple[np.ndarray, np.ndarray]:
    """``(true errors (cycles, n), gains (cycles, n))`` of the scalar plants."""
    u = np.zeros(len(d))
    true = np.empty((cycles, len(d)))
    gains = np.empty((cycles, len(d)))
    for j in range(cycles):
        target = d + (step if step_at is not None and j >= step_at else 0.0)
        true[j] = target - u
        y = true[j] + rng.normal(0.0, SIGMA, len(d))
        for i in range(len(d)):
            gains[j, i] = schedule.observe(j, i, [y[i]])
        u = u + gains[j] * y
    return true, gains


def test_at_constant_gain_one_frames_noise_stays_in_the_learned_path() -> None:
    rng = np.random.default_rng(0)
    true, gains = learn(ConstantGain(N, 1), np.full(N, 50.0), 8, rng)
    assert np.all(gains == 1.0)
    assert abs(true[0].mean() - 50.0) < 1e-12
    assert np.var(true[3:]) == pytest.approx(SIGMA**2, rel=0.1)


def test_the_decreasing_gain_averages_the_noise_down_as_sigma_squared_over_m() -> None:
    rng = np.random.default_rng(1)
    schedule = DecreasingGain(N, 1, floor=1e-3)
    true, gains = learn(schedule, rng.normal(0.0, 30.0, N), 14, rng)
    # cycle 0 at k = 1 removes the learnable error: cycle 1's error is one frame's noise,
    # which still looks like a contraction; once an error does not contract (or lies
    # within the noise), averaging starts there: 1, then 1/2, 1/3, ...
    start = np.argmax(gains < 1.0, axis=0) - 1  # the cycle each average starts
    assert np.all(start >= 1) and np.mean(start <= 3) == 1.0 and np.mean(start == 2) > 0.7
    for i in range(N):
        np.testing.assert_array_equal(gains[:start[i] + 1, i], 1.0)
        np.testing.assert_allclose(gains[start[i] + 1:, i],
                                   1.0 / np.arange(2, 14 - start[i] + 1))
    # the oracle: after the gain-1 step of cycle s the error is -v_s (variance sigma^2),
    # then each 1/m step averages one more: variance sigma^2 / (j - s) at cycle j
    for j in (3, 6, 9, 13):
        assert np.var(true[j, start == 2]) == pytest.approx(SIGMA**2 / (j - 2), rel=0.2), j


def test_one_via_points_gains_follow_fast_then_one_over_m() -> None:
    schedule = DecreasingGain(1, 1, floor=1e-3)
    errors = [100.0, 10.0, 1.0, -0.9, 1.1, -0.3, 0.8]  # contracts, contracts, then noise
    gains = [schedule.observe(j, 0, [e]) for j, e in enumerate(errors)]
    assert gains == [1.0, 1.0, 1.0, 1.0, 1 / 2, 1 / 3, 1 / 4]
    assert [schedule.phase(0)] == [GainPhase.AVERAGING]


def test_the_gain_never_falls_below_its_floor() -> None:
    rng = np.random.default_rng(3)
    _, gains = learn(DecreasingGain(N, 1, floor=0.2), np.zeros(N), 12, rng)
    assert gains.min() == pytest.approx(0.2)


def test_a_large_error_is_learned_at_gain_one_while_it_contracts() -> None:
    # a plant that learns only 80 % per cycle: the error contracts by 0.2 a cycle
    schedule = DecreasingGain(N, 1, floor=1e-3)
    rng = np.random.default_rng(4)
    d, u = np.full(N, 1000.0), np.zeros(N)
    phases = []
    for j in range(9):
        y = d - u + rng.normal(0.0, SIGMA, N)
        k = np.array([schedule.observe(j, i, [y[i]]) for i in range(N)])
        u = u + 0.8 * k * y
        phases.append(sum(schedule.phase(i) == GainPhase.FAST for i in range(N)))
    assert phases[:3] == [N, N, N]  # 1000 -> 200 -> 40 -> 8: still contracting at k = 1
    assert phases[-1] == 0  # then noise: every via-point averages


def test_a_lasting_step_restarts_the_schedule_and_the_error_comes_back_down() -> None:
    rng = np.random.default_rng(5)
    schedule = DecreasingGain(N, 1, floor=1e-3)
    true, gains = learn(schedule, np.zeros(N), 16, rng, step_at=10, step=20.0 * SIGMA)
    assert schedule.restarts == 1
    assert np.mean(gains[10] == 1.0) > 0.9  # restarted a few via-points into the step
    assert np.mean(np.abs(true[11])) < 3 * SIGMA  # the step learned at k = 1
    assert np.var(true[15]) < 0.5 * SIGMA**2  # and averaged below one frame's noise again


def test_isolated_outliers_do_not_restart_it() -> None:
    rng = np.random.default_rng(6)
    schedule = DecreasingGain(N, 1, floor=1e-3)
    learn(schedule, np.zeros(N), 6, rng)
    for i in range(N):  # every seventh via-point way off, never three in a row
        schedule.observe(6, i, [30.0 if i % 7 == 0 else rng.normal(0.0, SIGMA)])
    assert schedule.restarts == 0


def test_restart_sends_every_via_point_back_to_gain_one() -> None:
    rng = np.random.default_rng(7)
    schedule = DecreasingGain(N, 1)
    learn(schedule, np.zeros(N), 5, rng)
    assert schedule.gain(0) < 1.0
    schedule.restart()
    assert all(schedule.gain(i) == 1.0 for i in range(N))
    assert all(schedule.phase(i) == GainPhase.FAST for i in range(N))


def test_the_noise_is_estimated_per_coordinate() -> None:
    rng = np.random.default_rng(8)
    schedule = DecreasingGain(N, 2, floor=1e-3)
    u = np.zeros((N, 2))
    sigma = np.array([1.0, 0.01])
    for j in range(6):
        y = -u + rng.normal(0.0, 1.0, (N, 2)) * sigma
        k = np.array([schedule.observe(j, i, y[i]) for i in range(N)])
        u = u + k[:, None] * y
    assert schedule.noise is not None
    np.testing.assert_allclose(schedule.noise, sigma, rtol=0.15)


def test_bad_input_is_refused_with_the_shape() -> None:
    schedule = DecreasingGain(4, 6)
    with pytest.raises(ShapeError, match=r"\(6,\)"):
        schedule.observe(0, 0, [1.0, 2.0])
    with pytest.raises(ValueError, match=r"via_index must be in \[0, 4\)"):
        schedule.observe(0, 4, np.zeros(6))
    with pytest.raises(ValueError, match="floor"):
        DecreasingGain(4, 6, floor=0.0)


def test_the_schedule_is_chosen_by_name() -> None:
    assert isinstance(gain_schedule("constant", 4, 6), ConstantGain)
    assert isinstance(gain_schedule(GainSchedule.DECREASING, 4, 6), DecreasingGain)
    with pytest.raises(ValueError, match="expected one of constant, decreasing"):
        gain_schedule("kalman", 4, 6)
