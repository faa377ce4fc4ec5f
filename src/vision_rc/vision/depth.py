"""RGB-D fusion: the marker plane from the depth image, combined with the PnP pose.

Range is a single-marker PnP's weak axis (it comes from the marker's apparent size, so
its error grows about with z^2 / (f * side)), and so is the tilt near fronto-parallel.
The depth image measures exactly those: the plane the marker lies in gives its normal
(2 DOF) and its distance (1 DOF) from hundreds of pixels. In-plane rotation and the
lateral position stay the image's. :func:`fuse_pose` solves the small weighted
least-squares problem over both: the four corners' reprojection (sigma in px) and the
plane's three parameters (with the fit's own covariance), a few Gauss-Newton steps from
the PnP pose. The covariance it returns says what each source pinned down.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from vision_rc.errors import ShapeError
from vision_rc.vision.intrinsics import CameraIntrinsics
from vision_rc.vision.markers import marker_object_points

__all__ = ["FusedPose", "PlaneFit", "fit_marker_plane", "fuse_pose", "skew"]


@dataclass(frozen=True)
class PlaneFit:
    """A plane ``normal . p = offset_m`` (camera frame) fitted to depth pixels.

    ``normal`` points towards the camera. The fit itself is ``m . p = 1`` with
    ``m = inverse_depth_coeffs = normal / offset_m`` and information matrix
    ``inverse_depth_info`` (inverse covariance of ``m``), which carries the correlation
    between the normal and the offset that the separate sigmas below leave out.
    ``axes`` are the in-plane principal directions (rows) with ``normal_sigma_rad`` the
    tilt uncertainty about each;
    ``offset_sigma_m`` the uncertainty of the offset; ``residual_m`` the robust RMS
    distance of the inliers; ``inlier_fraction`` of the ``n_points`` valid pixels.
    """

    normal: NDArray[np.float64]
    offset_m: float
    inverse_depth_coeffs: NDArray[np.float64]
    inverse_depth_info: NDArray[np.float64]
    axes: NDArray[np.float64]
    normal_sigma_rad: NDArray[np.float64]
    offset_sigma_m: float
    residual_m: float
    n_points: int
    inlier_fraction: float


@dataclass(frozen=True)
class FusedPose:
    """The fused ``camera_T_marker`` and its 6x6 covariance (rotation vector, position).

    ``sigma`` is the square root of the covariance's diagonal: ``[rx, ry, rz]`` (rad,
    camera frame, small rotation applied on the left) then ``[x, y, z]`` (m).
    """

    camera_T_marker: NDArray[np.float64]
    covariance: NDArray[np.float64]

    @property
    def sigma(self) -> NDArray[np.float64]:
        return np.sqrt(np.clip(np.diag(self.covariance), 0.0, None))


def skew(v: NDArray[np.float64]) -> NDArray[np.float64]:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def fit_marker_plane(depth: NDArray[np.float32], intrinsics: CameraIntrinsics,
                     corners: NDArray[np.float64], *, shrink: float = 1.1,
                     min_points: int = 30, outlier_sigma: float = 3.0,
                     depth_floor_m: float = 0.0,
                     min_residual_m: float = 2e-4,
                     outlier_floor_m: float = 0.015) -> PlaneFit | None:
    """Fit the plane of the pixels inside the marker quad (shrunk about its centre).

    Pixels with no return (0) are skipped; one robust pass (MAD) drops outliers before
    the final fit. Returns None with fewer than ``min_points`` valid pixels.
    ``depth_floor_m`` is added in quadrature to the offset uncertainty (a systematic
    depth bias that no averaging removes).
    """
    h, w = depth.shape
    centre = corners.mean(axis=0)
    quad = centre + shrink * (corners - centre)
    x0, y0 = np.maximum(np.floor(quad.min(axis=0)).astype(int), 0)
    x1, y1 = np.minimum(np.ceil(quad.max(axis=0)).astype(int) + 1, [w, h])
    if x1 - x0 < 3 or y1 - y0 < 3:
        return None
    mask = np.zeros((y1 - y0, x1 - x0), np.uint8)
    shift = 4  # sub-pixel polygon vertices, 1/16 px
    cv2.fillConvexPoly(mask, np.rint((quad - [x0, y0]) * (1 << shift)).astype(np.int32), 1,
                       lineType=cv2.LINE_8, shift=shift)
    roi = depth[y0:y1, x0:x1]
    vs, us = np.nonzero((mask > 0) & (roi > 0) & np.isfinite(roi))
    if vs.size < min_points:
        return None
    z = roi[vs, us].astype(np.float64)
    A = np.empty((len(z), 3))
    if np.any(intrinsics.dist_coeffs != 0):
        pix = np.column_stack([us + x0, vs + y0]).astype(np.float64)
        A[:, :2] = cv2.undistortPoints(pix.reshape(-1, 1, 2), intrinsics.camera_matrix,
                                       intrinsics.dist_coeffs).reshape(-1, 2)
    else:
        A[:, 0] = (us + (x0 - intrinsics.cx)) * (1.0 / intrinsics.fx)
        A[:, 1] = (vs + (y0 - intrinsics.cy)) * (1.0 / intrinsics.fy)
    A[:, 2] = 1.0
    # A plane n . p = offset through p = z * (x, y, 1) is linear in inverse depth:
    # 1/z = (n / offset) . (x, y, 1). The sensor's error is in z (along the ray), not
    # along the normal, so a total-least-squares (eigenvector) fit of the 3-D points
    # tilts a tilted plane (about 1 deg at 30 deg tilt, 1.5 m, measured); ordinary least
    # squares in 1/z over exact pixel rays has no such bias, and the error of 1/z,
    # sigma_z / z^2, is nearly constant for a structured-light sensor (sigma_z ~ z^2).
    y = 1.0 / z
    n_all = len(z)
    m = np.linalg.solve(A.T @ A, A.T @ y)
    res = y - A @ m
    # robust scale of the residuals (least-squares residuals are centred; every 4th
    # pixel is plenty for a scale and a quarter of the cost)
    mad = 1.4826 * float(np.median(np.abs(res[::4])))
    # a quantized, nearly fronto-parallel patch has most pixels on one disparity level
    # (MAD = 0): never trim closer than ``outlier_floor_m`` to the plane
    z_typical = 1.0 / float(np.mean(y))
    keep = np.abs(res) <= max(outlier_sigma * mad, outlier_floor_m / z_typical**2)
    n = int(np.count_nonzero(keep))
    if n < min_points or n == n_all:
        keep = np.ones(n_all, dtype=bool)
        n = n_all
        Ak, yk = A, y
    else:
        Ak, yk = A[keep], y[keep]
    AtA = Ak.T @ Ak
    m = np.linalg.solve(AtA, Ak.T @ yk)
    res = yk - Ak @ m
    z_mean = 1.0 / float(np.mean(yk))
    # never claim a better fit than ``min_residual_m`` per pixel (flat quantized patches)
    sigma_inv = max(float(np.sqrt(res @ res / max(n - 3, 1))), min_residual_m / z_mean**2)
    cov_m = sigma_inv**2 * np.linalg.inv(AtA)
    norm_m = float(np.linalg.norm(m))
    sign = -1.0 if m[2] > 0 else 1.0  # normal towards the camera (negative z component)
    normal = sign * m / norm_m
    offset = sign / norm_m
    J_n = sign * (np.eye(3) - np.outer(normal, normal)) / norm_m
    cov_n = J_n @ cov_m @ J_n.T
    J_d = -sign * m / norm_m**3
    offset_var = float(J_d @ cov_m @ J_d)
    evals, evecs = np.linalg.eigh(cov_n)  # rank 2: the smallest belongs to the normal
    axes = evecs[:, 1:].T
    normal_sigma = np.sqrt(np.maximum(evals[1:], 1e-16))
    offset_sigma = float(np.hypot(np.sqrt(offset_var), depth_floor_m))
    # a systematic depth bias b moves m by -m b / offset
    cov_m_total = cov_m + np.outer(m, m) * (depth_floor_m / offset) ** 2
    f64 = np.float64
    return PlaneFit(np.asarray(normal, f64), float(offset), np.asarray(m, f64),
                    np.asarray(np.linalg.inv(cov_m_total), f64), np.asarray(axes, f64),
                    np.asarray(normal_sigma, f64), offset_sigma, sigma_inv * z_mean**2, n,
                    n / n_all)


def _project(camera_T_marker: NDArray[np.float64], obj: NDArray[np.float64],
             intr: CameraIntrinsics) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Pixels (4, 2) of the marker corners and the (8, 6) Jacobian w.r.t. (w, t)."""
    R, t = camera_T_marker[:3, :3], camera_T_marker[:3, 3]
    rp = obj @ R.T
    X = rp + t
    if np.any(intr.dist_coeffs != 0):
        px, _ = cv2.projectPoints(obj, cv2.Rodrigues(R)[0], t, intr.camera_matrix,
                                  intr.dist_coeffs)
        uv = px.reshape(-1, 2)
    else:
        uv = np.column_stack([intr.fx * X[:, 0] / X[:, 2] + intr.cx,
                              intr.fy * X[:, 1] / X[:, 2] + intr.cy])
    z = X[:, 2]
    zero = np.zeros_like(z)
    duv_dX = np.stack([np.stack([intr.fx / z, zero, -intr.fx * X[:, 0] / z**2], axis=1),
                       np.stack([zero, intr.fy / z, -intr.fy * X[:, 1] / z**2], axis=1)],
                      axis=1)  # (n, 2, 3)
    # X = exp(w) R p + t: dX/dw = -[R p]x, dX/dt = I
    dX_dw = np.stack([-skew(r) for r in rp])
    J = np.concatenate([duv_dX @ dX_dw, duv_dX], axis=2).reshape(-1, 6)
    return np.asarray(uv, dtype=np.float64), np.asarray(J, dtype=np.float64)


