"""calib/ files: transforms, the cell file and the sim truth; errors name file and field."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from vision_rc.config.calib import load_transform, save_transform
from vision_rc.config.cell import DEFAULT_CELL_FILE, load_cell_config
from vision_rc.errors import ConfigError
from vision_rc.sim.truth import load_sim_truth
from vision_rc.task.path import base_targets, fig15_via_points
from vision_rc.transforms import invert, pose_error, transform_from_pose_vector

CALIB = DEFAULT_CELL_FILE.parent


def test_transform_round_trip(tmp_path: Path) -> None:
    T = transform_from_pose_vector([0.1, -0.2, 0.3, 0.4, -0.5, 0.6])
    save_transform(tmp_path / "t.yaml", T, "base", "camera", comment="two\nlines")
    np.testing.assert_allclose(load_transform(tmp_path / "t.yaml", "base", "camera"), T,
                               atol=1e-15)


@pytest.mark.parametrize(("text", "message"), [
    ("parent: base\nchild: camera\ntranslation_m: [1, 2]\nquaternion_xyzw: [0, 0, 0, 1]\n",
     "translation_m must be a list of 3 numbers"),
    ("parent: base\nchild: camera\ntranslation_m: [1, 2, 3]\nquaternion_xyzw: [0, 0, 0, 2]\n",
     "unit norm"),
    ("parent: base\ntranslation_m: [1, 2, 3]\nquaternion_xyzw: [0, 0, 0, 1]\n",
     "missing field 'child'"),
    ("parent: world\nchild: camera\ntranslation_m: [1, 2, 3]\nquaternion_xyzw: [0, 0, 0, 1]\n",
     "field 'parent' is 'world', expected 'base'"),
    ("parent: base\nchild: camera\ntranslation_m: [1, .nan, 3]\nquaternion_xyzw: [0, 0, 0, 1]\n",
     "must be finite"),
])
def test_bad_transform_files_name_file_and_field(tmp_path: Path, text: str,
                                                 message: str) -> None:
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=message) as info:
        load_transform(path, "base", "camera")
    assert str(path) in str(info.value)


def test_bad_cell_files_name_the_field(tmp_path: Path) -> None:
    path = tmp_path / "cell.toml"
    path.write_text('[robot]\nurdf = "vision_rc:urdf/arm6.urdf"\nflange_link = "flange"\n'
                    "[scenario]\nT = 0.2505\n")
    with pytest.raises(ConfigError, match=r"\[scenario\] T = 0.2505 s must be a positive "
                                          "integer multiple of Ts"):
        load_cell_config(path)
    path.write_text('[robot]\nurdf = "nowhere.urdf"\nflange_link = "flange"\n')
    with pytest.raises(ConfigError, match="does not exist"):
        load_cell_config(path)
    path.write_text('[robot]\nurdf = "vision_rc:urdf/arm6.urdf"\n')
    with pytest.raises(ConfigError, match="missing field 'flange_link'"):
        load_cell_config(path)


def test_the_shipped_calibration_is_wrong_by_what_the_demo_needs() -> None:
    nominal = load_transform(CALIB / "base_T_camera.yaml", "base", "camera")
    truth = load_sim_truth(CALIB / "sim_truth.yaml")
    camera_err = invert(truth.base_T_camera) @ nominal  # in the camera frame
    assert np.linalg.norm(camera_err[:3, 3]) >= 0.020
    # the rotation error is about the optical axis (camera z) and at least 2 degrees
    rotvec = pose_error(camera_err, np.eye(4))[3:]
    assert abs(np.degrees(rotvec[2])) >= 2.0
    assert np.linalg.norm(rotvec[:2]) < 1e-9


def test_the_path_lies_in_the_task_yz_plane_in_front_of_the_robot() -> None:
    vias = fig15_via_points(60)
    assert vias.shape == (60, 4, 4)
    assert np.all(vias[:, 0, 3] == 0.0)
    truth = load_sim_truth(CALIB / "sim_truth.yaml")
    camera_T_task = load_transform(CALIB / "camera_T_task.yaml", "camera", "task")
    base = base_targets(vias, truth.base_T_camera, camera_T_task)
    assert np.all((base[:, 0, 3] > 0.8) & (base[:, 0, 3] < 1.0))  # 0.8-1.0 m in front
    distance = np.linalg.norm(base[:, :3, 3] - truth.base_T_camera[:3, 3], axis=1)
    assert np.all((distance > 1.0) & (distance < 1.5))
    # marker z (out of its face) points at the camera along the whole path
    to_camera = truth.base_T_camera[:3, 3] - base[:, :3, 3]
    cosine = np.einsum("ni,ni->n", base[:, :3, 2], to_camera) / distance
    assert np.all(cosine > np.cos(np.radians(15)))


def test_via_sample_is_where_the_generator_reaches_the_via_point() -> None:
    from vision_rc.core.bspline import BSplineGenerator, periodic_control_points
    from vision_rc.task.schedule import Schedule

    rng = np.random.default_rng(0)
    vias = rng.normal(size=(8, 2))
    P = periodic_control_points(vias, 3)
    gen = BSplineGenerator.periodic_start(P, 10, 3)
    out = np.vstack([gen.push(P[k % 8]) for k in range(20)])
    clock = Schedule.in_process(n=8, N=10, degree=3)
    for cycle, via in ((0, 0), (0, 7), (1, 3)):
        np.testing.assert_allclose(out[clock.via_sample(cycle, via)], vias[via], atol=1e-12)
