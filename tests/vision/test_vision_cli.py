"""``vision-rc detect`` on rendered frames: poses, depth fusion, bad input."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

from vision_rc.apps.detect import load_depth, main
from vision_rc.sim.marker_scene import FloatingMarkerScene
from vision_rc.sim.renderer import CameraIntrinsics, CameraNoise
from vision_rc.transforms import pose_error

CALIB = Path(__file__).resolve().parents[2] / "calib"


@pytest.fixture(scope="module")
def rendered(tmp_path_factory):
    """Two rendered frames on disk: PNG colour, 16-bit mm PNG and float .npy depth."""
    out = tmp_path_factory.mktemp("frames")
    intr = CameraIntrinsics.from_camera_info(CALIB / "camera_info.yaml")
    rng = np.random.default_rng(0)
    truths = []
    with FloatingMarkerScene(intr, CameraNoise.xtion(), np.random.default_rng(1)) as scene:
        for k in range(2):
            truth = scene.random_pose(rng, 1.3, 25)
            frame = scene.render(truth)
            cv2.imwrite(str(out / f"rgb{k}.png"), cv2.cvtColor(frame.rgb, cv2.COLOR_RGB2BGR))
            np.save(out / f"depth{k}.npy", frame.depth)
            cv2.imwrite(str(out / f"depth{k}.png"),
                        np.rint(frame.depth * 1000).astype(np.uint16))
            truths.append(truth)
    return out, truths


def _run(capsys, args) -> tuple[int, dict | None, str]:
    code = main([str(a) for a in args])
    captured = capsys.readouterr()
    return code, (json.loads(captured.out) if code == 0 else None), captured.err


def test_detect_with_pose_and_depth(rendered, capsys):
    out, truths = rendered
    images = [out / "rgb0.png", out / "rgb1.png"]
    base = [*images, "--camera", CALIB / "camera_info.yaml", "--marker-length", "0.12",
            "--json"]
    code, rgb_only, _ = _run(capsys, base)
    assert code == 0
    code, fused, _ = _run(capsys, [*base, "--depth", out / "depth0.npy", "--depth",
                                   out / "depth1.png"])
    assert code == 0
    for k, truth in enumerate(truths):
        (marker,) = fused["images"][k]["markers"]
        assert marker["id"] == 42 and marker["depth_fused"]
        assert len(marker["corners"]) == 4
        e = pose_error(truth, np.array(marker["camera_T_marker"]))
        assert np.linalg.norm(e[:3]) < 1.5e-3 and np.degrees(np.linalg.norm(e[3:])) < 0.6
        (plain,) = rgb_only["images"][k]["markers"]
        assert not plain["depth_fused"] and plain["reprojection_px"] < 0.5


def test_detect_without_camera_gives_corners_only(rendered, capsys):
    out, _ = rendered
    code, result, _ = _run(capsys, [out / "rgb0.png", "--json"])
    assert code == 0
    (marker,) = result["images"][0]["markers"]
    assert set(marker) == {"id", "corners"}


def test_depth_file_conventions(rendered):
    out, _ = rendered
    as_npy = load_depth(out / "depth0.npy")
    as_png = load_depth(out / "depth0.png")  # integer -> millimetres
    valid = as_npy > 0
    assert np.max(np.abs(as_npy[valid] - as_png[valid])) <= 0.5e-3 + 1e-6


@pytest.mark.parametrize(("args", "message"), [
    (["{out}/missing.png", "--json"], "cannot read"),
    (["{out}/rgb0.png", "--dictionary", "DICT_9X9_1", "--json"], "unknown ArUco dictionary"),
    (["{out}/rgb0.png", "--depth", "{out}/depth0.npy", "--json"], "needs --camera"),
    (["{out}/rgb0.png", "{out}/rgb1.png", "--camera", "{calib}/camera_info.yaml",
      "--marker-length", "0.12", "--depth", "{out}/depth0.npy", "--json"], "one file per image"),
    (["{out}/rgb0.png", "--camera", "{calib}/marker.yaml", "--marker-length", "0.12",
      "--json"], "camera_info needs"),
    (["{out}/rgb0.png", "--marker-length", "0.12", "--json"], "--marker-length needs --camera"),
    (["{out}/rgb0.png", "--camera", "{calib}/camera_info.yaml", "--json"],
     "--camera needs --marker-length"),
    (["{out}/rgb0.png", "--camera", "{calib}/camera_info.yaml", "--marker-length", "-1",
      "--json"], "positive length"),
])
def test_bad_input_is_named(rendered, capsys, args, message):
    out, _ = rendered
    code, _, err = _run(capsys, [a.format(out=out, calib=CALIB) for a in args])
    assert code == 2
    assert message in err


def test_wrong_image_size_for_the_camera(rendered, capsys, tmp_path):
    out, _ = rendered
    small = CameraIntrinsics.from_fov(320, 240).to_camera_info()
    (tmp_path / "small.yaml").write_text(yaml.safe_dump(small))
    code, _, err = _run(capsys, [out / "rgb0.png", "--camera", tmp_path / "small.yaml",
                                 "--marker-length", "0.12", "--json"])
    assert code == 2 and "320x240" in err


def test_a_filestorage_camera_file_without_an_image_size_is_refused(rendered, capsys,
                                                                     tmp_path):
    out, _ = rendered
    camera = tmp_path / "no_size.yml"
    fs = cv2.FileStorage(str(camera), cv2.FILE_STORAGE_WRITE)
    fs.write("camera_matrix", CameraIntrinsics.from_fov(640, 480).camera_matrix)
    fs.write("distortion_coefficients", np.zeros((5, 1)))
    fs.release()
    code, _, err = _run(capsys, [out / "rgb0.png", "--camera", camera,
                                 "--marker-length", "0.12", "--json"])
    assert code == 2
    assert "no image_width and image_height" in err and "no_size.yml" in err


def test_without_json_the_detections_are_text_one_line_per_marker(rendered, capsys):
    out, _ = rendered
    args = [str(out / "rgb0.png"), "--camera", str(CALIB / "camera_info.yaml"),
            "--marker-length", "0.12"]
    assert main(args) == 0
    text = capsys.readouterr().out
    assert main([*args, "--json"]) == 0
    (marker,) = json.loads(capsys.readouterr().out)["images"][0]["markers"]
    lines = text.splitlines()
    assert lines[0].endswith("(640x480): 1 marker(s)")
    assert lines[1].startswith(f"  id {marker['id']}: corners ")
    z = marker["camera_T_marker"][2][3]
    assert f"{z:.4f}] m" in lines[1] and len(lines) == 2
    with pytest.raises(json.JSONDecodeError):
        json.loads(text)
