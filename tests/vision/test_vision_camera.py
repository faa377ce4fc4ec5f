"""The simulated RGB-D camera: intrinsics it renders with, metric depth, noise, marker."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pybullet as pb
import pytest
from scipy.spatial.transform import Rotation

from vision_rc.errors import ConfigError, ShapeError
from vision_rc.sim.marker import MarkerVisual
from vision_rc.sim.renderer import (
    CameraIntrinsics,
    CameraNoise,
    RGBDCamera,
    RGBDFrame,
    aruco_dictionary,
)
from vision_rc.transforms import transform_from_pos_quat
from vision_rc.vision.markers import marker_object_points

CALIB = Path(__file__).resolve().parents[2] / "calib"


@pytest.fixture()
def client():
    cid = pb.connect(pb.DIRECT)
    yield cid
    pb.disconnect(cid)


def _pose(euler_deg, xyz) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("xyz", euler_deg, degrees=True).as_matrix()
    T[:3, 3] = xyz
    return T


def _square(cid: int, half: float, grey: float = 0.0) -> tuple[int, np.ndarray]:
    verts = [[-half, half, 0.0], [half, half, 0.0], [half, -half, 0.0], [-half, -half, 0.0]]
    vs = pb.createVisualShape(pb.GEOM_MESH, vertices=verts, indices=[0, 3, 2, 0, 2, 1],
                              normals=[[0, 0, 1]] * 4, rgbaColor=[grey, grey, grey, 1],
                              physicsClientId=cid)
    return pb.createMultiBody(0, -1, vs, physicsClientId=cid), np.array(verts)


def _place(cid: int, body: int, T: np.ndarray) -> None:
    quat = Rotation.from_matrix(T[:3, :3]).as_quat()
    pb.resetBasePositionAndOrientation(body, T[:3, 3].tolist(), quat.tolist(),
                                       physicsClientId=cid)


def _polygon_centroid(P: np.ndarray) -> np.ndarray:
    x, y = P[:, 0], P[:, 1]
    x1, y1 = np.roll(x, -1), np.roll(y, -1)
    cross = x * y1 - x1 * y
    area = cross.sum() / 2
    return np.array([((x + x1) * cross).sum(), ((y + y1) * cross).sum()]) / (6 * area)


def test_calib_camera_info_is_an_xtion():
    intr = CameraIntrinsics.from_camera_info(CALIB / "camera_info.yaml")
    assert (intr.width, intr.height) == (640, 480)
    hfov, vfov = intr.fov_deg
    assert 56 < hfov < 61 and 43 < vfov < 47
    again = CameraIntrinsics.from_camera_info(intr.to_camera_info())
    assert again == intr

def _random_square_pose(rng: np.random.Generator) -> np.ndarray:
    """A square 0.6-1.2 m away, anywhere in view, tilted up to 30 deg, any turn."""
    z = rng.uniform(0.6, 1.2)
    return _pose([180 + rng.uniform(-30, 30), rng.uniform(-30, 30), rng.uniform(0, 90)],
                 [rng.uniform(-0.3, 0.3) * z, rng.uniform(-0.2, 0.2) * z, z])


def _coverage_centroid(rgb: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pixel coverage of a black square on white, and its area centroid (u, v) in px."""
    coverage = 1.0 - cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY).astype(float) / 255.0
    vv, uu = np.mgrid[0 : rgb.shape[0], 0 : rgb.shape[1]]
    return coverage, np.array([(coverage * uu).sum(), (coverage * vv).sum()]) / coverage.sum()


def test_renderer_offset_is_what_the_camera_corrects(client):
    """Project known squares with the published intrinsics and find them in the image.

    The area centroid of a rendered black square (pixel coverage) must sit on the
    centroid of its projected polygon: this is what makes the published K the rendered
    one, principal point included.
    """
    intr = CameraIntrinsics(640, 480, 577.0, 571.0, 322.25, 236.75)  # off-centre on purpose
    cam = RGBDCamera(client, intr, np.eye(4))
    body, verts = _square(client, 0.04)
    rng = np.random.default_rng(3)
    offsets = []
    for _ in range(6):
        T = _random_square_pose(rng)
        _place(client, body, T)
        rgb, _ = cam.render_clean()
        _, found = _coverage_centroid(rgb)
        projected = intr.project((T[:3, :3] @ verts.T).T + T[:3, 3])
        offsets.append(found - _polygon_centroid(projected))
    mean = np.mean(offsets, axis=0)
    assert np.all(np.abs(mean) < 0.05), f"rendered vs published principal point: {mean} px"


