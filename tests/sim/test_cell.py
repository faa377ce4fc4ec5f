"""The simulated cell: setpoint interface, lockstep/realtime, encoders, truth, stability."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from vision_rc.config.calib import load_transform
from vision_rc.config.cell import CellConfig
from vision_rc.errors import FaultError
from vision_rc.kinematics import RobotModel
from vision_rc.sim import Cell, SetpointError
from vision_rc.sim.truth import load_sim_truth
from vision_rc.transforms import invert, pose_error


@pytest.fixture
def cell(default_config: CellConfig):
    with Cell(default_config, np.random.default_rng(0)) as c:
        yield c


def _ramp(q0: np.ndarray, q1: np.ndarray, samples: int) -> np.ndarray:
    s = 0.5 - 0.5 * np.cos(np.linspace(0, np.pi, samples))
    return q0 + s[:, None] * (q1 - q0)


def test_setpoints_outside_position_limits_are_refused_with_the_reason(cell: Cell) -> None:
    chunk = np.tile(cell.home, (10, 1))
    chunk[7, 2] = cell.limits.upper[2] + 0.01
    with pytest.raises(SetpointError, match=r"joint_3.* sample 7 .*position limit 1\.48"):
        cell.push_setpoints(0, chunk)
    assert cell.buffered_until == 0  # nothing was buffered


def test_setpoints_beyond_velocity_limits_are_refused_with_the_reason(cell: Cell) -> None:
    chunk = np.tile(cell.home, (10, 1))
    chunk[4:, 0] += 0.01  # 10 rad/s on joint 1 at sample 4
    with pytest.raises(SetpointError, match=r"joint_1.* sample 4 .*10 rad/s.*limit 2\.44"):
        cell.push_setpoints(0, chunk)
    # the first setpoint is checked against the one being held
    with pytest.raises(SetpointError, match="sample 0"):
        cell.push_setpoints(0, np.tile(cell.home + np.array([0.01, 0, 0, 0, 0, 0]), (3, 1)))


def test_chunks_must_be_contiguous_and_well_formed(cell: Cell) -> None:
    cell.push_setpoints(0, np.tile(cell.home, (5, 1)))
    with pytest.raises(SetpointError, match="expected 5"):
        cell.push_setpoints(6, np.tile(cell.home, (5, 1)))
    with pytest.raises(SetpointError, match="shape"):
        cell.push_setpoints(5, np.tile(cell.home[:5], (5, 1)))
    bad = np.tile(cell.home, (5, 1))
    bad[2, 1] = np.nan
    with pytest.raises(SetpointError, match="not finite"):
        cell.push_setpoints(5, bad)


def test_lockstep_never_runs_past_its_buffer(cell: Cell) -> None:
    cell.push_setpoints(0, np.tile(cell.home, (100, 1)))
    cell.run(500)
    assert cell.sample == 100
    with pytest.raises(FaultError, match="no setpoint for sample 100"):
        cell.step()
    assert cell.sample == 100


def test_realtime_underrun_holds_position_and_faults(make_config) -> None:
    config = make_config(mode="realtime")
    with Cell(config, np.random.default_rng(0)) as cell:
        target = cell.home + np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.002])
        cell.push_setpoints(0, _ramp(cell.home, target, 20))
        with pytest.raises(FaultError, match="underrun at sample 20"):
            cell.run(40)
        assert cell.sample == 21
        assert cell.faults and "underrun" in cell.faults[0]
        # it keeps holding the last setpoint; new setpoints start at the current sample
        assert cell.next_setpoint_sample == 21
        assert cell.holding and cell.buffer_end == 20
        assert np.array_equal(cell.held_setpoint, target)
        # ... and at the held setpoint: not where the path would be by now (a small jump,
        # within the velocity limit), only a re-entry from the hold
        ahead = target + np.array([0.0, 0.0, 0.0, 0.0, 0.0, 1e-4])
        with pytest.raises(SetpointError, match=r"holds its last setpoint.*'.*' at sample 21"):
            cell.push_setpoints(21, np.tile(ahead, (10, 1)))
        assert cell.holding
        cell.push_setpoints(21, np.vstack([np.tile(target, (5, 1)), _ramp(target, ahead, 5)]))
        assert not cell.holding
        cell.run(31)
        assert cell.sample == 31


def test_holding_still_does_not_drift(cell: Cell) -> None:
    cell.push_setpoints(0, np.tile(cell.home, (2000, 1)))
    trace = cell.run(2000, record=True)
    assert trace is not None
    assert np.max(np.abs(trace.link_positions - trace.link_positions[0])) < 1e-6
    assert np.max(np.abs(trace.encoders - trace.encoders[0])) <= 6e-8 + 1e-15


def test_step_response_settles_with_a_bandwidth_in_the_5_15_hz_class(cell: Cell) -> None:
    target = cell.home + 0.02
    start = cell.encoders()
    cell.push_setpoints(0, np.vstack([_ramp(cell.home, target, 30), np.tile(target, (1500, 1))]))
    trace = cell.run(1530, record=True)
    assert trace is not None
    progress = (trace.encoders - start) / (target - start + trace.encoders[-1] - target)
    # 63 % of the final value within 10..60 ms after the ramp: first-order-like 3..16 Hz
    t63 = np.array([np.argmax(progress[30:, j] > 0.63) for j in range(cell.nq)]) * 1e-3
    assert np.all((t63 > 0.01) & (t63 < 0.06)), t63
    final = trace.encoders[-200:]
    assert np.max(np.ptp(final, axis=0)) < 1e-6  # settled, no limit cycle


def test_encoders_are_quantised_and_do_not_see_the_elasticity(cell: Cell) -> None:
    y = cell.encoders()
    np.testing.assert_allclose(np.round(y / 6e-8) * 6e-8, y, atol=1e-15)
    # gravity twists the transmissions of the shoulder and elbow; the encoders are on the
    # motor side, so they differ from the link angles by that twist
    twist = np.abs(cell.link_positions() - y)
    assert twist[1] > 1e-4 and twist[2] > 1e-4


def test_encoder_noise_is_seeded(make_config) -> None:
    config = make_config(noise=1e-5)

    def readings(seed: int) -> np.ndarray:
        with Cell(config, np.random.default_rng(seed)) as cell:
            cell.push_setpoints(0, np.tile(cell.home, (50, 1)))
            trace = cell.run(50, record=True)
            assert trace is not None
            return trace.encoders

    a, b, c = readings(1), readings(1), readings(2)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    assert 3e-6 < np.std(np.diff(a[:, 5])) < 3e-5


def test_the_true_robot_is_not_the_nominal_model(cell: Cell, default_config: CellConfig) -> None:
    nominal = RobotModel(default_config.urdf, default_config.flange_link)
    q = cell.link_positions()
    err = pose_error(cell.base_T_flange(), nominal.fk(q))
    # six joints placed 1 mm / 0.1 deg off: millimetres at the flange
    assert 0.5e-3 < np.linalg.norm(err[:3]) < 10e-3
    assert np.radians(0.05) < np.linalg.norm(err[3:]) < np.radians(1.0)
    assert len(cell.true_robot.placement_errors) == 6
    for e in cell.true_robot.placement_errors:
        assert np.linalg.norm(e.offset_m) == pytest.approx(1e-3)
        assert np.degrees(np.linalg.norm(e.rotvec_rad)) == pytest.approx(0.1)


def test_truth_is_the_true_marker_in_the_task_frame(cell: Cell,
                                                    default_config: CellConfig) -> None:
    truth = cell.truth()
    camera_T_task = load_transform(default_config.camera_T_task)
    base_T_task = cell.truth_config.base_T_camera @ camera_T_task
    expected = invert(base_T_task) @ cell.base_T_flange() @ cell.truth_config.flange_T_marker
    np.testing.assert_allclose(truth.task_T_marker, expected, atol=1e-12)
    assert truth.sample == cell.sample and truth.stamp_ns == 0


def test_a_seven_dof_arm_from_pybullet_data_runs_stably(make_config) -> None:
    config = make_config(urdf="pybullet_data:kuka_iiwa/model.urdf",
                        flange="lbr_iiwa_link_7", home="[0.0, 0.6, 0.0, -1.2, 0.0, 0.8, 0.0]")
    with Cell(config, np.random.default_rng(0)) as cell:
        assert cell.nq == 7
        # joints 2 and 4 cross zero: axes 1 and 3, then 3 and 5, align on the way
        target = cell.home + np.array([0.3, -0.8, 0.4, 1.3, -0.4, 0.3, 0.5])
        cell.push_setpoints(0, np.vstack([_ramp(cell.home, target, 1500),
                                          np.tile(target, (500, 1))]))
        trace = cell.run(2000, record=True)
        assert trace is not None
        assert np.all(np.isfinite(trace.link_positions))
        assert np.max(np.abs(trace.encoders[-1] - target)) < 0.05
        assert np.max(np.ptp(trace.encoders[-100:], axis=0)) < 1e-4


def test_move_chunk_is_a_smooth_lead_in_within_the_limits(cell: Cell) -> None:
    target = cell.home + np.array([0.2, -0.1, 0.15, 0.3, -0.2, 0.4])
    chunk = cell.move_chunk(target)
    np.testing.assert_allclose(chunk[-1], target)
    speed = np.abs(np.diff(np.vstack([cell.home, chunk]), axis=0)) / cell.Ts
    assert np.all(speed.max(axis=0) <= 0.25 * cell.limits.velocity + 1e-9)
    cell.push_setpoints(0, chunk)  # accepted as it is
    cell.run(len(chunk))
    assert cell.sample == len(chunk)


def test_pybullet_datas_xarm6_with_package_meshes_runs(make_config) -> None:
    config = make_config(urdf="pybullet_data:xarm/xarm6_robot.urdf", flange="link6",
                         home="[0.0, -0.3, -0.6, 0.0, 0.9, 0.0]")
    # a perfectly repeatable robot: varying friction would let a held joint creep
    truth = dataclasses.replace(load_sim_truth(config.sim_truth), repeatability=None)
    with Cell(config, np.random.default_rng(0), truth=truth) as cell:
        target = cell.home + np.array([0.3, -0.2, 0.2, 0.4, -0.3, 0.5])
        chunk = cell.move_chunk(target)
        cell.push_setpoints(0, np.vstack([chunk, np.tile(target, (800, 1))]))
        trace = cell.run(len(chunk) + 800, record=True)
        assert trace is not None
        assert np.max(np.abs(trace.encoders[-1] - target)) < 0.02  # gravity sag, no comp.
        assert np.max(np.ptp(trace.encoders[-100:], axis=0)) < 1e-6
        # the meshes were found from the temporary true URDF: the robot is visible
        frame = cell.render()
        assert np.mean(frame.depth > 0) > 0.005


def test_torque_limits_hold_on_a_violent_move(cell: Cell) -> None:
    # full-speed cosine move of the shoulder: accelerations the drive cannot deliver
    target = cell.home + np.array([0.0, 0.6, 0.0, 0.0, 0.0, 0.0])
    chunk = cell.move_chunk(target, speed_scale=1.0)
    cell.push_setpoints(0, np.vstack([chunk, np.tile(target, (1500, 1))]))
    limit = cell.drives.gains.torque_limit
    saturated = 0
    peak = np.zeros(cell.nq)
    for k in range(0, len(chunk) + 1500, 10):
        cell.run(k + 10)
        peak = np.maximum(peak, np.abs(cell.motor_torques()))
        saturated += int(cell.drives.saturated[1])
    assert saturated > 0
    assert np.all(peak <= limit + 1e-9)
    assert abs(cell.encoders()[1] - target[1]) < 5e-3  # recovers, no windup, no blow-up
