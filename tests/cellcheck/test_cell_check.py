"""``vision-rc cell check``: our cell passes; a bad cell exits 1 naming each problem and its fix.

The bad cells are the checkout's calib/ copied into tmp_path with one thing changed: the
task (with its camera) moved out of the robot's reach, the camera moved behind the
marker, a knot span too short for the joint speed limits.
"""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import numpy as np
import pytest

from vision_rc.apps.cell import main as cell_main
from vision_rc.cellsetup.check import check_cell_usable, manipulability
from vision_rc.config.calib import load_transform, save_transform
from vision_rc.config.cell import load_cell_config
from vision_rc.config.launch import load_launch_file

ROOT = Path(__file__).resolve().parents[2]
CALIB = ROOT / "calib"


@pytest.fixture
def cell(tmp_path) -> Path:
    """A copy of the checkout's cell (calib/) to spoil."""
    for f in CALIB.iterdir():
        if f.is_file():
            shutil.copy(f, tmp_path / f.name)
    return tmp_path / "cell.toml"


def check(cell: Path, capsys, *extra: str) -> tuple[int, str]:
    code = cell_main(["check", str(cell), *extra])
    return code, capsys.readouterr().out


def test_our_cell_passes(capsys):
    code, out = check(CALIB / "cell.toml", capsys)
    assert code == 0, out
    assert "usable: every via-point is reached, fast enough and seen" in out


def test_our_launch_file_passes_with_its_own_knot_span(capsys):
    code, out = check(ROOT / "services" / "cell.toml", capsys, "--json")
    assert code == 0
    result = json.loads(out)
    assert result["usable"] and result["T"] == 0.25 and result["fixes"] == []
    assert len(result["vias"]) == 60
    via = result["vias"][0]
    assert via["reached"] and via["usable"] and len(via["q"]) == 6
    assert via["manipulability"] > 0 and 0 < via["speed_factor"] < 1
    assert via["camera"]["in_image"] and 1.0 < via["camera"]["distance_m"] < 1.5
    assert via["camera"]["view_angle_deg"] < 45 and via["camera"]["side_px"] > 40


def test_manipulability_is_yoshikawas_measure():
    J = np.diag([1.0, 2.0, 3.0, 1.0, 1.0, 0.5])
    assert manipulability(J) == pytest.approx(3.0)
    J[5] = 0.0  # a lost direction: singular
    assert manipulability(J) == 0.0


def test_a_task_out_of_reach_exits_1_and_says_how_far_to_move_it(cell, capsys):
    # camera and task together 1.5 m farther out along the base x axis: the same view
    base_T_camera = load_transform(cell.parent / "base_T_camera.yaml", "base", "camera")
    base_T_camera[0, 3] += 1.5
    save_transform(cell.parent / "base_T_camera.yaml", base_T_camera, "base", "camera")
    code, out = check(cell, capsys)
    assert code == 1, out
    assert "NOT usable: 60 of 60 via-points fail" in out
    assert "not reached" in out
    fix = next(line for line in out.splitlines() if "IK does not reach" in line)
    moved = float(re.search(r"move the task about (\d+) mm toward the robot", fix).group(1))
    assert 300 < moved < 2000  # the cell was moved 1.5 m: most of that back
    direction = re.search(r"along \(([^)]*)\) in the base frame", fix).group(1)
    assert float(direction.split(",")[0]) < -0.5  # back toward the robot, along -x
    assert "base_T_camera" in fix and "camera_T_task" in fix


def test_a_camera_behind_the_marker_exits_1_and_says_to_put_it_in_front(cell, capsys):
    # the task stays where it is; the camera goes to the other side of it, looking back
    base_T_camera = load_transform(cell.parent / "base_T_camera.yaml", "base", "camera")
    camera_T_task = load_transform(cell.parent / "camera_T_task.yaml", "camera", "task")
    flip = np.diag([-1.0, -1.0, 1.0, 1.0])  # 180 deg about the task's z axis
    save_transform(cell.parent / "base_T_camera.yaml",
                   base_T_camera @ camera_T_task @ flip @ np.linalg.inv(camera_T_task),
                   "base", "camera")
    save_transform(cell.parent / "camera_T_task.yaml", camera_T_task @ flip, "camera", "task")
    result = check_cell_usable(load_cell_config(cell))
    assert all(v.reached for v in result.vias)  # the robot is asked for the same poses
    code, out = check(cell, capsys)
    assert code == 1, out
    assert "marker turned" in out and "deg from the camera" in out
    assert any("the marker faces away from the camera" in f and
               "put the camera in front of the marker's face (base_T_camera)" in f
               for f in result.fixes), result.fixes


