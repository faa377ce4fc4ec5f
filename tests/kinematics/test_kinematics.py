"""Kinematics on the nominal model: FK against PyBullet, IK, streaming IK."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pybullet as pb
import pybullet_data
import pytest

from vision_rc.config.cell import load_cell_config
from vision_rc.errors import ShapeError, UnreachableError
from vision_rc.kinematics import IKOptions, RobotModel, StreamingIK, solve_ik, solve_path
from vision_rc.transforms import invert, pose_error, transform_from_pos_quat

ARM6 = load_cell_config().urdf
KUKA = Path(pybullet_data.getDataPath()) / "kuka_iiwa" / "model.urdf"
XARM6 = Path(pybullet_data.getDataPath()) / "xarm" / "xarm6_robot.urdf"
MODELS = [(ARM6, "flange"), (KUKA, "lbr_iiwa_link_7"), (XARM6, "link6")]
IDS = ["arm6", "kuka_iiwa", "xarm6"]


def _pybullet_link_frames(urdf: Path, qs: np.ndarray, names: tuple[str, ...]) -> list:
    """World poses of every link's URDF frame, composed in float64 from the CoM frame
    (PyBullet's own worldLinkFramePosition is float32-accurate only)."""
    cid = pb.connect(pb.DIRECT)
    try:
        body = pb.loadURDF(str(urdf), useFixedBase=True, flags=pb.URDF_USE_INERTIA_FROM_FILE,
                           physicsClientId=cid)
        joints = {pb.getJointInfo(body, j, physicsClientId=cid)[1].decode(): j
                  for j in range(pb.getNumJoints(body, physicsClientId=cid))}
        out = []
        for q in qs:
            for name, value in zip(names, q, strict=True):
                pb.resetJointState(body, joints[name], float(value), physicsClientId=cid)
            frames = {}
            for j in range(pb.getNumJoints(body, physicsClientId=cid)):
                link = pb.getJointInfo(body, j, physicsClientId=cid)[12].decode()
                s = pb.getLinkState(body, j, computeForwardKinematics=True, physicsClientId=cid)
                frames[link] = (transform_from_pos_quat(s[0], s[1])
                                @ invert(transform_from_pos_quat(s[2], s[3])))
            out.append(frames)
        return out
    finally:
        pb.disconnect(physicsClientId=cid)


@pytest.mark.parametrize(("urdf", "flange"), MODELS, ids=IDS)
def test_fk_agrees_with_pybullet_to_1e_8(urdf: Path, flange: str) -> None:
    robot = RobotModel(urdf, flange)
    rng = np.random.default_rng(1)
    qs = rng.uniform(robot.limits.lower, robot.limits.upper, size=(20, robot.nq))
    frames = _pybullet_link_frames(urdf, qs, robot.joint_names)
    worst = 0.0
    for q, by_link in zip(qs, frames, strict=True):
        for link, T in by_link.items():
            worst = max(worst, float(np.max(np.abs(robot.frame_pose(q, link) - T))))
    assert worst < 1e-8


def test_jacobian_matches_finite_differences() -> None:
    robot = RobotModel(ARM6, "flange")
    q = np.array([0.1, 0.4, -0.5, 0.3, 0.6, -0.2])
    J = robot.jacobian(q)
    T0 = robot.fk(q)
    eps = 1e-7
    for j in range(robot.nq):
        dq = np.zeros(robot.nq)
        dq[j] = eps
        T1 = robot.fk(q + dq)
        # LOCAL twist: the motion of the flange expressed in the flange frame
        local = invert(T0) @ T1
        v = local[:3, 3] / eps
        w = np.array([local[2, 1], local[0, 2], local[1, 0]]) / eps
        np.testing.assert_allclose(J[:, j], np.concatenate([v, w]), atol=1e-5)


@pytest.mark.parametrize(("urdf", "flange"), MODELS, ids=IDS)
def test_ik_reaches_poses_from_a_nearby_seed(urdf: Path, flange: str) -> None:
    robot = RobotModel(urdf, flange)
    rng = np.random.default_rng(2)
    opts = IKOptions()
    for _ in range(10):
        mid = 0.5 * (robot.limits.lower + robot.limits.upper)
        span = 0.3 * (robot.limits.upper - robot.limits.lower)
        q_true = rng.uniform(mid - span, mid + span)
        target = robot.fk(q_true)
        q = solve_ik(robot, target, q_true + rng.normal(0, 0.05, robot.nq), opts)
        err = pose_error(target, robot.fk(q))
        assert np.linalg.norm(err[:3]) <= opts.position_tol_m
        assert np.linalg.norm(err[3:]) <= opts.rotation_tol_rad
        assert robot.within_limits(q)


def test_unreachable_pose_is_reported_not_approximated() -> None:
    robot = RobotModel(ARM6, "flange")
    target = robot.fk(np.zeros(6))
    target[:3, 3] = [2.5, 0.0, 1.0]  # beyond the 1.4 m reach
    with pytest.raises(UnreachableError, match="not reached"):
        solve_ik(robot, target, np.zeros(6))


def test_bad_inputs_are_refused() -> None:
    robot = RobotModel(ARM6, "flange")
    with pytest.raises(ShapeError):
        robot.fk(np.zeros(5))
    with pytest.raises(ShapeError):
        solve_ik(robot, np.eye(3), np.zeros(6))
    ik = StreamingIK(robot, np.zeros(6) + 0.1, 1e-3)
    bad = robot.fk(np.zeros(6) + 0.1)
    bad[0, 0] = np.nan
    with pytest.raises(ShapeError):
        ik.step(bad)
    with pytest.raises(ShapeError):
        ik.step(2.0 * robot.fk(np.zeros(6) + 0.1))  # not a rotation


def test_streaming_ik_refuses_every_target_that_is_not_a_finite_rigid_transform() -> None:
    robot = RobotModel(ARM6, "flange")
    q = np.zeros(6) + 0.1
    ik = StreamingIK(robot, q, 1e-3)
    good = robot.fk(q)
    for row, col, value in ((0, 3, np.inf), (1, 3, np.nan), (3, 0, 1e-9), (3, 3, 2.0),
                            (2, 2, np.inf), (1, 0, good[1, 0] + 1e-3)):
        bad = good.copy()
        bad[row, col] = value
        with pytest.raises(ShapeError, match="rigid"):
            ik.step(bad)
    with pytest.raises(ShapeError, match="shape"):
        ik.step(good[:3])
    assert np.array_equal(ik.q, q)  # nothing refused moved it
    assert np.allclose(ik.step(good), q)  # and the pose itself is taken


def _circle(robot: RobotModel, q0: np.ndarray, samples: int, radius: float) -> np.ndarray:
    T0 = robot.fk(q0)
    t = np.linspace(0, 2 * np.pi, samples)
    targets = np.tile(T0, (samples, 1, 1))
    targets[:, 1, 3] += radius * np.sin(t)
    targets[:, 2, 3] += radius * (np.cos(t) - 1)
    return targets


def test_streaming_ik_follows_a_path_continuously() -> None:
    robot = RobotModel(ARM6, "flange")
    q0 = np.array([0.0, 0.35, -0.55, 0.0, 0.7, 0.0])
    targets = _circle(robot, q0, 3000, 0.1)  # 0.2 m/s at 1 kHz
    ik = StreamingIK(robot, q0, 1e-3)
    qs = np.array([ik.step(T) for T in targets])
    for T, q in zip(targets[::100], qs[::100], strict=True):
        assert np.linalg.norm(pose_error(T, robot.fk(q))[:3]) < 1e-7
    steps = np.abs(np.diff(qs, axis=0))
    assert np.all(steps <= robot.limits.velocity * 1e-3)
    np.testing.assert_allclose(qs[-1], qs[0], atol=1e-5)  # closed path, same branch


def test_streaming_ik_refuses_a_jump_beyond_the_velocity_limits() -> None:
    robot = RobotModel(ARM6, "flange")
    q0 = np.array([0.0, 0.35, -0.55, 0.0, 0.7, 0.0])
    ik = StreamingIK(robot, q0, 1e-3)
    target = robot.fk(q0)
    target[1, 3] += 0.05  # 5 cm in one millisecond
    with pytest.raises(UnreachableError, match="rad/s"):
        ik.step(target)
    np.testing.assert_array_equal(ik.q, q0)  # state unchanged


def test_redundant_arm_keeps_its_posture_in_the_null_space() -> None:
    robot = RobotModel(KUKA, "lbr_iiwa_link_7")
    posture = np.array([0.0, 0.6, 0.0, -1.2, 0.0, 0.8, 0.0])
    targets = _circle(robot, posture, 2000, 0.08)
    free = StreamingIK(robot, posture, 1e-3, posture=posture)
    qs = np.array([free.step(T) for T in targets])
    for T, q in zip(targets[::200], qs[::200], strict=True):
        assert np.linalg.norm(pose_error(T, robot.fk(q))[:3]) < 1e-7
    # the null-space task holds the redundancy near the posture the whole way round
    assert np.max(np.abs(qs - posture)) < 0.6
    np.testing.assert_allclose(qs[-1], qs[0], atol=1e-3)


def test_solve_path_flags_a_configuration_jump() -> None:
    robot = RobotModel(ARM6, "flange")
    q0 = np.array([0.0, 0.35, -0.55, 0.0, 0.7, 0.0])
    targets = _circle(robot, q0, 50, 0.05)
    qs = solve_path(robot, targets, q0, max_joint_step_rad=0.1)
    assert qs.shape == (50, 6)
    far = targets.copy()
    far[25:, 1, 3] += 0.3
    with pytest.raises(UnreachableError, match="between poses 24 and 25"):
        solve_path(robot, far, q0, max_joint_step_rad=0.1)