def test_uncorrected_projection_is_measurably_off(client):
    """The same measurement without the offset sees TinyRenderer's half pixels."""
    intr = CameraIntrinsics.from_fov()
    cam = RGBDCamera(client, intr, np.eye(4), pixel_offset=(0.0, 0.0))
    body, verts = _square(client, 0.04)
    T = _pose([180, 0, 20], [0.05, 0.03, 0.8])
    _place(client, body, T)
    rgb, _ = cam.render_clean()
    _, found = _coverage_centroid(rgb)
    off = found - _polygon_centroid(intr.project((T[:3, :3] @ verts.T).T + T[:3, 3]))
    assert np.allclose(off, [0.5, -0.5], atol=0.1), off


def test_depth_is_metric_along_the_optical_axis(client):
    intr = CameraIntrinsics.from_fov()
    cam = RGBDCamera(client, intr, _pose([0, 0, 0], [0.1, -0.2, 0.3]))
    body, _ = _square(client, 2.0)
    # a plane tilted 30 deg about the camera's x axis, 1.3 m ahead of the camera
    camera_T_plane = _pose([180 + 30, 0, 0], [0.0, 0.0, 1.3])
    _place(client, body, cam.world_T_camera @ camera_T_plane)
    _, depth = cam.render_clean()
    n = camera_T_plane[:3, 2]
    p0 = camera_T_plane[:3, 3]
    vv, uu = np.mgrid[0:480, 0:640]
    rays = np.stack([(uu - intr.cx) / intr.fx, (vv - intr.cy) / intr.fy, np.ones_like(uu,
                    dtype=float)], axis=-1)
    z_true = (n @ p0) / (rays @ n)
    mask = depth > 0
    assert mask.mean() > 0.9
    assert np.max(np.abs(depth[mask] - z_true[mask])) < 2e-3
    assert np.median(np.abs(depth[mask] - z_true[mask])) < 2e-4


def test_marker_renders_the_right_way_round(client):
    """The detector finds the id, and its corners land on the projected true corners."""
    intr = CameraIntrinsics.from_camera_info(CALIB / "camera_info.yaml")
    cam = RGBDCamera(client, intr, np.eye(4))
    dictionary = aruco_dictionary("DICT_6X6_250")
    marker = MarkerVisual(client, None, -1, np.eye(4), dictionary, 42, 0.1)
    detector = cv2.aruco.ArucoDetector(dictionary)
    for euler, xyz in [([200, 10, 15], [0.05, -0.03, 1.0]), ([170, -20, 100], [-0.1, 0.1, 1.2]),
                       ([180, 0, -135], [0.0, 0.0, 0.9])]:
        camera_T_marker = _pose(euler, xyz)
        marker.set_world_pose(camera_T_marker)
        rgb, _ = cam.render_clean()
        corners, ids, _ = detector.detectMarkers(cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY))
        assert ids is not None and ids.ravel().tolist() == [42]
        truth = intr.project((camera_T_marker[:3, :3] @ marker_object_points(0.1).T).T
                             + camera_T_marker[:3, 3])
        # integer corners (no refinement) within 1.5 px; a wrong order would be ~40 px off
        assert np.max(np.abs(corners[0].reshape(4, 2) - truth)) < 1.5