def test_a_knot_span_too_short_for_the_speed_limits_exits_1_and_names_a_longer_one(
        cell, capsys):
    cell.write_text(re.sub(r"(?m)^T = 0\.5\b", "T = 0.005", cell.read_text()))
    result = check_cell_usable(load_cell_config(cell))
    assert result.speed_factor > 1
    code, out = check(cell, capsys)
    assert code == 1, out
    assert "joint speed" in out and "x its limit" in out
    fix = next(line for line in out.splitlines() if "is too short" in line)
    assert "T = 0.005 s is too short" in fix
    longer = float(re.search(r"use T >= ([0-9.]+) s", fix).group(1))
    assert longer >= 0.005 * result.speed_factor
    faster = cell.read_text().replace("T = 0.005", f"T = {longer}")
    cell.write_text(faster)
    assert check_cell_usable(load_cell_config(cell)).usable  # the fix it names works


def test_a_cell_whose_files_do_not_load_exits_2(cell, capsys):
    (cell.parent / "camera_T_task.yaml").write_text("not: a transform\n")
    assert cell_main(["check", str(cell)]) == 2
    assert "camera_T_task.yaml" in capsys.readouterr().err


def test_launch_refuses_to_start_a_cell_that_fails_the_check(cell, tmp_path, capsys):
    from vision_rc.apps.launch import main as launch_main

    base_T_camera = load_transform(cell.parent / "base_T_camera.yaml", "base", "camera")
    base_T_camera[0, 3] += 1.5
    save_transform(cell.parent / "base_T_camera.yaml", base_T_camera, "base", "camera")
    launch = load_launch_file(ROOT / "tests" / "data" / "record.toml",
                              overrides={"cell.config": str(cell)})
    path = launch.write(tmp_path / "launch.toml")
    assert launch_main([str(path), "--out", str(tmp_path / "run"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "the cell check failed; nothing started" in err
    assert "IK does not reach" in err and "move the task about" in err
    assert not (tmp_path / "run" / "logs").exists()  # no service was started


def test_the_rcs_streaming_ik_refuses_a_jump_on_the_path_and_names_its_via_point():
    from vision_rc.cellsetup.streaming import rc_flange_stream, stream_path
    from vision_rc.kinematics import RobotModel

    cfg = load_cell_config(CALIB / "cell.toml")
    launch = load_launch_file(ROOT / "services" / "cell.toml")
    task = launch.task()
    robot = RobotModel(cfg.urdf, cfg.flange_link)
    flange, via = rc_flange_stream(task.base_T_marker, task.flange_T_marker, cfg.degree,
                                   cfg.N, 2)
    smooth = stream_path(robot, flange[:3 * cfg.N], via[:3 * cfg.N], np.asarray(cfg.home),
                         cfg.Ts)
    assert smooth.ok and np.all(smooth.speed_factor < 1)
    jumped = flange[:3 * cfg.N].copy()
    jumped[cfg.N + 7:, :3, 3] += [0.0, 0.0, 0.05]  # 50 mm in one sample
    result = stream_path(robot, jumped, via[:3 * cfg.N], np.asarray(cfg.home), cfg.Ts)
    assert not result.ok
    assert result.failure.sample == cfg.N + 7 and result.failure.via == via[cfg.N + 7]
    assert "more than its bound" in result.failure.reason
    assert len(result.q) == cfg.N + 7  # the samples before the jump


def test_a_lead_in_too_short_to_reach_the_path_from_home_exits_1_and_names_a_longer_one(
        cell, tmp_path, capsys):
    text = cell.read_text().replace("home = [0.0, 0.35, -0.55, 0.0, 0.2, 0.0]",
                                    "home = [0.6, 0.35, -0.55, 0.0, 0.2, 0.0]")
    cell.write_text(text)
    launch = load_launch_file(ROOT / "services" / "cell.toml",
                              overrides={"cell.config": str(cell), "scenario.lead_in_s": 0.25})
    path = launch.write(tmp_path / "launch.toml")
    code, out = check(path, capsys)
    assert code == 1, out
    fix = next(line for line in out.splitlines() if "lead-in" in line and "raise" in line)
    assert "raise [scenario] lead_in_s to about" in fix
    longer = float(re.search(r"lead_in_s to about ([0-9.]+) s", fix).group(1))
    assert longer > 0.25
    launch = load_launch_file(ROOT / "services" / "cell.toml",
                              overrides={"cell.config": str(cell),
                                         "scenario.lead_in_s": longer + 0.25})
    code, out = check(launch.write(tmp_path / "launch2.toml"), capsys)
    assert code == 0, out  # the fix it names works
