"""The simulated servo drive: exact block simulation, steady state, sane closed loop."""

from __future__ import annotations

import numpy as np
import pytest

from vision_rc.compare.paper_setup import paper_scenario
from vision_rc.errors import ConfigError, ShapeError
from vision_rc.plants.servo import DCMotor, DriveTuning, ServoDrive, maxon_re25_118743


@pytest.fixture(scope="module")
def drive() -> ServoDrive:
    return ServoDrive.standard()


def test_closed_loop_is_stable_with_unit_static_gain(drive: ServoDrive) -> None:
    assert drive.spectral_radius < 1.0
    g0 = drive.frequency_response([1e-3])[0]
    # the position loop has an integrator: unit gain, phase lag -> 0 (here 1e-3 rad/s)
    assert abs(abs(g0) - 1.0) < 1e-9
    assert abs(np.angle(g0)) < 1e-5


def test_step_response_settles_without_overshoot(drive: ServoDrive) -> None:
    U = np.zeros((3000, 2))
    U[:, 0] = 1.0
    Y, _ = drive.simulate(np.zeros(8), U)
    assert Y[:, 0].max() < 1.01
    assert abs(Y[-1, 0] - 1.0) < 1e-3


def test_constant_load_torque_leaves_no_position_error(drive: ServoDrive) -> None:
    U = np.zeros((20000, 2))
    U[:, 1] = 10e-3  # N m, held
    Y, _ = drive.simulate(np.zeros(8), U)
    assert abs(Y[100, 0]) > 1e-6  # it does push the shaft away first
    assert abs(Y[-1, 0]) < 1e-7  # the velocity PI integral removes it


def test_lifted_block_equals_sample_by_sample(drive: ServoDrive) -> None:
    rng = np.random.default_rng(1)
    lifted = drive.lifted(100)
    x0 = rng.normal(size=8) * 1e-2
    U = rng.normal(size=(300, 2)) * np.array([0.1, 1e-3])
    Y_ref, x_ref = drive.simulate(x0, U)
    x = x0
    blocks = []
    for b in range(3):
        Y, x = lifted.step(x, U[b * 100:(b + 1) * 100, 0], U[b * 100:(b + 1) * 100, 1])
        blocks.append(Y)
    np.testing.assert_allclose(np.concatenate(blocks), Y_ref, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(x, x_ref, rtol=1e-9, atol=1e-12)


def test_lifted_step_refuses_wrong_block_length(drive: ServoDrive) -> None:
    lifted = drive.lifted(10)
    with pytest.raises(ShapeError, match=r"\(10,\)"):
        lifted.step(np.zeros(8), np.zeros(9), np.zeros(9))


def test_periodic_state_repeats_after_one_period() -> None:
    sc = paper_scenario()
    K = sc.period_samples
    U = np.stack([sc.setpoint_window(0, K), sc.torque_window(0, K)], axis=1)
    Y1, x1 = sc.drive.simulate(sc.initial_state, U)
    np.testing.assert_allclose(x1, sc.initial_state, atol=1e-9)
    Y2, _ = sc.drive.simulate(x1, U)
    np.testing.assert_allclose(Y2[:, 0], Y1[:, 0], atol=1e-10)


def test_scenario_time_base_puts_via_points_at_knots() -> None:
    sc = paper_scenario()
    assert (sc.n, sc.N, sc.m) == (50, 100, 2)
    assert sc.Ttot == pytest.approx(0.5)
    for j, i in ((0, 0), (0, 17), (3, 49)):
        k = (j * sc.n + i + sc.m) * sc.N
        assert sc.setpoint_window(k, k + 1)[0] == pytest.approx(sc.via_points[i], abs=1e-12)


def test_span_tables_equal_the_sample_windows() -> None:
    sc = paper_scenario()
    for span in (0, 1, 2, 51, 173):
        k = span * sc.N
        np.testing.assert_array_equal(sc.span_setpoints(span), sc.setpoint_window(k, k + sc.N))
        np.testing.assert_array_equal(sc.span_torques(span), sc.torque_window(k, k + sc.N))


def test_motor_data_is_checked() -> None:
    good = maxon_re25_118743()
    assert good.inertia == pytest.approx(3 * 10.3e-7)
    with pytest.raises(ConfigError, match="resistance"):
        DCMotor(**{**vars(good), "resistance": -1.0})
    with pytest.raises(ConfigError, match="Ts"):
        DriveTuning.standard(good, 0.0)
    with pytest.raises(ConfigError, match="load_inertia_ratio"):
        maxon_re25_118743(float("nan"))