def test_marker_follows_the_link_frame_not_the_com(client):
    # a one-link arm whose link CoM sits 0.2 m off the link frame
    base = pb.createMultiBody(
        baseMass=0.0, baseCollisionShapeIndex=-1, basePosition=[0, 0, 0.5],
        linkMasses=[1.0], linkCollisionShapeIndices=[-1], linkVisualShapeIndices=[-1],
        linkPositions=[[0, 0, 0.1]], linkOrientations=[[0, 0, 0, 1]],
        linkInertialFramePositions=[[0.2, 0.0, 0.0]],
        linkInertialFrameOrientations=[[0, 0, 0, 1]], linkParentIndices=[0],
        linkJointTypes=[pb.JOINT_REVOLUTE], linkJointAxis=[[0, 0, 1]], physicsClientId=client)
    pb.resetJointState(base, 0, 0.7, physicsClientId=client)
    link_T_marker = _pose([0, 90, 0], [0.0, 0.0, 0.05])
    marker = MarkerVisual(client, base, 0, link_T_marker, aruco_dictionary("DICT_6X6_250"),
                          42, 0.1)
    state = pb.getLinkState(base, 0, computeForwardKinematics=True, physicsClientId=client)
    world_T_link = transform_from_pos_quat(state[4], state[5])
    assert np.linalg.norm(np.array(state[0]) - np.array(state[4])) > 0.19  # CoM is elsewhere
    pos, quat = pb.getBasePositionAndOrientation(marker.marker_body, physicsClientId=client)
    np.testing.assert_allclose(transform_from_pos_quat(pos, quat), world_T_link @ link_T_marker,
                               atol=1e-6)
    # base attachment: the base frame of a body whose base CoM is offset
    body = pb.createMultiBody(baseMass=1.0, basePosition=[1, 0, 0],
                              baseInertialFramePosition=[0.0, 0.3, 0.0], physicsClientId=client)
    on_base = MarkerVisual(client, body, -1, np.eye(4), aruco_dictionary("DICT_6X6_250"), 1, 0.1)
    np.testing.assert_allclose(on_base.world_T_marker[:3, 3], [1, 0, 0], atol=1e-6)


def test_noise_is_seeded_and_scales_with_range(client):
    intr = CameraIntrinsics.from_fov(160, 120)
    body, _ = _square(client, 3.0, grey=0.5)  # mid-grey: no clipping at 0 or 255
    _place(client, body, _pose([180, 0, 0], [0, 0, 2.0]))
    noise = CameraNoise(pixel_sigma=2.0, depth_sigma_per_m2=1e-3)
    frames = [RGBDCamera(client, intr, np.eye(4), noise, np.random.default_rng(7)).render()
              for _ in range(2)]
    np.testing.assert_array_equal(frames[0].rgb, frames[1].rgb)
    np.testing.assert_array_equal(frames[0].depth, frames[1].depth)
    clean_rgb, clean_depth = RGBDCamera(client, intr, np.eye(4)).render_clean()
    assert np.std(frames[0].depth - clean_depth) == pytest.approx(4e-3, rel=0.1)  # 1e-3 * 2^2
    assert 1.5 < np.std(frames[0].rgb.astype(float) - clean_rgb) < 2.5
    xtion = CameraNoise.xtion()
    _, quantized = xtion.apply(clean_rgb, clean_depth, np.random.default_rng(0))
    disparity = 1.0 / (xtion.depth_step_per_m2 * quantized[quantized > 0].astype(float))
    assert np.allclose(disparity, np.rint(disparity), atol=1e-2)  # whole disparity steps
    assert len(np.unique(quantized)) < 12  # ~3 mm noise on 11.5 mm steps at 2 m
    assert np.all(np.isfinite(quantized))


def test_bad_inputs_are_named(client):
    intr = CameraIntrinsics.from_fov()
    with pytest.raises(ConfigError, match="distortion"):
        RGBDCamera(client, CameraIntrinsics(640, 480, 500, 500, 320, 240,
                                            distortion=(0.1, 0, 0, 0, 0)), np.eye(4))
    with pytest.raises(ShapeError, match="world_T_camera"):
        RGBDCamera(client, intr, np.zeros((4, 4)))
    with pytest.raises(ConfigError, match="depth_sigma_m"):
        CameraNoise(depth_sigma_m=-1.0)
    with pytest.raises(ShapeError, match="rgb"):
        RGBDFrame(np.zeros((10, 10, 3), np.uint8), np.zeros((480, 640), np.float32), intr)
    with pytest.raises(ConfigError, match="not in the dictionary"):
        MarkerVisual(client, None, -1, np.eye(4), aruco_dictionary("DICT_4X4_50"), 60, 0.1)


