"""`vision-rc cell init` on real robot descriptions: a folder the loaders and the run take."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from conftest import ARM6
from vision_rc.apps.cell import main
from vision_rc.apps.run import joint_via_points
from vision_rc.cellsetup.init import CAMERA_ERROR, CellInit, init_cell
from vision_rc.cellsetup.placement import PlacementOptions
from vision_rc.config.calib import load_transform
from vision_rc.config.cell import load_cell_config
from vision_rc.config.launch import load_launch_file
from vision_rc.errors import ConfigError
from vision_rc.kinematics import RobotModel
from vision_rc.sim.truth import load_sim_truth
from vision_rc.transforms import invert, rotation_angle


def _check_folder(done: CellInit) -> None:
    cfg = load_cell_config(done.cell_file)
    launch = load_launch_file(done.launch_file)
    assert launch.cell_config.urdf == cfg.urdf
    truth = load_sim_truth(cfg.sim_truth)
    model = RobotModel(cfg.urdf, cfg.flange_link)
    # the run's own IK from the cell file's home finds the placement's joint via-points
    vias = joint_via_points(cfg, cfg.n, model)
    np.testing.assert_allclose(vias, done.placement.q_path, atol=1e-6)
    options = PlacementOptions()
    for via in done.placement.vias:
        assert via.problems(options) == [], via
    # the deliberate camera error is the checkout's: 21.5 mm, 2.5 deg
    nominal = load_transform(cfg.base_T_camera, "base", "camera")
    delta = invert(truth.base_T_camera) @ nominal
    assert np.linalg.norm(delta[:3, 3]) == pytest.approx(np.linalg.norm(CAMERA_ERROR[0]))
    assert np.degrees(rotation_angle(delta[:3, :3])) == pytest.approx(2.5)
    assert truth.payload is not None and truth.payload.mass_kg == 3.0


def test_the_ur5_gets_a_cell_the_loaders_and_the_run_take(ur5_urdf: Path,
                                                          tmp_path: Path) -> None:
    done = init_cell(tmp_path / "ur5", ur5_urdf, "tool0")
    assert not done.urdf.is_copy
    _check_folder(done)


def test_the_panda_gets_a_cell_with_its_fingers_held_fixed(panda_urdf: Path,
                                                           tmp_path: Path) -> None:
    done = init_cell(tmp_path / "panda", panda_urdf, "panda_hand_tcp")
    assert done.urdf.is_copy and (tmp_path / "panda" / "robot.urdf").is_file()
    assert load_cell_config(done.cell_file).urdf == (tmp_path / "panda" / "robot.urdf")
    _check_folder(done)


def test_the_pandas_cell_runs_in_the_rcs_streaming_ik_and_passes_the_launch_check(
        panda_urdf: Path, tmp_path: Path) -> None:
    from vision_rc.apps.preflight import check_before_start
    from vision_rc.services.rc.workspace import WorkspaceRC

    done = init_cell(tmp_path / "panda", panda_urdf, "panda_hand_tcp")
    launch = load_launch_file(done.launch_file)
    result = check_before_start(launch)
    assert result.usable, result.text(failures_only=True)
    rc = WorkspaceRC(launch)  # the rc's own lead-in, warm-up and first chunk
    chunks = rc.start()
    assert rc.fault is None
    for _ in range(launch.cell_config.n):  # and one whole cycle
        rc.path_chunk()
        assert rc.fault is None
    q = np.vstack([c for _, c in chunks])
    speed = np.abs(np.diff(q, axis=0)).max(axis=0) / launch.cell_config.Ts
    assert np.all(speed < rc.robot.limits.velocity)


def test_the_payload_sits_out_along_the_tool_axis(ur5_urdf: Path, tmp_path: Path) -> None:
    done = init_cell(tmp_path / "ur5", ur5_urdf, "tool0")
    truth = yaml.safe_load((tmp_path / "ur5" / "sim_truth.yaml").read_text())
    np.testing.assert_allclose(truth["payload"]["com_m"], [0.0, 0.0, 0.08], atol=1e-9)
    assert truth["payload"]["inertia_kg_m2"] == [0.01, 0.01, 0.006]
    assert done.placement.tool_tilt_deg <= PlacementOptions().max_tool_tilt_deg


def test_an_existing_cell_is_not_overwritten_without_force(tmp_path: Path) -> None:
    init_cell(tmp_path / "c", ARM6, "flange")
    with pytest.raises(ConfigError, match="--force"):
        init_cell(tmp_path / "c", ARM6, "flange")
    init_cell(tmp_path / "c", ARM6, "flange", force=True)


def test_the_command_writes_the_folder_and_says_what_to_run_next(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["init", str(tmp_path / "c"), "--urdf", str(ARM6), "--flange", "flange"]) == 0
    out = capsys.readouterr().out
    assert "vision-rc run --space joint --config" in out
    assert (tmp_path / "c" / "launch.toml").is_file()


def test_the_command_refuses_a_bad_flange_naming_the_links(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["init", str(tmp_path / "c"), "--urdf", str(ARM6), "--flange", "tool0"]) == 2
    assert "flange" in capsys.readouterr().err


def test_a_home_with_the_wrong_number_of_joints_is_refused(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["init", str(tmp_path / "c"), "--urdf", str(ARM6), "--flange", "flange",
                 "--home", "0,0,0"])
    assert code == 2
    assert "home" in capsys.readouterr().err


def test_an_unknown_subcommand_is_refused_with_the_known_ones(
        capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["inti"]) == 2
    assert "init" in capsys.readouterr().err


def _rounded_rectangle_csv(path: Path, n: int = 40, tilt_deg: float = 10.0) -> Path:
    """A closed 0.3 m x 0.2 m rectangle with 50 mm corner radii in the task yz plane,
    evenly spaced along its outline, the marker facing the camera turned by ``tilt_deg``
    about the task z axis."""
    from scipy.spatial.transform import Rotation

    from vision_rc.task.path import TASK_R_MARKER

    a, b, r = 0.10, 0.05, 0.05  # half sides of the inner rectangle, corner radius
    pieces: list[tuple[float, object]] = []
    for k, (cy, cz) in enumerate([(a, b), (-a, b), (-a, -b), (a, -b)]):
        start = k * np.pi / 2  # the corner's arc, then the straight side after it
        pieces.append((r * np.pi / 2, lambda u, cy=cy, cz=cz, s0=start: (
            cy + r * np.cos(s0 + u / r), cz + r * np.sin(s0 + u / r))))
        side = 2 * (a if k % 2 == 0 else b)
        ny, nz = -np.sin(start + np.pi / 2), np.cos(start + np.pi / 2)
        ey, ez = cy + r * np.cos(start + np.pi / 2), cz + r * np.sin(start + np.pi / 2)
        pieces.append((side, lambda u, ey=ey, ez=ez, ny=ny, nz=nz: (ey + u * ny, ez + u * nz)))
    total = sum(length for length, _ in pieces)
    points = []
    for s in np.arange(n) * total / n:
        for length, at in pieces:
            if s <= length:
                points.append(at(s))  # type: ignore[operator]
                break
            s -= length
    rot = Rotation.from_euler("z", tilt_deg, degrees=True) * Rotation.from_matrix(TASK_R_MARKER)
    rv = rot.as_rotvec()
    rows = ["x,y,z,rx,ry,rz"] + [f"0.0,{y:.6f},{z:.6f},{rv[0]:.9f},{rv[1]:.9f},{rv[2]:.9f}"
                                 for y, z in points]
    path.write_text("\n".join(rows) + "\n")
    return path


def test_a_path_file_is_placed_copied_and_named_in_the_cell_file(tmp_path: Path) -> None:
    csv = _rounded_rectangle_csv(tmp_path / "rectangle.csv")
    done = init_cell(tmp_path / "c", ARM6, "flange", path_file=csv)
    assert (tmp_path / "c" / "rectangle.csv").read_text() == csv.read_text()
    cfg = load_cell_config(done.cell_file)
    assert cfg.path_file == tmp_path / "c" / "rectangle.csv"
    assert cfg.n == 40
    assert load_launch_file(done.launch_file).cell_config.n == 40
    assert len(done.placement.vias) == 40
    assert max(v.view_angle_deg for v in done.placement.vias) > 9.0  # the tilt is seen


def test_a_path_file_with_the_wrong_header_is_refused(tmp_path: Path) -> None:
    bad = tmp_path / "bad.csv"
    bad.write_text("q1,q2,q3,q4,q5,q6\n" + "0,0,0,0,0,0\n" * 8)
    with pytest.raises(ConfigError, match="x,y,z,rx,ry,rz"):
        init_cell(tmp_path / "c", ARM6, "flange", path_file=bad)
