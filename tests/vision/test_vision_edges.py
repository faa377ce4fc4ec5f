"""The detector's sub-pixel edge step on markers whose edges run along the pixel grid."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from vision_rc.errors import ConfigError
from vision_rc.sim.marker_scene import FloatingMarkerScene
from vision_rc.sim.renderer import CameraIntrinsics, CameraNoise
from vision_rc.vision import DetectorConfig, MarkerDetector, aruco_dictionary, to_gray
from vision_rc.vision.detect import fit_edges, refine_edges
from vision_rc.vision.markers import marker_object_points


def _axis_aligned_frames(noise: CameraNoise, n: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """(grey frame, true corners) of a 120 mm marker at 1.1-1.25 m, tilted 29 deg about
    the camera's x axis (the workspace demo's view), edges along the pixel grid, random
    sub-pixel position."""
    intr = CameraIntrinsics(640, 480, 570.0, 570.0, 319.5, 239.5)
    rng = np.random.default_rng(21)
    out = []
    with FloatingMarkerScene(intr, noise, np.random.default_rng(2)) as scene:
        for _ in range(n):
            T = np.eye(4)
            T[:3, :3] = Rotation.from_euler("x", 209.0, degrees=True).as_matrix()
            T[:3, 3] = [rng.uniform(-0.05, 0.05), rng.uniform(-0.28, -0.22),
                        rng.uniform(1.1, 1.25)]
            frame = scene.render(T)
            truth = intr.project((T[:3, :3] @ marker_object_points(0.12).T).T + T[:3, 3])
            out.append((to_gray(frame.rgb), truth))
    return out


@pytest.mark.parametrize("noise", [CameraNoise(), CameraNoise.xtion()], ids=["clean", "xtion"])
def test_edge_step_removes_the_half_pixel_snap(noise):
    dictionary = aruco_dictionary("DICT_6X6_250")
    frames = _axis_aligned_frames(noise, 8)
    rms = {}
    for edges in (False, True):
        detector = MarkerDetector(dictionary, DetectorConfig(edge_refinement=edges))
        err = []
        for gray, truth in frames:
            (det,) = detector.detect(gray, {42})
            assert det.refined
            err.append(det.corners - truth)
        rms[edges] = float(np.sqrt(np.mean(np.sum(np.square(err), axis=-1))))
    # AprilTag's corners sit on half pixels here (~0.3-0.4 px RMS); the edge step finds
    # the area-integrated edges (~0.08 px RMS measured)
    assert rms[False] > 0.25, rms
    assert rms[True] < 0.15, rms


def test_edge_step_leaves_corners_it_cannot_improve():
    flat = np.full((100, 100), 128, dtype=np.uint8)
    corners = np.array([[30.0, 30.0], [70.0, 30.0], [70.0, 70.0], [30.0, 70.0]])
    np.testing.assert_array_equal(refine_edges(flat, corners), corners)
    tiny = corners * 0.05 + 40  # sides of 2 px: too short to fit
    np.testing.assert_array_equal(refine_edges(flat, tiny), tiny)


def test_edge_step_on_a_drawn_square_moves_to_the_edges():
    """A dark square drawn by area (8x supersampled, box filtered), corners given 0.4 px
    off: the step puts them back within a few hundredths of a pixel."""
    k = 8
    big = np.full((80 * k, 80 * k), 230, dtype=np.uint8)
    # fine pixel i spans frame [i / k - 0.5, (i + 1) / k - 0.5] (pixel centres at integers)
    i0, j0, i1, j1 = 166, 209, 491, 470
    big[j0:j1, i0:i1] = 20
    x0, y0, x1, y1 = (v / k - 0.5 for v in (i0, j0, i1, j1))  # 20.25, 25.625, ...
    gray = big.reshape(80, k, 80, k).mean(axis=(1, 3)).round().astype(np.uint8)
    truth = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]])
    start = truth + np.array([[0.4, -0.4], [-0.4, 0.4], [0.4, 0.4], [-0.4, -0.4]])
    found = refine_edges(gray, start)
    assert np.max(np.abs(found - truth)) < 0.05, found - truth


def _drawn_quad(corners: np.ndarray, rng: np.random.Generator, noise_grey: float,
                size: int = 120, k: int = 8) -> np.ndarray:
    """A dark quad drawn by area (k x k supersampled, box filtered) on a light ground,
    plus Gaussian grey noise; pixel centres at integers."""
    # fine pixel centres in frame pixels; inside = on the inner side of all four edges
    # (the corners go clockwise on screen, image y down)
    c = (np.arange(size * k) + 0.5) / k - 0.5
    x, y = np.meshgrid(c, c)
    inside = np.ones(x.shape, dtype=bool)
    for p0, p1 in zip(corners, np.roll(corners, -1, axis=0), strict=True):
        inside &= (p1[0] - p0[0]) * (y - p0[1]) - (p1[1] - p0[1]) * (x - p0[0]) >= 0
    big = np.where(inside, 30.0, 220.0)
    gray = big.reshape(size, k, size, k).mean(axis=(1, 3))
    gray = gray + rng.normal(0.0, noise_grey, gray.shape)
    return np.clip(np.rint(gray), 0, 255).astype(np.uint8)


def _random_quad(rng: np.random.Generator) -> np.ndarray:
    """A 60 px square, turned 10-35 deg (off the pixel grid) and slightly sheared."""
    angle = np.radians(rng.uniform(10.0, 35.0))
    R = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
    square = np.array([[-30.0, -30.0], [30.0, -30.0], [30.0, 30.0], [-30.0, 30.0]])
    square += rng.uniform(-2.0, 2.0, square.shape)
    return square @ R.T + 60.0 + rng.uniform(-0.5, 0.5, 2)


def test_edge_fit_covariance_predicts_the_corner_scatter():
    """On drawn quads with known image noise the corners' whitened errors have unit
    variance (the covariance is neither over- nor under-confident), and the predicted
    sigma follows the noise."""
    rng = np.random.default_rng(7)
    sigma = {}
    for noise in (4.0, 12.0):
        whitened, predicted = [], []
        for _ in range(80):
            truth = _random_quad(rng)
            gray = _drawn_quad(truth, rng, noise)
            fit = fit_edges(gray, truth + rng.uniform(-0.3, 0.3, truth.shape))
            assert fit is not None
            L = np.linalg.cholesky(fit.covariance)
            whitened.append(np.linalg.solve(L, (fit.corners - truth).ravel()))
            predicted.append(np.sqrt(np.diag(fit.covariance)).mean())
        z = np.concatenate(whitened)
        assert 0.75 < z.std() < 1.35, (noise, z.std())
        sigma[noise] = float(np.mean(predicted))
    assert 2.2 < sigma[12.0] / sigma[4.0] < 3.8, sigma


def test_edge_fit_outward_is_how_the_corners_move_when_the_square_grows():
    rng = np.random.default_rng(3)
    truth = _random_quad(rng)
    centre = truth.mean(axis=0)
    # a square 0.5 px larger on every side: the corners move along their diagonals
    fit = fit_edges(_drawn_quad(truth, rng, 0.0), truth)
    assert fit is not None
    lines = [(truth[k], truth[(k + 1) % 4]) for k in range(4)]
    grown = []
    for k in range(4):
        (a0, a1), (b0, b1) = lines[k - 1], lines[k]
        shifted = []
        for p0, p1 in ((a0, a1), (b0, b1)):
            d = (p1 - p0) / np.linalg.norm(p1 - p0)
            n = np.array([-d[1], d[0]])
            n = n if (p0 - centre) @ n > 0 else -n
            shifted.append((p0 + 0.5 * n, d))
        (pa, da), (pb, db) = shifted
        s = np.linalg.solve(np.column_stack([da, -db]), pb - pa)
        grown.append(pa + s[0] * da)
    np.testing.assert_allclose(0.5 * fit.outward, (np.array(grown) - truth).ravel(),
                               atol=0.02)


def test_fit_edges_needs_at_least_one_pass():
    rng = np.random.default_rng(1)
    truth = _random_quad(rng)
    with pytest.raises(ConfigError, match="passes >= 1"):
        fit_edges(_drawn_quad(truth, rng, 2.0), truth, passes=0)