@pytest.mark.parametrize("k", [3, 4])
def test_supersampled_frame_keeps_the_published_intrinsics(client, k):
    """The k x render (the projection scaled about pixel corners, TinyRenderer's offset in
    fine pixels) box-filtered down: area centroids on the projected polygons, tighter than
    the point-sampled bound since coverage is now the pixel's area."""
    intr = CameraIntrinsics(640, 480, 577.0, 571.0, 322.25, 236.75)
    cam = RGBDCamera(client, intr, np.eye(4), supersample=k, supersample_region="frame")
    body, verts = _square(client, 0.04)
    rng = np.random.default_rng(4)
    for _ in range(3):
        T = _random_square_pose(rng)
        _place(client, body, T)
        rgb, _ = cam.render_clean()
        coverage, found = _coverage_centroid(rgb)
        projected = _polygon_centroid(intr.project((T[:3, :3] @ verts.T).T + T[:3, 3]))
        assert np.all(np.abs(found - projected) < 0.02), (found - projected, k)
        # and the covered area is the polygon's (point samples are off by ~ the perimeter)
        P = intr.project((T[:3, :3] @ verts.T).T + T[:3, 3])
        area = 0.5 * abs(np.sum(P[:, 0] * np.roll(P[:, 1], -1) - np.roll(P[:, 0], -1) * P[:, 1]))
        assert coverage.sum() == pytest.approx(area, rel=3e-3)


@pytest.mark.parametrize("passes", [1, 2])
def test_a_grid_aligned_edge_is_resolved_to_one_over_passes_k_of_a_pixel(client, passes):
    """A square whose edges run along the pixel grid, moved right in steps of 1/32 px:
    its centroid follows in steps of 1 / (passes k) px -- the k x k samples of one pass
    see such an edge move only every 1/k px (the in-plane angle of a nearly grid-aligned
    marker is then quantised); the passes are offset along the pixel diagonal."""
    intr = CameraIntrinsics(160, 120, 577.0, 571.0, 80.25, 60.75)  # small: 33 renders
    k = 4
    cam = RGBDCamera(client, intr, np.eye(4), supersample=k, supersample_region="frame",
                     supersample_passes=passes)
    body, _ = _square(client, 0.04)
    z = 1.0
    found = []
    steps = np.arange(33) / 32.0  # px
    for du in steps:
        T = _pose([180, 0, 0], [du * z / intr.fx, 0.0, z])  # facing the camera, on the grid
        _place(client, body, T)
        rgb, _ = cam.render_clean()
        found.append(_coverage_centroid(rgb)[1][0])
    found = np.array(found) - found[0]
    error = found - steps
    levels = len(np.unique(np.round(found, 3)))
    # the left and right edges (46.2 px apart) cross sample columns at different phases:
    # each adds passes k steps per pixel
    assert levels == 2 * passes * k + 1, (levels, np.round(found, 3))
    assert np.max(np.abs(error)) < 0.5 / (passes * k) + 0.01, np.round(error, 3)


def _black_square_coverage(rgb: np.ndarray) -> np.ndarray:
    grey = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY).astype(float)
    return np.clip((grey.max() - grey) / (grey.max() - grey.min()), 0.0, 1.0)


def test_marker_window_equals_whole_frame_supersampling(client):
    """The marker windows (copies in the camera's private client) give the pixels the
    whole scene rendered k x finer gives, wherever the marker covers a whole pixel."""
    intr = CameraIntrinsics.from_camera_info(CALIB / "camera_info.yaml")
    window = RGBDCamera(client, intr, np.eye(4), supersample=4)
    whole = RGBDCamera(client, intr, np.eye(4), supersample=4, supersample_region="frame")
    point = RGBDCamera(client, intr, np.eye(4), supersample=1)
    marker = MarkerVisual(client, None, -1, np.eye(4), aruco_dictionary("DICT_6X6_250"), 42,
                          0.12)
    try:
        marker.set_world_pose(_pose([209, 0, 1.0], [0.02, -0.25, 1.1]))
        windows = window.detail_windows()
        assert len(windows) == 4  # bands along the black square's edges
        inside = np.zeros((intr.height, intr.width), dtype=bool)
        for win in windows:
            inside[win.v0:win.v1, win.u0:win.u1] = True
        a, _ = window.render_clean()
        b, _ = whole.render_clean()
        c, _ = point.render_clean()
        changed = np.any(a != c, axis=-1)
        assert changed.sum() > 200  # the marker's edges got their area means
        assert not np.any(changed & ~inside)  # only in the windows
        diff = np.abs(a.astype(int) - b)[changed]
        assert diff.max() <= 1, diff.max()  # same fine samples, rounding apart
    finally:
        window.close()


