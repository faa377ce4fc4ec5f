"""The repeated path of the paper's experiments (Fig. 15) and its frames.

:func:`fig15_via_points` gives ``n`` marker poses ``task_T_marker`` on a closed curve in
the task frame's yz plane, one per knot, with a fixed orientation: the marker faces the
camera (marker z along task +x, marker x along task +y, marker y along task +z). The
paper does not tabulate its curve; this one has the same character (about 0.4 m by
0.25 m, a figure with one lobe tighter than the other, 60 via-points).

The frame helpers implement docs/architecture.md §3: the robot is asked for
``base_T_camera(nominal) @ camera_T_task @ via_task`` and IK targets the flange through
the nominal ``flange_T_marker``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from vision_rc.errors import ShapeError
from vision_rc.transforms import as_transform, invert

FloatArray = NDArray[np.float64]

__all__ = [
    "TASK_R_MARKER",
    "Task",
    "base_targets",
    "fig15_positions",
    "fig15_via_points",
    "flange_targets",
]

#: fixed orientation of the marker in the task frame along the whole path
TASK_R_MARKER = np.array([[0.0, 0.0, 1.0],
                          [1.0, 0.0, 0.0],
                          [0.0, 1.0, 0.0]])

_HALF_WIDTH_M = 0.20
_HALF_HEIGHT_M = 0.12


def fig15_positions(n: int = 60, scale: float = 1.0) -> NDArray[np.float64]:
    """``(n, 3)`` via-point positions (m) in the task frame, x = 0 (the yz plane).

    A closed curve through the task origin's neighbourhood: ``y = a sin(t)``,
    ``z = b (0.55 sin(2t) + 0.45 cos(t))`` for ``t = 2 pi i / n``.
    """
    if isinstance(n, bool) or not isinstance(n, int) or n < 4:
        raise ShapeError(f"n must be an integer >= 4 via-points, got {n!r}")
    if not (np.isfinite(scale) and scale > 0):
        raise ShapeError(f"scale must be a positive number, got {scale!r}")
    t = 2.0 * np.pi * np.arange(n) / n
    y = _HALF_WIDTH_M * np.sin(t)
    z = _HALF_HEIGHT_M * (0.55 * np.sin(2.0 * t) + 0.45 * np.cos(t))
    return scale * np.column_stack([np.zeros(n), y, z])


def fig15_via_points(n: int = 60, scale: float = 1.0) -> NDArray[np.float64]:
    """``(n, 4, 4)`` via-point marker poses ``task_T_marker`` (fixed orientation)."""
    P = fig15_positions(n, scale)
    out = np.tile(np.eye(4), (n, 1, 1))
    out[:, :3, :3] = TASK_R_MARKER
    out[:, :3, 3] = P
    return out


def _check_stack(T: NDArray[np.float64], name: str) -> NDArray[np.float64]:
    arr = np.asarray(T, dtype=float)
    if arr.ndim != 3 or arr.shape[1:] != (4, 4):
        raise ShapeError(f"{name} must have shape (n, 4, 4), got {arr.shape}")
    return arr


def base_targets(task_T_marker: NDArray[np.float64], base_T_camera: NDArray[np.float64],
                 camera_T_task: NDArray[np.float64]) -> NDArray[np.float64]:
    """Marker poses in the base frame, ``base_T_camera @ camera_T_task @ task_T_marker``.

    With the nominal ``base_T_camera`` this is what the robot is asked to do; with the
    true one it is where the marker must really be.
    """
    vias = _check_stack(task_T_marker, "task_T_marker")
    base_T_task = as_transform(base_T_camera, "base_T_camera") @ as_transform(
        camera_T_task, "camera_T_task")
    out: NDArray[np.float64] = np.einsum("ij,njk->nik", base_T_task, vias)
    return out


def flange_targets(base_T_marker: NDArray[np.float64],
                   flange_T_marker: NDArray[np.float64]) -> NDArray[np.float64]:
    """Flange poses that put the marker at ``base_T_marker`` (``@ inv(flange_T_marker)``)."""
    vias = _check_stack(base_T_marker, "base_T_marker")
    marker_T_flange = invert(as_transform(flange_T_marker, "flange_T_marker"))
    out: NDArray[np.float64] = np.einsum("nij,jk->nik", vias, marker_T_flange)
    return out


@dataclass(frozen=True)
class Task:
    """The via-points of the run, in the task frame and (nominally) in the base frame.

    ``base_vectors`` are the rc's 6-D via-points: position and the rotation vector of
    ``R_i R0^T`` relative to the fixed nominal orientation ``R0`` (that of via-point 0).
    """

    task_T_marker: FloatArray
    base_T_marker: FloatArray
    base_T_camera: FloatArray
    camera_T_task: FloatArray
    flange_T_marker: FloatArray
    R0: FloatArray

    @property
    def base_vectors(self) -> FloatArray:
        pos = self.base_T_marker[:, :3, 3]
        rot = Rotation.from_matrix(self.base_T_marker[:, :3, :3] @ self.R0.T).as_rotvec()
        return np.concatenate([pos, rot], axis=1)

    def pose_from_vector(self, vec: FloatArray) -> FloatArray:
        """``base_T_marker`` of a 6-D vector (or ``(k, 6)`` -> ``(k, 4, 4)``)."""
        v = np.atleast_2d(vec)
        out = np.tile(np.eye(4), (len(v), 1, 1))
        out[:, :3, :3] = Rotation.from_rotvec(v[:, 3:]).as_matrix() @ self.R0
        out[:, :3, 3] = v[:, :3]
        return out if np.ndim(vec) == 2 else out[0]
