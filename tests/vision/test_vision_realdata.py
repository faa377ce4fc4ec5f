"""The detector and pose on real photographs (OpenCV's own ArUco tutorial images).

They live outside the repo, in ../shared/testdata/aruco-real next to the checkout; every
test here skips, saying so, when that folder is missing.
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from vision_rc.apps.detect import main as detect_main
from vision_rc.vision import (
    DetectorConfig,
    MarkerDetector,
    aruco_dictionary,
    load_camera,
    marker_pose_candidates,
    to_gray,
)
from vision_rc.vision.board import BoardSpec, estimate_board_pose

# ../shared next to the checkout (this file is one level deeper than tests/)
DATA = Path(__file__).resolve().parents[2].parent / "shared" / "testdata" / "aruco-real"

pytestmark = [
    pytest.mark.realdata,
    pytest.mark.skipif(not DATA.is_dir(), reason=f"real ArUco photographs not found at {DATA} "
                       "(../shared/testdata next to the checkout)"),
]

CHARUCO = BoardSpec("charuco", (5, 7), marker_m=0.02, square_m=0.04)
OCCLUDED = {11, 13, 14, 16}


@pytest.fixture(scope="module")
def gold() -> dict:
    return json.loads((DATA / "gold_corners.json").read_text())


def _dictionary_for(entry: dict):
    return aruco_dictionary(DATA / "tutorial_dict.yml" if "custom" in entry["dictionary"]
                            else entry["dictionary"])


def _gray(name: str) -> np.ndarray:
    image = cv2.imread(str(DATA / name), cv2.IMREAD_COLOR)
    assert image is not None, name
    return to_gray(image, bgr=True)


GOLD_IMAGES = ["singlemarkersoriginal.jpg", "gboriginal.png", "choriginal.jpg",
               "chocclusion_original.jpg"]


@pytest.mark.parametrize("name", GOLD_IMAGES)
def test_default_parameters_match_gold_within_1px(gold, name):
    """With OpenCV's default detector parameters (what the gold was made with)."""
    entry = gold[name]
    detector = MarkerDetector(_dictionary_for(entry),
                              DetectorConfig(refinement="NONE", adaptive_window_max=None))
    found = {d.marker_id: d.corners for d in detector.detect(_gray(name))}
    expected = {int(k): np.array(v, dtype=float) for k, v in entry["markers"].items()}
    assert set(found) == set(expected)
    for marker_id, corners in expected.items():
        assert np.max(np.abs(found[marker_id] - corners)) <= 1.0, marker_id


@pytest.mark.parametrize("name", GOLD_IMAGES)
def test_refined_corners_agree_with_gold(gold, name):
    """The tracker's APRILTAG refinement, with its pixel-convention fix.

    The gold corners are integers from the unrefined detector, so a refined corner may
    sit up to ~1.5 px away on the 20 px markers of the grid board (1.41 px with the
    AprilTag corners alone, 1.52 px after the edge step, which moves corners by at most
    0.54 px here); on average the two agree (no half-pixel offset left) and the RMS is
    well below a pixel. Which corners are more accurate the integer gold cannot tell:
    ``test_edge_refinement_keeps_the_charuco_board_consistent`` measures that.
    """
    entry = gold[name]
    detector = MarkerDetector(_dictionary_for(entry), DetectorConfig())
    found = {d.marker_id: d for d in detector.detect(_gray(name))}
    expected = {int(k): np.array(v, dtype=float) for k, v in entry["markers"].items()}
    assert set(found) == set(expected)
    assert all(d.refined for d in found.values())
    diff = np.concatenate([found[k].corners - v for k, v in expected.items()])
    assert np.all(np.abs(diff.mean(axis=0)) < 0.15), diff.mean(axis=0)
    assert np.sqrt(np.mean(diff**2)) < 0.6
    assert np.max(np.abs(diff)) < 1.6