def fuse_pose(camera_T_marker: NDArray[np.float64], corners: NDArray[np.float64],
              side_m: float, intrinsics: CameraIntrinsics, plane: PlaneFit | None, *,
              corner_sigma_px: float | None = None,
              corner_covariance: NDArray[np.float64] | None = None,
              iterations: int = 1) -> FusedPose:
    """Weighted least squares over corner reprojection and (if given) the depth plane.

    The corners are weighed by ``corner_covariance`` ((8, 8) px^2, corners flattened
    ``[x0, y0, x1, ...]``, e.g. the detector's edge fit) or, without one, as independent
    with ``corner_sigma_px``. With ``plane=None`` it refines the PnP pose on the corners
    alone and returns its covariance (what the image alone knows).
    """
    if corner_covariance is not None:
        cov = np.asarray(corner_covariance, dtype=float)
        if cov.shape != (8, 8) or not np.all(np.isfinite(cov)):
            raise ShapeError(f"corner_covariance must be a finite (8, 8) matrix (px^2), got "
                             f"shape {cov.shape}")
        try:
            whiten = np.linalg.inv(np.linalg.cholesky(cov))  # W cov W^T = I
        except np.linalg.LinAlgError:
            raise ShapeError("corner_covariance must be symmetric positive definite") from None
    elif corner_sigma_px is not None and np.isfinite(corner_sigma_px) and corner_sigma_px > 0:
        whiten = np.eye(8) / corner_sigma_px
    else:
        raise ShapeError(f"fuse_pose needs corner_covariance or corner_sigma_px > 0 (px), "
                         f"got corner_sigma_px={corner_sigma_px}")
    obj = marker_object_points(side_m)
    T = camera_T_marker.copy()
    meas = np.asarray(corners, dtype=float).reshape(4, 2)
    info = np.eye(6)
    for _ in range(iterations):
        uv, J = _project(T, obj, intrinsics)
        rows = [whiten @ J]
        res = [whiten @ (uv - meas).ravel()]
        if plane is not None:
            # predicted plane of the marker, m = n / (n . t), against the measured one,
            # whitened by the fit's information matrix (normal and offset together)
            n_marker, t = T[:3, 2], T[:3, 3]
            nt = float(n_marker @ t)
            m_pred = n_marker / nt
            dm_dn = (np.eye(3) * nt - np.outer(n_marker, t)) / nt**2
            Jm = np.hstack([dm_dn @ -skew(n_marker), -np.outer(n_marker, n_marker) / nt**2])
            chol = np.linalg.cholesky(plane.inverse_depth_info)  # info = chol @ chol.T
            rows.append(chol.T @ Jm)
            res.append(chol.T @ (m_pred - plane.inverse_depth_coeffs))
        A = np.vstack(rows)
        r = np.concatenate(res)
        info = A.T @ A
        step = -np.linalg.solve(info, A.T @ r)
        T_new = np.eye(4)
        T_new[:3, :3] = cv2.Rodrigues(step[:3])[0] @ T[:3, :3]
        T_new[:3, 3] = T[:3, 3] + step[3:]
        T = T_new
        if np.linalg.norm(step) < 1e-10:
            break
    covariance = np.asarray(np.linalg.inv(info), dtype=np.float64)
    return FusedPose(T, covariance)
