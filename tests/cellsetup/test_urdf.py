"""A robot description made fit for the cell: the arm's chain, the rest held fixed."""

from __future__ import annotations

from pathlib import Path

import pytest

from conftest import ARM6
from vision_rc.cellsetup.urdf import arm_chain, prepare_urdf, resolve_mesh
from vision_rc.errors import ConfigError
from vision_rc.kinematics import RobotModel


def test_the_shipped_arm_is_used_as_it_is(tmp_path: Path) -> None:
    prepared = prepare_urdf(ARM6, "flange", tmp_path / "robot.urdf")
    assert not prepared.is_copy
    assert prepared.path == ARM6.resolve()
    assert not (tmp_path / "robot.urdf").exists()
    assert len(prepared.chain.joints) == 6


def test_the_pandas_fingers_are_held_fixed_in_a_copy_the_model_loads(
        panda_urdf: Path, tmp_path: Path) -> None:
    prepared = prepare_urdf(panda_urdf, "panda_hand_tcp", tmp_path / "robot.urdf")
    assert prepared.is_copy
    assert prepared.chain.held_fixed == ("panda_finger_joint1", "panda_finger_joint2")
    model = RobotModel(prepared.path, "panda_hand_tcp")
    assert model.joint_names == tuple(f"panda_joint{i}" for i in range(1, 8))
    first_mesh = prepared.path.read_text().split('mesh filename="')[1].split('"')[0]
    assert Path(first_mesh).is_absolute() and Path(first_mesh).is_file()


def test_a_flange_beyond_a_finger_is_refused_as_prismatic(panda_urdf: Path) -> None:
    with pytest.raises(ConfigError, match="prismatic"):
        arm_chain(panda_urdf, "panda_leftfinger")


def test_a_flange_with_too_few_joints_before_it_is_refused_with_the_count(
        ur5_urdf: Path) -> None:
    with pytest.raises(ConfigError, match="has 3 revolute joint"):
        arm_chain(ur5_urdf, "forearm_link")


def test_a_flange_that_is_not_a_link_is_refused_with_the_links(ur5_urdf: Path) -> None:
    with pytest.raises(ConfigError, match="tool0"):
        arm_chain(ur5_urdf, "tool")


def test_a_continuous_joint_becomes_revolute_with_a_turn_each_way(
        ur5_urdf: Path, tmp_path: Path) -> None:
    text = ur5_urdf.read_text().replace(
        '<joint name="wrist_3_joint" type="revolute">', '<joint name="wrist_3_joint" '
        'type="continuous">')
    src = tmp_path / "ur5_continuous.urdf"
    src.write_text(text)
    prepared = prepare_urdf(src, "tool0", tmp_path / "out" / "robot.urdf")
    assert prepared.chain.continuous == ("wrist_3_joint",)
    model = RobotModel(prepared.path, "tool0")
    assert model.limits.upper[5] == pytest.approx(6.283185307)


def test_package_uris_resolve_next_to_the_description(ur5_urdf: Path) -> None:
    found = resolve_mesh("package://example-robot-data/robots/ur_description/meshes/ur5/"
                         "collision/base.stl", ur5_urdf)
    assert found is not None and found.is_file()
    assert resolve_mesh("package://nowhere/at/all.stl", ur5_urdf) is None
