"""Paths from a file: ``[scenario] path = "<file>.csv"`` in the task frame or in joint space.

What a file must hold (and what it is refused for, with the line and the reason), that
``n`` comes from the file, and that the workspace cell and the joint-space run both take
the checkout's own path files in calib/paths/.
"""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import numpy as np
import pytest

from vision_rc.apps.run import joint_via_points
from vision_rc.apps.run import main as run_main
from vision_rc.config.cell import load_cell_config
from vision_rc.config.launch import load_launch_file
from vision_rc.errors import ConfigError
from vision_rc.kinematics import RobotModel, solve_path
from vision_rc.task.path import (
    TASK_R_MARKER,
    PathSpace,
    fig15_via_points,
    flange_targets,
    load_path_file,
)

ROOT = Path(__file__).resolve().parents[2]
CALIB = ROOT / "calib"
RECTANGLE = CALIB / "paths" / "rounded_rectangle.csv"
JOINT_LOOP = CALIB / "paths" / "arm6_joint_loop.csv"


def _circle(n: int = 12, radius: float = 0.1) -> np.ndarray:
    t = 2 * np.pi * np.arange(n) / n
    return np.column_stack([np.zeros(n), radius * np.cos(t), radius * np.sin(t),
                            np.tile([1.2092, 1.2092, 1.2092], (n, 1))])


def _write(path: Path, rows: np.ndarray, header: str = "x,y,z,rx,ry,rz") -> Path:
    path.write_text(header + "\n" + "\n".join(",".join(repr(float(v)) for v in row)
                                              for row in rows) + "\n")
    return path


def _cell(tmp_path: Path, scenario: str) -> Path:
    """The checkout's cell in tmp_path with its [scenario] table replaced."""
    for f in CALIB.glob("*.yaml"):
        shutil.copy(f, tmp_path / f.name)
    text = (CALIB / "cell.toml").read_text()
    text = re.sub(r"\[scenario\]\n(?:[^\[]*\n)", f"[scenario]\n{scenario}\nT = 0.5\n\n", text)
    (tmp_path / "cell.toml").write_text(text)
    return tmp_path / "cell.toml"


def refused(path: Path, *fragments: str, **kwargs) -> str:
    with pytest.raises(ConfigError) as info:
        load_path_file(path, **kwargs)
    message = str(info.value)
    for fragment in (str(path), *fragments):
        assert fragment in message, message
    return message


# -- what a path file holds --------------------------------------------------------------

def test_a_task_frame_file_gives_its_poses_row_by_row(tmp_path):
    rows = _circle()
    path = load_path_file(_write(tmp_path / "circle.csv", rows))
    assert path.space is PathSpace.WORKSPACE and path.n == 12
    poses = path.task_T_marker()
    np.testing.assert_allclose(poses[:, :3, 3], rows[:, :3])
    np.testing.assert_allclose(poses[3, :3, :3], TASK_R_MARKER, atol=1e-4)


def test_a_joint_space_file_is_told_by_its_header(tmp_path):
    t = 2 * np.pi * np.arange(10) / 10
    rows = np.column_stack([0.1 * np.sin(t), 0.1 * np.cos(t), np.zeros((10, 4))])
    path = load_path_file(_write(tmp_path / "q.csv", rows, "q1,q2,q3,q4,q5,q6"))
    assert path.space is PathSpace.JOINT and path.rows.shape == (10, 6)


def test_the_checkouts_path_files_load():
    rect = load_path_file(RECTANGLE, degree=3, r=4)
    assert rect.space is PathSpace.WORKSPACE and rect.n == 40
    angles = np.degrees(np.linalg.norm(rect.rows[:, 3:] - rect.rows[0, 3:], axis=1))
    assert 1.0 < angles.max() < 15.0  # the tool tilts along the path, by a few degrees
    assert load_path_file(JOINT_LOOP).space is PathSpace.JOINT


# -- what it is refused for ----------------------------------------------------------

def test_a_repeated_closing_point_is_refused_as_not_closed(tmp_path):
    rows = _circle()
    path = _write(tmp_path / "p.csv", np.vstack([rows, rows[:1]]))
    refused(path, "line 14", "repeats the first point (line 2)", "periodic",
            "delete the last row")


def test_an_open_path_is_refused_as_not_closed(tmp_path):
    rows = _circle(24)[:13]  # half a circle: the step back is a diameter
    path = _write(tmp_path / "p.csv", rows)
    refused(path, "line 14", "not closed", "times the median step",
            "end it where it can step back to its start")


def test_a_repeated_point_is_refused_with_its_line(tmp_path):
    rows = _circle()
    path = _write(tmp_path / "p.csv", np.insert(rows, 5, rows[4], axis=0))
    refused(path, "line 7", "repeats the point of line 6", "delete the repeated row")


def test_a_nan_is_refused_with_its_line_and_column(tmp_path):
    rows = _circle()
    rows[3, 2] = np.nan
    path = _write(tmp_path / "p.csv", rows)
    refused(path, "line 5", "z = 'nan'", "finite number")


def test_too_few_via_points_for_the_rc_are_refused(tmp_path):
    path = _write(tmp_path / "p.csv", _circle(6))
    refused(path, "6 via-points is too few", "r = 4", "n > r + m + 1 = 7", "at least 8",
            degree=3, r=4)


