"""The tracker on rendered frames: accuracy, flips, refusals, base frame, determinism."""

from __future__ import annotations

import importlib.util
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import pytest

from vision_rc.errors import ConfigError, ShapeError
from vision_rc.sim.marker_scene import FloatingMarkerScene
from vision_rc.sim.renderer import CameraIntrinsics, CameraNoise
from vision_rc.transforms import invert, pose_error, transform_from_pose_vector
from vision_rc.vision import (
    DetectorConfig,
    MarkerSpec,
    PoseCandidate,
    RejectReason,
    Tracker,
    TrackerConfig,
    ViaPoint,
    marker_object_points,
    marker_pose_candidates,
    resolve_flip,
)
from vision_rc.vision.depth import PlaneFit, fuse_pose

CALIB = Path(__file__).resolve().parents[2] / "calib"
SPEC = MarkerSpec.from_yaml(CALIB / "marker.yaml")
SIDE = SPEC.side_m


@pytest.fixture(scope="module")
def intrinsics() -> CameraIntrinsics:
    return CameraIntrinsics.from_camera_info(CALIB / "camera_info.yaml")


@pytest.fixture(scope="module")
def scene(intrinsics):
    with FloatingMarkerScene(intrinsics, CameraNoise.xtion(), np.random.default_rng(11),
                             dictionary=SPEC.aruco_dictionary(), marker_id=SPEC.marker_id,
                             side_m=SIDE) as s:
        yield s


def _errors(truth: np.ndarray, measured: np.ndarray) -> tuple[float, float]:
    e = pose_error(truth, measured)
    return float(np.linalg.norm(e[:3])), float(np.degrees(np.linalg.norm(e[3:])))


def test_accuracy_at_1_to_1p5_m_with_depth_fusion(scene):
    """A CI-sized sample of the benchmark's sweep (benchmarks/bench_tracker.py)."""
    rng = np.random.default_rng(1)
    tracker = Tracker(TrackerConfig(marker=SPEC))
    fused, pnp, range_fused, range_pnp = [], [], [], []
    for k in range(48):
        truth = scene.random_pose(rng, rng.uniform(1.0, 1.5), [0, 15, 30, 45][k % 4])
        result = tracker.process(scene.render(truth, stamp_ns=k * 10**9))
        assert result.accepted, result.reason
        assert result.quality.fused
        fused.append(_errors(truth, result.camera_T_marker))
        pnp.append(_errors(truth, result.pnp_camera_T_marker))
        range_fused.append(result.camera_T_marker[2, 3] - truth[2, 3])
        range_pnp.append(result.pnp_camera_T_marker[2, 3] - truth[2, 3])
    pos_rms, rot_rms = np.sqrt(np.mean(np.square(fused), axis=0))
    assert pos_rms <= 1e-3, f"position RMS {pos_rms * 1e3:.2f} mm"
    assert rot_rms <= 0.3, f"orientation RMS {rot_rms:.3f} deg"
    # what the depth contributes: the range (PnP's weak axis) gets much better
    assert np.sqrt(np.mean(np.square(range_fused))) < 0.5 * np.sqrt(np.mean(np.square(range_pnp)))


@pytest.mark.parametrize("poses", [50, pytest.param(200, marks=pytest.mark.long)])
def test_no_flips_over_rendered_poses_including_fronto_parallel(scene, poses):
    """CI part of the flip check (the benchmark runs 1000; 200 poses in the long run):
    half the poses within 10 deg of fronto-parallel, where the two IPPE solutions are
    hardest to tell apart."""
    rng = np.random.default_rng(2)
    tracker = Tracker(TrackerConfig(marker=SPEC))
    worst = 0.0
    refused = 0
    for k in range(poses):
        tilt = rng.uniform(0, 10) if k % 2 else rng.uniform(0, 60)
        truth = scene.random_pose(rng, rng.uniform(1.0, 1.5), tilt)
        result = tracker.process(scene.render(truth, stamp_ns=k * 10**9))
        if not result.accepted:
            refused += 1
            continue
        worst = max(worst, _errors(truth, result.camera_T_marker)[1])
    assert worst < 5.0, f"worst orientation error {worst:.2f} deg"
    assert refused <= poses // 100
    assert tracker.counters["frames"] == poses
    assert tracker.counters["accepted"] == poses - refused


