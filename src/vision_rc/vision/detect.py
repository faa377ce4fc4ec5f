"""ArUco detection with OpenCV's ``ArucoDetector`` and a measured corner refinement.

Detection runs in two stages. The whole image goes through ``detectMarkers`` without
refinement (the cheap part that finds the quads and decodes the ids); the corners of the
markers asked for are then refined by a second ``ArucoDetector`` run on a small crop
around each marker, with the refinement method of :class:`DetectorConfig`. OpenCV's
APRILTAG refinement costs about 10x a bare detect on a full 640x480 image; on a crop the
size of the marker it costs a fraction of a millisecond and gives the same corners (the
refinement only looks at the marker's neighbourhood). Which method is most accurate on
rendered frames is measured by ``benchmarks/bench_tracker.py`` (benchmarks/RESULTS.md).

APRILTAG refinement returns corners in the AprilTag library's pixel convention, where
a pixel's centre is at (0.5, 0.5) (AprilRobotics/apriltag issue 121), not OpenCV's
(0, 0): its corners sit about +0.46 px off in x and y against the other methods and the
gold corners of OpenCV's own test photographs, and about +0.42 px against the truth on
renders. :class:`MarkerDetector` subtracts the convention's 0.5 px
(``DetectorConfig.apriltag_centre_offset_px``), so every method reports OpenCV pixels.

OpenCV's AprilTag refinement fits its lines to the boundary between thresholded pixels,
which lies on half-pixel positions: on an edge that runs along the pixel grid every
boundary point is on the same half-pixel line and the corner snaps to it, whatever the
edge's true sub-pixel position (0.3-0.4 px RMS on near axis-aligned markers against
0.13 px on turned ones). The upstream AprilTag library closes this with a gradient step
along each edge (``refine_edges``), which OpenCV's port does not have;
:func:`refine_edges` is that step (``DetectorConfig.edge_refinement``): the grey profile
across each side is sampled (bilinear, ``cv2.remap``), each profile's edge is its
gradient centroid, ``cv2.fitLine`` fits each side and adjacent sides intersect.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from vision_rc.errors import ConfigError, ShapeError

__all__ = ["REFINEMENTS", "Detection", "DetectorConfig", "EdgeFit", "MarkerDetector",
           "fit_edges", "refine_edges", "to_gray"]

#: refinement name -> OpenCV constant
REFINEMENTS: dict[str, int] = {
    "NONE": cv2.aruco.CORNER_REFINE_NONE,
    "SUBPIX": cv2.aruco.CORNER_REFINE_SUBPIX,
    "CONTOUR": cv2.aruco.CORNER_REFINE_CONTOUR,
    "APRILTAG": cv2.aruco.CORNER_REFINE_APRILTAG,
}


@dataclass(frozen=True)
class DetectorConfig:
    """How markers are found.

    ``refinement`` is one of :data:`REFINEMENTS`. ``refine_on_crop`` refines on a crop
    of ``crop_margin`` times the marker's size around it (same OpenCV refinement, a
    fraction of the cost); False runs the refinement on the whole image, as a single
    ``detectMarkers`` call would. ``apriltag_min_white_black_diff`` (OpenCV's
    ``aprilTagMinWhiteBlackDiff``, default 5 grey levels) is raised to 40: on a noisy
    crop the AprilTag quad search otherwise spends most of its time on noise clusters;
    a printed marker's contrast is far above it, and the refined corners are the same
    (``benchmarks/bench_tracker.py`` measures both). A refinement that loses the marker
    leaves the coarse corners with ``Detection.refined = False``.
    ``adaptive_window_max`` caps the adaptive-threshold windows of the whole-image pass
    (OpenCV's default 23 runs windows of 3, 13 and 23 px; 13 runs two and costs a third
    less; None keeps OpenCV's default). The 23 px window helps large, blurred markers,
    which the cell's 1-1.5 m view does not have; the benchmark counts detections.
    ``edge_refinement`` runs :func:`refine_edges` on the refined corners (APRILTAG only;
    see the module docstring).
    """

    refinement: str = "APRILTAG"
    refine_on_crop: bool = True
    crop_margin: float = 0.3
    detect_inverted: bool = False
    apriltag_centre_offset_px: float = 0.5
    apriltag_decimate: float = 0.0
    apriltag_min_white_black_diff: int = 40
    adaptive_window_max: int | None = 13
    edge_refinement: bool = True

    def __post_init__(self) -> None:
        if self.refinement not in REFINEMENTS:
            raise ConfigError(f"refinement {self.refinement!r} is not one of "
                              f"{sorted(REFINEMENTS)}")
        if self.adaptive_window_max is not None and (self.adaptive_window_max < 3
                                                     or self.adaptive_window_max % 2 == 0):
            raise ConfigError("adaptive_window_max must be an odd window size >= 3 (px) or "
                              f"None, got {self.adaptive_window_max}")
        if not 0.1 <= self.crop_margin <= 5:
            raise ConfigError(f"crop_margin must be in [0.1, 5], got {self.crop_margin}")


@dataclass(frozen=True)
class EdgeFit:
    """Corners from four fitted edge lines, and what the fit says of their noise.

    ``corners`` (4, 2) in detectMarkers order; ``covariance`` (8, 8) of the corners
    flattened as ``[x0, y0, x1, y1, ...]`` (px^2), propagated from each line's fit:
    the scatter of that side's edge points about its line gives the line's offset and
    angle uncertainty, and each corner is where two lines meet (corners that share a
    line are correlated). It is the random part only: a bias common to every edge
    point of a side (blur, the renderer's or the lens's) leaves no scatter.
    ``outward`` (8,) is how the corners move when every side moves 1 px outwards (an
    edge bias common to the four sides shows up along it: a larger or smaller square,
    which PnP reads as range). ``residual_px`` is the RMS distance of the edge points
    from their lines.
    """

    corners: NDArray[np.float64]
    covariance: NDArray[np.float64]
    outward: NDArray[np.float64]
    residual_px: float


@dataclass(frozen=True)
class Detection:
    """One decoded marker: id and (4, 2) corners in detectMarkers order (TL, TR, BR, BL).

    ``refined`` says whether the configured corner refinement ran on these corners;
    ``edges`` is the edge step's fit (:class:`EdgeFit`: the corners' covariance), None
    where the edge step did not run.
    """

    marker_id: int
    corners: NDArray[np.float64]
    refined: bool = False
    edges: EdgeFit | None = None

    @property
    def side_px(self) -> float:
        """Shortest side of the quad in pixels."""
        return float(np.min(np.linalg.norm(self.corners - np.roll(self.corners, -1, 0), axis=1)))


def to_gray(image: NDArray[np.uint8], *, bgr: bool = False) -> NDArray[np.uint8]:
    """Single-channel uint8 view of an RGB (or BGR) or already grey image."""
    arr = np.asarray(image)
    if arr.dtype != np.uint8:
        raise ShapeError(f"image must be uint8, got {arr.dtype}")
    if arr.ndim == 2:
        return np.asarray(arr, dtype=np.uint8)
    if arr.ndim == 3 and arr.shape[2] == 3:
        code = cv2.COLOR_BGR2GRAY if bgr else cv2.COLOR_RGB2GRAY
        return np.asarray(cv2.cvtColor(arr, code), dtype=np.uint8)
    if arr.ndim == 3 and arr.shape[2] == 4:
        code = cv2.COLOR_BGRA2GRAY if bgr else cv2.COLOR_RGBA2GRAY
        return np.asarray(cv2.cvtColor(arr, code), dtype=np.uint8)
    raise ShapeError(f"image must be (H, W), (H, W, 3) or (H, W, 4), got {arr.shape}")


class MarkerDetector:
    """``detect(gray, ids=None) -> list[Detection]`` with the configured refinement."""

    def __init__(self, dictionary: cv2.aruco.Dictionary,
                 config: DetectorConfig | None = None) -> None:
        self.config = config if config is not None else DetectorConfig()
        self.dictionary = dictionary
        coarse = cv2.aruco.DetectorParameters()
        coarse.detectInvertedMarker = self.config.detect_inverted
        refined = cv2.aruco.DetectorParameters()
        if self.config.adaptive_window_max is not None:
            coarse.adaptiveThreshWinSizeMax = self.config.adaptive_window_max
            refined.adaptiveThreshWinSizeMax = self.config.adaptive_window_max
        refined.detectInvertedMarker = self.config.detect_inverted
        refined.cornerRefinementMethod = REFINEMENTS[self.config.refinement]
        refined.aprilTagQuadDecimate = self.config.apriltag_decimate
        refined.aprilTagMinWhiteBlackDiff = self.config.apriltag_min_white_black_diff
        two_stage = self.config.refine_on_crop and self.config.refinement != "NONE"
        self._coarse = cv2.aruco.ArucoDetector(dictionary, coarse if two_stage else refined)
        self._fine = cv2.aruco.ArucoDetector(dictionary, refined) if two_stage else None
        self._apriltag_shift = (self.config.apriltag_centre_offset_px
                                if self.config.refinement == "APRILTAG" else 0.0)

    def detect_all(self, gray: NDArray[np.uint8]) -> tuple[list[Detection], int]:
        """All markers of the whole image (one ``detectMarkers`` call, no crop stage)
        and the number of rejected candidate quads."""
        corners, ids, rejected = self._coarse.detectMarkers(gray)
        refined = self._fine is None and self.config.refinement != "NONE"
        shift = self._apriltag_shift if refined else 0.0
        found = [] if ids is None else [
            Detection(int(i), np.asarray(c, dtype=float).reshape(4, 2) - shift, refined)
            for c, i in zip(corners, ids.ravel(), strict=True)]
        return found, len(rejected)

    def detect(self, gray: NDArray[np.uint8], ids: set[int] | None = None) -> list[Detection]:
        """Markers found in ``gray`` (only ``ids`` if given), corners refined."""
        if gray.ndim != 2 or gray.dtype != np.uint8:
            raise ShapeError(f"detect needs a uint8 grey image (H, W), got {gray.dtype} "
                             f"{gray.shape}")
        found, _ = self.detect_all(gray)
        if ids is not None:
            found = [d for d in found if d.marker_id in ids]
        if self._fine is None:
            return found
        return [self._refine(gray, d) for d in found]

    def _refine(self, gray: NDArray[np.uint8], coarse: Detection) -> Detection:
        h, w = gray.shape
        lo = coarse.corners.min(axis=0)
        hi = coarse.corners.max(axis=0)
        pad = self.config.crop_margin * float(np.max(hi - lo)) + 4.0
        x0, y0 = (max(int(v), 0) for v in np.floor(lo - pad))
        x1, y1 = int(min(np.ceil(hi[0] + pad), w)), int(min(np.ceil(hi[1] + pad), h))
        assert self._fine is not None
        corners, ids, _ = self._fine.detectMarkers(np.ascontiguousarray(gray[y0:y1, x0:x1]))
        if ids is not None:
            centre = coarse.corners.mean(axis=0)
            for c, i in zip(corners, ids.ravel(), strict=True):
                pts = (np.asarray(c, dtype=float).reshape(4, 2) + np.array([x0, y0])
                       - self._apriltag_shift)
                # the same marker: same id and the same place (a crop may hold others)
                if int(i) == coarse.marker_id and np.linalg.norm(pts.mean(0) - centre) < 4.0:
                    fit = (self._fit_edges(gray, pts) if self.config.edge_refinement
                           and self.config.refinement == "APRILTAG" else None)
                    if fit is not None:
                        return Detection(coarse.marker_id, fit.corners, True, fit)
                    return Detection(coarse.marker_id, pts, refined=True)
        return coarse  # the crop lost it: coarse corners, refined=False says so

    def _fit_edges(self, gray: NDArray[np.uint8],
                   corners: NDArray[np.float64]) -> EdgeFit | None:
        """:func:`fit_edges` with profiles that stay within the marker's black border
        and the one-cell quiet zone (0.45 cell each way, at most 2.5 px); markers under
        about 2.2 px per cell keep their corners (None)."""
        side_px = float(np.min(np.linalg.norm(corners - np.roll(corners, -1, 0), axis=1)))
        half_width = min(2.5, 0.45 * side_px / (self.dictionary.markerSize + 2))
        if half_width < 1.0:
            return None
        return fit_edges(gray, corners, half_width_px=half_width)


def refine_edges(gray: NDArray[np.uint8], corners: NDArray[np.float64], *,
                 half_width_px: float = 2.5, step_px: float = 0.25,
                 end_fraction: float = 0.15) -> NDArray[np.float64]:
    """Corners of a dark quad moved onto the sub-pixel edges of ``gray``
    (:func:`fit_edges` without the covariance; the input corners if it cannot fit)."""
    fit = fit_edges(gray, corners, half_width_px=half_width_px, step_px=step_px,
                    end_fraction=end_fraction)
    return np.asarray(corners, dtype=np.float64).reshape(4, 2) if fit is None else fit.corners


def fit_edges(gray: NDArray[np.uint8], corners: NDArray[np.float64], *,
              half_width_px: float = 2.5, step_px: float = 0.25,
              end_fraction: float = 0.15, passes: int = 2) -> EdgeFit | None:
    """Corners of a dark quad moved onto the sub-pixel edges of ``gray``, with their
    covariance (:class:`EdgeFit`).

    Along each side (its middle ``1 - 2 * end_fraction``, one profile per pixel of
    length) the grey level is sampled across the side, ``half_width_px`` each way in
    ``step_px`` steps; each profile's edge is the centroid of its gradient magnitude.
    ``cv2.fitLine`` fits a line to each side's edge points and adjacent lines meet at the
    new corners. The image noise adds a floor to the gradient over the whole profile,
    which pulls each centroid towards the profile's middle, i.e. the side's starting
    line: a bias common to the side that its scatter does not show. Each further pass
    (``passes``) centres the profiles on the lines of the one before, where that pull
    vanishes. A side that gives too few points, or corners that would move more than
    ``half_width_px``, give None (keep the input corners).
    """
    if passes < 1:
        raise ConfigError(f"fit_edges needs passes >= 1, got {passes}")
    c = np.asarray(corners, dtype=np.float64).reshape(4, 2)
    h, w = gray.shape[:2]
    # work on the quad's neighbourhood only (float32 for the bilinear samples); later
    # passes start up to half_width_px away from the input corners
    reach = 2.0 * half_width_px + 2.0
    x0, y0 = (max(int(v), 0) for v in np.floor(c.min(axis=0) - reach))
    x1 = min(int(np.ceil(c[:, 0].max() + reach)) + 1, w)
    y1 = min(int(np.ceil(c[:, 1].max() + reach)) + 1, h)
    if x1 - x0 < 4 or y1 - y0 < 4:
        return None
    g = np.asarray(gray[y0:y1, x0:x1], dtype=np.float32)
    origin = np.array([x0, y0], dtype=np.float64)
    local = c - origin
    fit = None
    for _ in range(passes):
        fit = _fit_edges_once(g, local, half_width_px, step_px, end_fraction)
        if fit is None or np.max(np.linalg.norm(fit[0] - (c - origin), axis=1)) > \
                half_width_px:
            return None
        local = fit[0]
    assert fit is not None
    corners_local, lines, line_var, residual = fit
    covariance, outward = _corner_covariance(corners_local, lines, line_var)
    return EdgeFit(corners_local + origin, covariance, outward, residual)


_Line = tuple[NDArray[np.float64], NDArray[np.float64]]  # (point, unit direction)


def _fit_edges_once(g: NDArray[np.float32], local: NDArray[np.float64], half_width_px: float,
                    step_px: float, end_fraction: float
                    ) -> tuple[NDArray[np.float64], list[_Line], list[tuple[float, float]],
                               float] | None:
    """One pass of :func:`fit_edges` on the crop ``g`` (corners in its pixels): the new
    corners, the four lines, each line's (offset, angle) variance and the RMS residual."""
    offsets = np.arange(-half_width_px, half_width_px + 1e-9, step_px)
    mid = 0.5 * (offsets[1:] + offsets[:-1])
    sides = []
    for k in range(4):
        p0, p1 = local[k], local[(k + 1) % 4]
        length = float(np.linalg.norm(p1 - p0))
        n_samples = int(length * (1 - 2 * end_fraction))
        if n_samples < 4:
            return None
        along = (p1 - p0) / length
        normal = np.array([-along[1], along[0]])
        t = end_fraction + (1 - 2 * end_fraction) / (n_samples - 1) * np.arange(n_samples)
        sides.append((p0 + t[:, None] * (p1 - p0), normal))
    # one remap for the four sides' profiles
    base = np.concatenate([b for b, _ in sides])
    normals = np.concatenate([np.broadcast_to(nv, b.shape) for b, nv in sides])
    pts = base[:, None, :] + offsets[None, :, None] * normals[:, None, :]
    profile = cv2.remap(g, pts[..., 0].astype(np.float32), pts[..., 1].astype(np.float32),
                        cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    grad = np.abs(np.diff(profile, axis=1))
    weight = grad.sum(axis=1)
    shift = (grad @ mid) / np.maximum(weight, 1e-12)
    edge = base + shift[:, None] * normals
    lines: list[_Line] = []
    line_var: list[tuple[float, float]] = []
    sq_res: list[float] = []
    n_res = 0
    start = 0
    for b, _ in sides:
        sl = slice(start, start + len(b))
        start += len(b)
        ok = weight[sl] > 1e-3 * max(float(weight[sl].max()), 1e-9)
        if ok.sum() < 4:
            return None
        pts_k = edge[sl][ok]
        vx, vy, px, py = cv2.fitLine(pts_k.astype(np.float32), cv2.DIST_L2, 0, 0.01,
                                     0.01).ravel()
        point = np.array([px, py], dtype=np.float64)
        direction = np.array([vx, vy], dtype=np.float64)
        # the line's noise from its points' scatter: offset at the centroid s^2 / n,
        # angle s^2 / sum(t^2) (t along the line from the centroid; 2 dof are the
        # fit's). Neighbouring profiles share pixels (bilinear samples 1 px apart, and
        # whatever blur the image has), so the points are not independent: both
        # variances grow by (1 + rho) / (1 - rho), rho the residuals' lag-1
        # correlation along the side (an AR(1) effective sample size)
        rel = pts_k - point
        t = rel @ direction
        d = rel @ np.array([-direction[1], direction[0]])
        n_k = len(d)
        ss = float(d @ d)
        s2 = ss / max(n_k - 2, 1)
        rho = min(max(float(d[1:] @ d[:-1]) / max(ss, 1e-30), 0.0), 0.9)
        inflate = (1.0 + rho) / (1.0 - rho)
        lines.append((point, direction))
        line_var.append((inflate * s2 / n_k, inflate * s2 / max(float(t @ t), 1e-12)))
        sq_res.append(ss)
        n_res += n_k
    out = np.empty_like(local)
    for k in range(4):
        (pa, da), (pb, db) = lines[k - 1], lines[k]  # corner k joins sides k-1 and k
        ax, ay, bx, by = float(da[0]), float(da[1]), float(db[0]), float(db[1])
        # pa + s da = pb + u db; the 2x2 algebra written out (this runs per frame)
        cross = bx * ay - ax * by  # det [da, -db]
        if abs(cross) < 1e-6:
            return None
        dx, dy = float(pb[0] - pa[0]), float(pb[1] - pa[1])
        s_a = (by * dx - bx * dy) / -cross
        out[k] = float(pa[0]) + s_a * ax, float(pa[1]) + s_a * ay
    return out, lines, line_var, float(np.sqrt(sum(sq_res) / max(n_res, 1)))


def _corner_covariance(corners: NDArray[np.float64], lines: list[_Line],
                       line_var: list[tuple[float, float]]
                       ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The corners' (8, 8) covariance from the lines' (offset, angle) variances, and
    ``outward`` (d corners / d every side 1 px outwards)."""
    # corner k is where lines k-1 and k meet; a line moved by delta along its normal at
    # the corner (delta = offset + t * angle) moves the corner by N^-1 [delta_a, delta_b],
    # N the two lines' normals as rows
    J = np.zeros((8, 8))
    for k in range(4):
        ka, kb = (k - 1) % 4, k
        (pa, da), (pb, db) = lines[ka], lines[kb]
        ax, ay, bx, by = float(da[0]), float(da[1]), float(db[0]), float(db[1])
        ox, oy = float(corners[k, 0]), float(corners[k, 1])
        # N = [[-ay, ax], [-by, bx]]; N^-1 = [[bx, -ax], [by, -ay]] / det
        det_n = -ay * bx + ax * by
        cols = ((bx / det_n, by / det_n), (-ax / det_n, -ay / det_n))
        for (kl, pl, (ux, uy)), (cx, cy) in zip(((ka, pa, (ax, ay)), (kb, pb, (bx, by))),
                                                 cols, strict=True):
            t_at = (ox - float(pl[0])) * ux + (oy - float(pl[1])) * uy
            J[2 * k, 2 * kl] += cx
            J[2 * k + 1, 2 * kl] += cy
            J[2 * k, 2 * kl + 1] += cx * t_at
            J[2 * k + 1, 2 * kl + 1] += cy * t_at
    # each side's normal points outwards or inwards
    centre = corners.mean(axis=0)
    outward = np.zeros(8)
    for k, (p, d) in enumerate(lines):
        sign = 1.0 if float((p - centre) @ np.array([-d[1], d[0]])) > 0 else -1.0
        outward += sign * J[:, 2 * k]
    cov = J @ np.diag(np.ravel(line_var)) @ J.T
    return 0.5 * (cov + cov.T), outward