def test_an_unknown_header_is_refused_with_both_known_ones(tmp_path):
    path = _write(tmp_path / "p.csv", _circle(), "x,y,z,qx,qy,qz")
    refused(path, "line 1", "x,y,z,rx,ry,rz", "q1,q2,...,qN")


def test_a_joint_path_where_a_task_path_is_needed_is_refused(tmp_path):
    path = _write(tmp_path / "q.csv", np.eye(8)[:, :6] * 0.1 + 0.01, "q1,q2,q3,q4,q5,q6")
    refused(path, "joint path", "workspace path is needed", space="workspace")


# -- in the cell file ----------------------------------------------------------------

def test_with_a_path_file_n_comes_from_the_file(tmp_path):
    _write(tmp_path / "circle.csv", _circle(16))
    cfg = load_cell_config(_cell(tmp_path, 'path = "circle.csv"'))
    assert cfg.n == 16 and cfg.path_file == tmp_path / "circle.csv"


def test_an_n_that_disagrees_with_the_file_is_refused(tmp_path):
    _write(tmp_path / "circle.csv", _circle(16))
    cell = _cell(tmp_path, 'path = "circle.csv"\nn = 60')
    with pytest.raises(ConfigError, match=r"n = 60 but the path file .*circle.csv holds 16 "
                                          r"via-points.*set n = 16 or leave n out"):
        load_cell_config(cell)


def test_a_bad_path_file_is_refused_naming_the_cell_field_and_the_line(tmp_path):
    rows = _circle(16)
    rows[2, 0] = np.inf
    _write(tmp_path / "circle.csv", rows)
    with pytest.raises(ConfigError, match=r"\[scenario\] path: .*circle.csv line 4"):
        load_cell_config(_cell(tmp_path, 'path = "circle.csv"'))


def test_the_default_is_still_the_fig15_curve():
    cfg = load_cell_config(CALIB / "cell.toml")
    assert cfg.path_file is None and cfg.n == 60
    launch = load_launch_file(ROOT / "services" / "cell.toml")
    np.testing.assert_array_equal(launch.task().task_T_marker, fig15_via_points(60))
    assert "path" not in launch.summary_header()


# -- both spaces run on the checkout's own files --------------------------------------

def test_the_workspace_cell_builds_the_rectangle_and_ik_reaches_every_point(tmp_path):
    shutil.copy(RECTANGLE, tmp_path / RECTANGLE.name)
    cell = _cell(tmp_path, f'path = "{RECTANGLE.name}"')
    launch = load_launch_file(ROOT / "services" / "cell.toml",
                              overrides={"cell.config": str(cell), "scenario.n": None})
    task = launch.task()
    cfg = launch.cell_config
    assert cfg.n == 40 and len(task.base_T_marker) == 40
    assert launch.summary_header()["path"] == RECTANGLE.name
    np.testing.assert_allclose(task.task_T_marker, load_path_file(RECTANGLE).task_T_marker())
    robot = RobotModel(cfg.urdf, cfg.flange_link)
    q = solve_path(robot, flange_targets(task.base_T_marker, task.flange_T_marker), cfg.home,
                   posture=cfg.home, max_joint_step_rad=0.5 * robot.limits.velocity * cfg.T)
    reached = np.array([robot.fk(qi) for qi in q]) @ task.flange_T_marker
    np.testing.assert_allclose(reached[:, :3, 3], task.base_T_marker[:, :3, 3], atol=1e-5)


def test_a_launch_file_cannot_take_a_joint_path(tmp_path):
    shutil.copy(JOINT_LOOP, tmp_path / JOINT_LOOP.name)
    cell = _cell(tmp_path, f'path = "{JOINT_LOOP.name}"')
    with pytest.raises(ConfigError, match=r"joint-space path.*vision-rc run --space joint"):
        load_launch_file(ROOT / "services" / "cell.toml",
                         overrides={"cell.config": str(cell), "scenario.n": None})


def test_the_joint_run_takes_a_joint_path_files_rows_as_its_via_points(tmp_path):
    shutil.copy(JOINT_LOOP, tmp_path / JOINT_LOOP.name)
    cfg = load_cell_config(_cell(tmp_path, f'path = "{JOINT_LOOP.name}"\nspace = "joint"'))
    np.testing.assert_array_equal(joint_via_points(cfg, cfg.n), load_path_file(JOINT_LOOP).rows)


@pytest.mark.slow
@pytest.mark.parametrize("source", [JOINT_LOOP, RECTANGLE], ids=["joint path", "task path"])
def test_vision_rc_run_learns_on_a_path_file(tmp_path, source, capsys):
    shutil.copy(source, tmp_path / source.name)
    cell = _cell(tmp_path, f'path = "{source.name}"')
    out = tmp_path / "summary.json"
    assert run_main(["--space", "joint", "--config", str(cell), "--cycles", "3", "--quiet",
                     "--summary", str(out)]) == 0
    summary = json.loads(out.read_text())
    assert summary["n"] == 40 and summary["path"] == source.name
    # the encoders at the knots (what the joint-space rc learns from) converge
    first, last = (summary["cycles"][k]["measured"]["knot_rms"] for k in (0, -1))
    assert last < first / 30