def test_via_error_is_in_the_base_frame_through_the_nominal_calibration(scene):
    rng = np.random.default_rng(3)
    base_T_camera = transform_from_pose_vector([2.0, 0.1, 1.0, 1.2, -1.2, 1.2])
    flange_T_marker = transform_from_pose_vector([0.03, 0, 0, 0, 1.5708, 0])
    tracker = Tracker(TrackerConfig(marker=SPEC, base_T_camera=base_T_camera,
                                    flange_T_marker=flange_T_marker))
    truth = scene.random_pose(rng, 1.2, 20)
    via_T = base_T_camera @ truth @ transform_from_pose_vector([0.004, -0.002, 0.001, 0, 0.01, 0])
    frame = scene.render(truth, stamp_ns=5, cycle=2, via_index=7)
    result = tracker.process(frame, ViaPoint(7, via_T, cycle=2))
    assert result.accepted and (result.cycle, result.via_index) == (2, 7)
    np.testing.assert_allclose(result.base_T_marker, base_T_camera @ result.camera_T_marker)
    np.testing.assert_allclose(result.base_T_flange @ flange_T_marker, result.base_T_marker,
                               atol=1e-12)
    np.testing.assert_allclose(result.error, pose_error(via_T, result.base_T_marker))
    expected = pose_error(via_T, base_T_camera @ truth)
    assert np.linalg.norm(result.error[:3] - expected[:3]) < 1.5e-3
    assert np.linalg.norm(result.error[3:] - expected[3:]) < np.radians(0.5)


def _check_refusal(result, reason: RejectReason) -> None:
    assert not result.accepted
    assert result.reason == reason
    assert result.camera_T_marker is None and result.error is None
    for value in result.quality.as_dict().values():
        assert not (isinstance(value, float) and not np.isfinite(value))


