"""Placing the task, the marker and the camera for a robot (on the shipped arm6)."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import ARM6
from vision_rc.cellsetup.init import marker_intrinsics
from vision_rc.cellsetup.placement import (
    Placement,
    PlacementOptions,
    camera_T_task_at,
    place_cell,
    view_checks,
)
from vision_rc.config.calib import load_transform
from vision_rc.config.paths import CHECKOUT
from vision_rc.errors import ConfigError
from vision_rc.kinematics import RobotModel
from vision_rc.task.path import base_targets, fig15_via_points


@pytest.fixture(scope="module")
def robot() -> RobotModel:
    return RobotModel(ARM6, "flange")


@pytest.fixture(scope="module")
def placement(robot: RobotModel) -> Placement:
    camera, side = marker_intrinsics()
    return place_cell(robot, fig15_via_points(60), camera, side)


def test_the_task_frame_is_seen_as_the_checkouts_is() -> None:
    ours = load_transform(CHECKOUT / "calib" / "camera_T_task.yaml", "camera", "task")
    np.testing.assert_allclose(camera_T_task_at(1.25), ours, atol=1e-12)


def test_every_via_point_is_reached_away_from_limits_and_singularities(
        placement: Placement) -> None:
    options = PlacementOptions()
    assert len(placement.vias) == 60
    assert placement.worst_limit_margin_rad >= options.min_limit_margin_rad
    assert placement.worst_conditioning >= options.min_conditioning


def test_the_path_ik_from_home_reaches_the_placements_via_points(
        robot: RobotModel, placement: Placement) -> None:
    targets = base_targets(fig15_via_points(60), placement.base_T_camera,
                           placement.camera_T_task)
    for q, target in zip(placement.q_path, targets, strict=True):
        reached = robot.fk(q) @ placement.flange_T_marker
        np.testing.assert_allclose(reached, target, atol=1e-6)


def test_the_marker_faces_the_camera_in_view_at_every_via_point(placement: Placement) -> None:
    options = PlacementOptions()
    for via in placement.vias:
        assert via.problems(options) == []
        assert via.in_image and via.occluded_by is None
        assert via.view_angle_deg < 15.0
        assert 1.2 <= via.distance_m <= 1.3


def test_the_task_lies_in_front_of_the_robot_above_its_base(placement: Placement) -> None:
    origin = placement.base_T_task[:3, 3]
    assert origin[0] > 0.3 and abs(origin[1]) < 1e-6
    assert placement.base_T_task[2, 2] == pytest.approx(1.0)  # task z up


def test_a_camera_turned_away_sees_no_marker(robot: RobotModel, placement: Placement) -> None:
    camera, side = marker_intrinsics()
    turned = placement.base_T_camera.copy()
    turned[:3, :2] *= -1  # half a turn about the optical axis ...
    turned[:3, 1:3] *= -1  # ... then about x: looking away from the task
    base_T_marker = base_targets(fig15_via_points(60), placement.base_T_camera,
                                 placement.camera_T_task)
    checks = view_checks(robot, placement.q_path, base_T_marker, turned, camera, side,
                         PlacementOptions(), occlusion=False)
    assert all(not v.in_image for v in checks)


def test_a_camera_behind_the_robot_is_told_which_link_is_in_the_way(
        robot: RobotModel, placement: Placement) -> None:
    camera, side = marker_intrinsics()
    base_T_marker = base_targets(fig15_via_points(60), placement.base_T_camera,
                                 placement.camera_T_task)
    # on the far side of the robot, looking along task +x through it at the marker's back
    task_T_behind = np.eye(4)
    task_T_behind[:3, :3] = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
    task_T_behind[0, 3] = -1.25
    behind = placement.base_T_task @ task_T_behind
    checks = view_checks(robot, placement.q_path[:5], base_T_marker[:5], behind, camera, side,
                         PlacementOptions())
    for via in checks:
        assert via.view_angle_deg > 90.0
        assert "turned" in " ".join(via.problems(PlacementOptions()))
    assert all(via.occluded_by is not None for via in checks)


def test_a_path_out_of_reach_is_refused_with_the_reason(robot: RobotModel) -> None:
    camera, side = marker_intrinsics()
    huge = fig15_via_points(60, scale=8.0)
    with pytest.raises(ConfigError, match=r"no placement|none of"):
        place_cell(robot, huge, camera, side, options=PlacementOptions(samples=500,
                                                                       candidates=10))


def test_a_given_home_seeds_the_path_and_stays_the_home(robot: RobotModel) -> None:
    camera, side = marker_intrinsics()
    home = np.array([0.0, 0.35, -0.55, 0.0, 0.2, 0.0])  # the checkout's
    placement = place_cell(robot, fig15_via_points(60), camera, side, home=home)
    np.testing.assert_array_equal(placement.home, home)
    assert np.max(np.abs(placement.q_path[0] - home)) < 1.5