def test_without_the_convention_fix_apriltag_is_half_a_pixel_off(gold):
    entry = gold["singlemarkersoriginal.jpg"]
    # the AprilTag corners themselves (the edge step would find the edges either way)
    raw = MarkerDetector(_dictionary_for(entry), DetectorConfig(apriltag_centre_offset_px=0.0,
                                                                edge_refinement=False))
    found = {d.marker_id: d.corners for d in raw.detect(_gray("singlemarkersoriginal.jpg"))}
    diff = np.concatenate([found[int(k)] - np.array(v) for k, v in entry["markers"].items()])
    assert np.all(diff.mean(axis=0) > 0.3)


@pytest.mark.parametrize("refinement", ["NONE", "APRILTAG"])
def test_occluded_markers_are_not_reported(refinement):
    detector = MarkerDetector(aruco_dictionary("DICT_6X6_250"),
                              DetectorConfig(refinement=refinement))
    ids = {d.marker_id for d in detector.detect(_gray("chocclusion_original.jpg"))}
    assert not ids & OCCLUDED
    assert ids == set(range(17)) - OCCLUDED


@pytest.mark.parametrize("name", ["choriginal.jpg", "img_00.jpg", "img_02.jpg", "img_03.jpg",
                                  "chocclusion_original.jpg"])
def test_charuco_board_pose_reprojects_under_half_a_pixel(name):
    camera = load_camera(DATA / "tutorial_camera_charuco.yml")
    image = cv2.imread(str(DATA / name), cv2.IMREAD_COLOR)
    pose = estimate_board_pose(image, CHARUCO, camera)
    assert pose is not None
    assert pose.n_points >= 10
    assert pose.reprojection_px < 0.5
    assert 0.2 < pose.camera_T_board[2, 3] < 1.5  # a hand-held board, in front


@pytest.mark.parametrize("name", ["choriginal.jpg", "img_00.jpg", "img_02.jpg", "img_03.jpg"])
def test_single_marker_poses_agree_with_the_board(name):
    """Each 20 mm marker alone (IPPE square, both solutions weighed by reprojection)
    lands within 5 % of its range of where the ChArUco board pose puts it."""
    camera = load_camera(DATA / "tutorial_camera_charuco.yml")
    image = cv2.imread(str(DATA / name), cv2.IMREAD_COLOR)
    board_pose = estimate_board_pose(image, CHARUCO, camera)
    assert board_pose is not None
    board = CHARUCO.board()
    centres = {int(i): np.asarray(c).reshape(4, 3).mean(axis=0)
               for i, c in zip(board.getIds(), board.getObjPoints(), strict=True)}
    detector = MarkerDetector(aruco_dictionary("DICT_6X6_250"))
    found = detector.detect(to_gray(image, bgr=True))
    assert len(found) >= 10
    rel = []
    for det in found:
        best = marker_pose_candidates(det.corners, 0.02, camera.camera_matrix,
                                      camera.dist_coeffs)[0]
        from_board = board_pose.camera_T_board @ np.r_[centres[det.marker_id], 1.0]
        rel.append(np.linalg.norm(best.camera_T_marker[:3, 3] - from_board[:3])
                   / np.linalg.norm(from_board[:3]))
        # orientation: a 20 mm marker at 0.3-0.5 m can be flipped by the best
        # reprojection (img_02 has one); the true pose is always one of the two
        candidates = marker_pose_candidates(det.corners, 0.02, camera.camera_matrix,
                                            camera.dist_coeffs)
        assert max(c.camera_T_marker[:3, 2] @ -board_pose.camera_T_board[:3, 2]
                   for c in candidates) > np.cos(np.radians(10))
    assert max(rel) < 0.05, rel


def test_grid_board_with_a_filestorage_dictionary():
    # nominal, not verified; the file has no image size: gboriginal.png's
    camera = load_camera(DATA / "tutorial_camera_params.yml", image_size=(640, 480))
    spec = BoardSpec("grid", (5, 7), marker_m=0.04, separation_m=0.01,
                     dictionary=str(DATA / "tutorial_dict.yml"))
    image = cv2.imread(str(DATA / "gboriginal.png"), cv2.IMREAD_COLOR)
    pose = estimate_board_pose(image, spec, camera)
    assert pose is not None and len(pose.marker_ids) == 35
    # the occlusion image is a tutorial output (outlines drawn over the markers, a hand
    # over a third of them): what is reported must be board markers, each once
    detector = MarkerDetector(aruco_dictionary(DATA / "tutorial_dict.yml"))
    ids = [d.marker_id for d in detector.detect(_gray("gbocclusion.png"))]
    assert 0 < len(ids) < 35 and len(set(ids)) == len(ids) and set(ids) <= set(range(35))