def test_refusals_are_counted_with_their_reason(scene, intrinsics):
    rng = np.random.default_rng(4)
    tracker = Tracker(TrackerConfig(marker=SPEC))
    truth = scene.random_pose(rng, 1.2, 25)
    good = scene.render(truth, stamp_ns=0)
    assert tracker.process(good).accepted

    behind = truth.copy()
    behind[2, 3] = -1.0
    _check_refusal(tracker.process(scene.render(behind, stamp_ns=10**9)), RejectReason.NO_MARKER)

    black = replace(good, rgb=np.zeros_like(good.rgb), stamp_ns=2 * 10**9)
    _check_refusal(tracker.process(black), RejectReason.NO_MARKER)

    # depth 10 cm off (misregistered or another surface): the plane contradicts the PnP
    shifted = replace(good, depth=good.depth + np.float32(0.10), stamp_ns=3 * 10**9)
    _check_refusal(tracker.process(shifted), RejectReason.DEPTH_DISAGREES)

    # something in front of half the marker: too few depth pixels on one plane
    corners = intrinsics.project((truth[:3, :3] @ marker_object_points(SIDE).T).T + truth[:3, 3])
    x0, y0 = np.floor(corners.min(axis=0)).astype(int) - 8
    x1, y1 = np.ceil(corners.max(axis=0)).astype(int) + 8
    occluded = good.depth.copy()
    occluded[y0:y1, x0:(x0 + x1) // 2] = 0.6
    _check_refusal(tracker.process(replace(good, depth=occluded, stamp_ns=4 * 10**9)),
                   RejectReason.DEPTH_DISAGREES)

    # 30 cm in 10 ms since the last accepted frame
    moved = truth.copy()
    moved[0, 3] += 0.3 if moved[0, 3] < 0 else -0.3
    jump = scene.render(moved, stamp_ns=10**7)
    _check_refusal(tracker.process(jump), RejectReason.IMPLAUSIBLE_JUMP)

    counts = tracker.counters
    assert counts["frames"] == 6 and counts["accepted"] == 1
    assert counts["no_marker"] == 2 and counts["depth_disagrees"] == 2
    assert counts["implausible_jump"] == 1


def test_partial_and_high_reprojection(scene, intrinsics):
    rng = np.random.default_rng(5)
    truth = scene.random_pose(rng, 1.1, 10)
    frame = scene.render(truth)
    # near the border: a margin wider than the distance to the edge makes it partial
    corners = intrinsics.project((truth[:3, :3] @ marker_object_points(SIDE).T).T + truth[:3, 3])
    to_edge = min(corners.min(), (intrinsics.width - 1 - corners[:, 0]).min(),
                  (intrinsics.height - 1 - corners[:, 1]).min())
    wide = Tracker(TrackerConfig(marker=SPEC, border_margin_px=to_edge + 5))
    _check_refusal(wide.process(frame), RejectReason.PARTIAL)
    small = Tracker(TrackerConfig(marker=SPEC, min_side_px=200))
    _check_refusal(small.process(frame), RejectReason.PARTIAL)
    # one corner dragged by a sixth of the side (a bent print, a smudge on the lens; 10 px
    # for a 120 mm marker here): no square fits
    side_px = float(np.min(np.linalg.norm(corners - np.roll(corners, -1, 0), axis=1)))
    drag, reach = side_px / 6.0, side_px / 5.0
    h, w = frame.rgb.shape[:2]
    vv, uu = np.mgrid[0:h, 0:w].astype(np.float32)
    bump = drag * np.exp(-((uu - corners[0, 0]) ** 2 + (vv - corners[0, 1]) ** 2)
                         / (2 * reach**2))
    warped = cv2.remap(frame.rgb, (uu - bump).astype(np.float32), vv, cv2.INTER_LINEAR)
    bent = replace(frame, rgb=np.ascontiguousarray(warped))
    result = Tracker(TrackerConfig(marker=SPEC)).process(bent)
    _check_refusal(result, RejectReason.HIGH_REPROJECTION)
    assert result.quality.reprojection_px > 1.0


def test_jump_refusal_forgets_after_a_streak(scene):
    rng = np.random.default_rng(6)
    tracker = Tracker(TrackerConfig(marker=SPEC, jump_reset_after=3))
    a = scene.random_pose(rng, 1.2, 20)
    b = a.copy()
    b[1, 3] += 0.2
    assert tracker.process(scene.render(a, stamp_ns=0)).accepted
    reasons = [tracker.process(scene.render(b, stamp_ns=(k + 1) * 10**6)).reason
               for k in range(4)]
    assert reasons == [RejectReason.IMPLAUSIBLE_JUMP] * 3 + [None]


def test_missing_or_broken_depth_never_gives_nan(scene):
    rng = np.random.default_rng(7)
    tracker = Tracker(TrackerConfig(marker=SPEC))
    truth = scene.random_pose(rng, 1.3, 35)
    frame = scene.render(truth, stamp_ns=0)
    for depth in (None, np.zeros_like(frame.depth), np.full_like(frame.depth, np.nan)):
        tracker.reset()
        result = tracker.process(replace(frame, depth=depth))
        assert result.accepted and not result.quality.fused
        assert np.all(np.isfinite(result.camera_T_marker))
        assert np.all(np.isfinite(result.quality.sigma))
        assert _errors(truth, result.camera_T_marker)[1] < 2.0


def test_same_seed_same_results(intrinsics):
    outs = []
    for _ in range(2):
        with FloatingMarkerScene(intrinsics, CameraNoise.xtion(), np.random.default_rng(9)) as s:
            rng = np.random.default_rng(10)
            tracker = Tracker(TrackerConfig(marker=SPEC))
            outs.append([tracker.process(s.render(s.random_pose(rng, 1.4, 30),
                                                  stamp_ns=k * 10**9)).camera_T_marker
                         for k in range(3)])
    np.testing.assert_array_equal(np.array(outs[0]), np.array(outs[1]))


# -- the flip rules on their own ---------------------------------------------------------

def _candidates(intrinsics, truth, noise_px, rng) -> list[PoseCandidate]:
    pts = intrinsics.project((truth[:3, :3] @ marker_object_points(SIDE).T).T + truth[:3, 3])
    pts = pts + rng.normal(0, noise_px, pts.shape)
    return marker_pose_candidates(pts, SIDE, intrinsics.camera_matrix, intrinsics.dist_coeffs)


def test_resolve_flip_rules(intrinsics):
    rng = np.random.default_rng(0)
    steep = FloatingMarkerScene.random_pose(rng, 1.0, 50)
    cands = _candidates(intrinsics, steep, 0.0, rng)
    assert resolve_flip(cands).decided_by == "reprojection"
    # near fronto-parallel at 1.5 m with 0.1 px corner noise: the two fit equally well
    shallow = FloatingMarkerScene.random_pose(rng, 1.5, 12)
    cands = _candidates(intrinsics, shallow, 0.1, rng)
    angles = [_errors(shallow, c.camera_T_marker)[1] for c in cands]
    true_index = int(np.argmin(angles))
    assert max(angles) > 10  # the wrong one is a real flip
    # each rule on its own: a ratio threshold nothing reaches switches reprojection off
    choice = resolve_flip(cands, depth_normal=shallow[:3, 2], depth_normal_sigma_rad=0.005,
                          ratio_threshold=1e9)
    assert (choice.decided_by, choice.index) == ("depth", true_index)
    prev = shallow @ transform_from_pose_vector([0, 0, 0, 0.01, 0, 0])
    choice = resolve_flip(cands, previous=prev, ratio_threshold=1e9)
    assert (choice.decided_by, choice.index) == ("continuity", true_index)
    assert resolve_flip(cands, ratio_threshold=1e9).decided_by == "ambiguous"
    assert resolve_flip(cands[:1]).decided_by == "single"


@pytest.mark.skipif(importlib.util.find_spec("vision_rc.config.calib") is None,
                    reason="vision_rc.config.calib (the cell's calib loader) is not in this build")
def test_config_from_a_calib_directory(tmp_path):
    for name in ("marker.yaml", "camera_info.yaml"):
        (tmp_path / name).write_text((CALIB / name).read_text())
    (tmp_path / "base_T_camera.yaml").write_text(
        "parent: base\nchild: camera\ntranslation_m: [2.0, 0.0, 1.0]\n"
        "quaternion_xyzw: [-0.5, -0.5, 0.5, 0.5]\n")
    (tmp_path / "flange_T_marker.yaml").write_text(
        "parent: flange\nchild: marker\ntranslation_m: [0.03, 0.0, 0.0]\n"
        "quaternion_xyzw: [0.5, 0.5, 0.5, 0.5]\n")
    cfg = TrackerConfig.from_calib(tmp_path, use_depth=False)
    assert cfg.marker.side_m == pytest.approx(SIDE) and not cfg.use_depth
    np.testing.assert_allclose(cfg.base_T_camera[:3, 3], [2.0, 0.0, 1.0])
    np.testing.assert_allclose(invert(cfg.base_T_camera) @ cfg.base_T_camera, np.eye(4),
                               atol=1e-12)


def test_edge_fit_weighting_takes_the_tilt_from_the_corners_and_the_range_from_depth(scene):
    """Above ~15 deg of tilt the corners know the orientation better than the depth
    plane: weighing them by their edge fit (plus the common edge bias) beats a fixed
    0.1 px per corner there, and the range stays the depth's (the renderer's corners are
    biased outwards by ~0.006 px, which PnP reads as ~0.2 mm of range)."""
    rng = np.random.default_rng(4)
    edge_fit = Tracker(TrackerConfig(marker=SPEC))
    fixed = Tracker(TrackerConfig(marker=SPEC, edge_covariance=False))
    rot = {True: [], False: []}
    rng_err = {True: [], False: [], "pnp": []}
    for k in range(24):
        truth = scene.random_pose(rng, rng.uniform(1.0, 1.5), [30, 45][k % 2])
        frame = scene.render(truth, stamp_ns=k * 10**9)
        for key, tracker in ((True, edge_fit), (False, fixed)):
            result = tracker.process(frame)
            assert result.accepted, result.reason
            rot[key].append(_errors(truth, result.camera_T_marker)[1])
            rng_err[key].append(result.camera_T_marker[2, 3] - truth[2, 3])
        rng_err["pnp"].append(result.pnp_camera_T_marker[2, 3] - truth[2, 3])
    rms = {k: float(np.sqrt(np.mean(np.square(v)))) for k, v in rot.items()}
    ranges = {k: float(np.sqrt(np.mean(np.square(v)))) for k, v in rng_err.items()}
    assert rms[True] < 0.75 * rms[False], rms
    assert ranges[True] < 0.5 * ranges["pnp"], ranges
    assert ranges[True] < 1.5 * ranges[False] + 2e-5, ranges


def test_fuse_pose_with_a_corner_covariance(intrinsics):
    """An isotropic covariance is the same as ``corner_sigma_px``; an edge bias along
    ``outward`` keeps biased corners from moving the range off an exact depth plane;
    a broken covariance is refused with what is wrong."""
    truth = transform_from_pose_vector([0.02, -0.05, 1.2, 0.5, 0.1, 0.05])
    truth[:3, :3] = truth[:3, :3] @ cv2.Rodrigues(np.array([np.pi, 0.0, 0.0]))[0]
    obj = marker_object_points(SIDE)
    corners = intrinsics.project((truth[:3, :3] @ obj.T).T + truth[:3, 3])
    centre = corners.mean(axis=0)
    outward = ((corners - centre) / np.linalg.norm(corners - centre, axis=1)[:, None]
               * np.sqrt(2.0)).ravel()  # about: each side 1 px out moves a corner sqrt 2
    biased = corners + 0.05 * outward.reshape(4, 2)
    n, t = truth[:3, 2], truth[:3, 3]
    m = n / (n @ t)
    plane = PlaneFit(n, float(n @ t), m, np.eye(3) / 1e-5**2, np.eye(3)[:2],
                     np.full(2, 1e-3), 1e-5, 1e-4, 500, 1.0)
    start = truth.copy()
    start[:3, 3] += [0.001, -0.001, 0.003]
    iso = fuse_pose(start, biased, SIDE, intrinsics, plane, corner_sigma_px=0.02, iterations=5)
    same = fuse_pose(start, biased, SIDE, intrinsics, plane,
                     corner_covariance=0.02**2 * np.eye(8), iterations=5)
    np.testing.assert_allclose(iso.camera_T_marker, same.camera_T_marker, atol=1e-12)
    with_bias = fuse_pose(start, biased, SIDE, intrinsics, plane, iterations=5,
                          corner_covariance=0.02**2 * np.eye(8)
                          + 0.05**2 * np.outer(outward, outward))
    err_iso = abs(pose_error(truth, same.camera_T_marker)[2])
    err_bias = abs(pose_error(truth, with_bias.camera_T_marker)[2])
    assert err_bias < 0.3 * err_iso, (err_bias, err_iso)
    for bad in (np.eye(7), np.full((8, 8), np.nan), -np.eye(8)):
        with pytest.raises(ShapeError, match="corner_covariance"):
            fuse_pose(start, biased, SIDE, intrinsics, plane, corner_covariance=bad)
    with pytest.raises(ShapeError, match="corner_sigma_px"):
        fuse_pose(start, biased, SIDE, intrinsics, plane)


@pytest.mark.parametrize("field, value", [("edge_bias_px", -0.01), ("edge_bias_px", np.nan),
                                          ("corner_floor_px", 0.0), ("corner_sigma_px", -1.0)])
def test_corner_noise_settings_are_checked(field, value):
    with pytest.raises(ConfigError, match=f"TrackerConfig.{field}"):
        TrackerConfig(marker=SPEC, **{field: value})


def test_the_edge_fit_covariance_reaches_the_fusion(scene, intrinsics):
    """The detector's edge fit is what the tracker weighs the corners with; without an
    edge fit (edge step off) it falls back to ``corner_sigma_px``."""
    truth = scene.random_pose(np.random.default_rng(8), 1.2, 30)
    frame = scene.render(truth)
    tracker = Tracker(TrackerConfig(marker=SPEC))
    (det,) = tracker.detector.detect(cv2.cvtColor(frame.rgb, cv2.COLOR_RGB2GRAY), {42})
    assert det.edges is not None
    cov = tracker._corner_covariance(det)
    assert cov is not None and cov.shape == (8, 8)
    assert np.linalg.eigvalsh(cov).min() >= 0.02**2 * (1 - 1e-9)  # the floor
    no_edges = Tracker(TrackerConfig(marker=SPEC, detector=DetectorConfig(edge_refinement=False)))
    (plain,) = no_edges.detector.detect(cv2.cvtColor(frame.rgb, cv2.COLOR_RGB2GRAY), {42})
    assert plain.edges is None and no_edges._corner_covariance(plain) is None
    assert no_edges.process(frame).accepted


def test_orientation_where_the_demo_holds_the_marker(scene):
    """The workspace demo holds the marker facing the camera at 1.2-1.3 m, where PnP knows
    little of the tilt and the orientation is the depth plane's. The demo asks at most
    0.2 deg after learning, i.e. of one measurement at every via-point: the calib/
    marker (150 mm) gives 0.064-0.074 deg RMS here (three seeds, 40 frames; 120 mm:
    about 0.11)."""
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(0)
    tracker = Tracker(TrackerConfig(marker=SPEC))
    rot = []
    for k in range(40):
        truth = np.eye(4)
        truth[:3, :3] = Rotation.from_euler("xyz", [180 + rng.uniform(-1.2, 1.2),
                                                    rng.uniform(-1.2, 1.2), rng.uniform(-3, 3)],
                                            degrees=True).as_matrix()
        truth[:3, 3] = [rng.uniform(-0.15, 0.15), rng.uniform(-0.1, 0.1), rng.uniform(1.2, 1.3)]
        tracker.reset()
        result = tracker.process(scene.render(truth, stamp_ns=k * 10**9))
        assert result.accepted, result.reason
        rot.append(_errors(truth, result.camera_T_marker)[1])
    rms = float(np.sqrt(np.mean(np.square(rot))))
    assert rms <= 0.1, f"orientation RMS {rms:.3f} deg facing the camera"