def test_marker_edges_carry_their_subpixel_position(client):
    """Point samples put an edge along the pixel grid on whole pixels; pixel-area
    integration moves the black square's coverage with the marker by fractions of a
    pixel (to 1/k px)."""
    intr = CameraIntrinsics.from_camera_info(CALIB / "camera_info.yaml")
    marker = MarkerVisual(client, None, -1, np.eye(4), aruco_dictionary("DICT_6X6_250"), 42,
                          0.12)
    z = 1.2
    step_m = 0.3 * z / intr.fx  # 0.3 px to the right
    moved = {}
    for k in (1, 4):
        cam = RGBDCamera(client, intr, np.eye(4), supersample=k)
        centroids = []
        for dx in (0.0, step_m):
            marker.set_world_pose(_pose([180, 0, 0], [0.01 + dx, 0.0, z]))
            cov = _black_square_coverage(cam.render_clean()[0])
            left = cov[220:260, 250:300]  # rows through the left edge of the square
            centroids.append(left.sum(axis=1).mean())
        moved[k] = centroids[0] - centroids[1]  # black area left of centre shrinks
        cam.close()
    assert moved[1] == pytest.approx(0.0, abs=1e-9) or abs(moved[1] - 1.0) < 1e-9
    assert moved[4] == pytest.approx(0.3, abs=0.15)


def test_an_occluded_marker_is_not_painted_over(client):
    """A grey plate between camera and marker: the window leaves the plate's pixels."""
    intr = CameraIntrinsics.from_camera_info(CALIB / "camera_info.yaml")
    cam = RGBDCamera(client, intr, np.eye(4), supersample=4)
    marker = MarkerVisual(client, None, -1, np.eye(4), aruco_dictionary("DICT_6X6_250"), 42,
                          0.12)
    plate, _ = _square(client, 0.02, grey=0.5)
    try:
        marker.set_world_pose(_pose([180, 0, 0], [0.0, 0.0, 1.2]))
        _place(client, plate, _pose([180, 0, 0], [0.0, 0.0, 1.0]))
        rgb, depth = cam.render_clean()
        inside = np.abs(depth - 1.0) < 1e-3
        assert inside.sum() > 300
        assert len(np.unique(rgb[inside])) == 1  # the plate, flat grey, no marker texture
    finally:
        cam.close()


def test_rounded_noise_table_is_the_rounded_gaussian():
    """Naive oracle: P(rint(N(0, s)) = m) from the normal CDF, against the table."""
    from scipy.stats import norm

    from vision_rc.sim.camera_noise import _rounded_normal_table

    for sigma in (0.7, 2.0, 5.0):
        table = _rounded_normal_table(sigma)
        values, counts = np.unique(table, return_counts=True)
        exact = norm.cdf((values + 0.5) / sigma) - norm.cdf((values - 0.5) / sigma)
        np.testing.assert_allclose(counts / table.size, exact, atol=2.0 / table.size)
        assert values.max() == -values.min()  # symmetric


def test_detail_client_is_released(client):
    intr = CameraIntrinsics.from_camera_info(CALIB / "camera_info.yaml")
    cam = RGBDCamera(client, intr, np.eye(4))
    MarkerVisual(client, None, -1, _pose([180, 0, 0], [0, 0, 1.0]),
                 aruco_dictionary("DICT_6X6_250"), 42, 0.12).set_world_pose(
                     _pose([180, 0, 0], [0, 0, 1.0]))
    cam.render_clean()
    detail = cam._detail_client
    assert detail >= 0 and pb.isConnected(detail)
    cam.close()
    assert not pb.isConnected(detail)
    with pytest.raises(ConfigError, match="supersample"):
        RGBDCamera(client, intr, np.eye(4), supersample=0)
    with pytest.raises(ConfigError, match="supersample_region"):
        RGBDCamera(client, intr, np.eye(4), supersample_region="edges")