def test_cli_on_real_images(capsys, gold):
    code = detect_main([str(DATA / "choriginal.jpg"), str(DATA / "singlemarkersoriginal.jpg"),
                        "--camera", str(DATA / "tutorial_camera_charuco.yml"),
                        "--marker-length", "0.02", "--refinement", "NONE", "--json"])
    assert code == 0
    out = json.loads(capsys.readouterr().out)
    assert [Path(i["image"]).name for i in out["images"]] == ["choriginal.jpg",
                                                             "singlemarkersoriginal.jpg"]
    ch = {m["id"]: m for m in out["images"][0]["markers"]}
    assert set(ch) == set(range(17))
    for k, v in gold["choriginal.jpg"]["markers"].items():
        assert np.max(np.abs(np.array(ch[int(k)]["corners"]) - v)) <= 1.0
        T = np.array(ch[int(k)]["camera_T_marker"])
        assert T.shape == (4, 4) and np.allclose(T[3], [0, 0, 0, 1])
        assert 0.0 <= ch[int(k)]["reprojection_px"] < 1.0


def test_cli_reads_both_camera_conventions(tmp_path, capsys):
    fs_camera = load_camera(DATA / "tutorial_camera_charuco.yml")
    ros = tmp_path / "camera_info.yaml"
    import yaml

    ros.write_text(yaml.safe_dump(fs_camera.to_camera_info()))
    outputs = []
    for cam in (DATA / "tutorial_camera_charuco.yml", ros):
        assert detect_main([str(DATA / "choriginal.jpg"), "--camera", str(cam),
                            "--marker-length", "0.02", "--json"]) == 0
        outputs.append(json.loads(capsys.readouterr().out))
    a, b = (np.array([m["camera_T_marker"] for m in o["images"][0]["markers"]])
            for o in outputs)
    np.testing.assert_allclose(a, b, atol=1e-9)


def test_edge_refinement_keeps_the_charuco_board_consistent():
    """Marker corners against the calibrated ChArUco board: one board pose (solvePnP with
    the calibrated distortion) through all marker corners of an image, reprojection RMS.
    The edge step may not make the corners less consistent than the AprilTag ones (it
    barely acts on these 18 px markers: profiles of +-1 px in a 2.3 px cell)."""
    dictionary = aruco_dictionary("DICT_6X6_250")
    board = CHARUCO.board()
    objects = {int(i): np.asarray(o, dtype=float).reshape(4, 3)
               for i, o in zip(np.asarray(board.getIds()).ravel(), board.getObjPoints(),
                               strict=True)}
    camera = load_camera(DATA / "tutorial_camera_charuco.yml")
    rms = {}
    for edges in (False, True):
        detector = MarkerDetector(dictionary, DetectorConfig(edge_refinement=edges))
        residuals = []
        for name in ("img_00.jpg", "choriginal.jpg", "img_02.jpg", "img_03.jpg"):
            found = detector.detect(_gray(name))
            obj = np.concatenate([objects[d.marker_id] for d in found])
            img = np.concatenate([d.corners for d in found])
            ok, rvec, tvec = cv2.solvePnP(obj, img, camera.camera_matrix, camera.dist_coeffs)
            assert ok
            proj = cv2.projectPoints(obj, rvec, tvec, camera.camera_matrix,
                                     camera.dist_coeffs)[0].reshape(-1, 2)
            residuals.append(proj - img)
        rms[edges] = float(np.sqrt(np.mean(np.concatenate(residuals) ** 2)))
    assert rms[True] <= 1.02 * rms[False], rms
