"""The repeated path of the paper's experiments (Fig. 15) and its frames.

:func:`fig15_via_points` gives ``n`` marker poses ``task_T_marker`` on a closed curve in
the task frame's yz plane, one per knot, with a fixed orientation: the marker faces the
camera (marker z along task +x, marker x along task +y, marker y along task +z). The
paper does not tabulate its curve; this one has the same character (about 0.4 m by
0.25 m, a figure with one lobe tighter than the other, 60 via-points).

A path may also come from a file (``[scenario] path = "<file>.csv"`` in the cell file,
read by :func:`load_path_file`): one via-point per row, either in the task frame (header
``x,y,z,rx,ry,rz``: metres and the rotation vector of ``task_R_marker`` in radians) or in
joint space (header ``q1,...,qN``: radians, for ``vision-rc run --space joint``). The
path is periodic by construction -- after the last via-point comes the first -- so the
file lists each point once. It is refused, naming the line, when

* it is **not closed**: the step from the last row back to the first is zero (the first
  point repeated at the end) or more than :data:`CLOSING_STEP_FACTOR` times the median
  step between consecutive rows (an open path: the spline would jump back);
* a row **repeats** the row before it (a zero-length span);
* a value is not a finite number (NaN, inf, text);
* it has **too few** via-points for the spline: at least ``degree + 1``, and for the rc
  more than ``r + m + 1`` (``m = (degree + 1) / 2``).

A step is the Euclidean norm of the row difference; in the task frame the rotation part
counts as :data:`ROTATION_LENGTH_M` metres per radian of the relative rotation.

The frame helpers implement docs/architecture.md §3: the robot is asked for
``base_T_camera(nominal) @ camera_T_task @ via_task`` and IK targets the flange through
the nominal ``flange_T_marker``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from vision_rc.errors import ConfigError, ShapeError
from vision_rc.transforms import as_transform, invert

FloatArray = NDArray[np.float64]

__all__ = [
    "CLOSING_STEP_FACTOR",
    "FIG15",
    "ROTATION_LENGTH_M",
    "TASK_R_MARKER",
    "WORKSPACE_HEADER",
    "PathFile",
    "PathSpace",
    "Task",
    "base_targets",
    "fig15_positions",
    "fig15_via_points",
    "flange_targets",
    "load_path_file",
    "task_via_points",
]

#: the name of the built-in path (``[scenario] path = "fig15"``, the default)
FIG15 = "fig15"
#: the header of a task-frame path file
WORKSPACE_HEADER = ("x", "y", "z", "rx", "ry", "rz")
#: a path is not closed when its closing step exceeds this many median steps
CLOSING_STEP_FACTOR = 3.0
#: metres a radian of rotation counts for in a task-frame step
ROTATION_LENGTH_M = 0.1
#: two rows closer than this (step units: m or rad) are the same point
_SAME_POINT = 1e-9


class PathSpace(StrEnum):
    """Where a path's via-points live."""

    WORKSPACE = "workspace"  #: marker poses in the task frame
    JOINT = "joint"  #: joint angles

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


@dataclass(frozen=True)
class PathFile:
    """The via-points of a path file (:func:`load_path_file`), checked."""

    path: Path
    space: PathSpace
    header: tuple[str, ...]
    #: ``(n, 6)`` x, y, z, rx, ry, rz (task frame) or ``(n, nq)`` joint angles
    rows: FloatArray
    #: the file line (1-based) of each row
    lines: tuple[int, ...]

    @property
    def n(self) -> int:
        return len(self.rows)

    def task_T_marker(self, scale: float = 1.0) -> FloatArray:
        """``(n, 4, 4)`` marker poses in the task frame (positions times ``scale``)."""
        if self.space is not PathSpace.WORKSPACE:
            raise ConfigError(f"{self.path}: a joint-space path (header "
                              f"{','.join(self.header)}) has no task-frame poses; the "
                              "workspace cell needs a header x,y,z,rx,ry,rz -- joint-space "
                              "paths run in `vision-rc run --space joint`")
        out = np.tile(np.eye(4), (self.n, 1, 1))
        out[:, :3, :3] = Rotation.from_rotvec(self.rows[:, 3:]).as_matrix()
        out[:, :3, 3] = scale * self.rows[:, :3]
        return out


def _header_space(header: list[str], where: str) -> PathSpace:
    if tuple(header) == WORKSPACE_HEADER:
        return PathSpace.WORKSPACE
    if header and header == [f"q{k}" for k in range(1, len(header) + 1)]:
        return PathSpace.JOINT
    raise ConfigError(f"{where} line 1: header {','.join(header)!r}; expected "
                      f"{','.join(WORKSPACE_HEADER)} (task frame: m, rotation vector in rad) "
                      "or q1,q2,...,qN (joint angles in rad)")


def _steps(rows: FloatArray, space: PathSpace) -> FloatArray:
    """Step from each row to the next, the last one back to the first (``(n,)``)."""
    nxt = np.roll(rows, -1, axis=0)
    if space is PathSpace.JOINT:
        out: FloatArray = np.linalg.norm(nxt - rows, axis=1)
        return out
    dp = np.linalg.norm(nxt[:, :3] - rows[:, :3], axis=1)
    R = Rotation.from_rotvec(rows[:, 3:])
    dr = (Rotation.from_rotvec(nxt[:, 3:]) * R.inv()).magnitude()
    step: FloatArray = np.hypot(dp, ROTATION_LENGTH_M * dr)
    return step


def load_path_file(path: str | Path, *, degree: int = 3, r: int | None = None,
                   space: PathSpace | str | None = None) -> PathFile:
    """Read and check a path file (the rules are in the module doc).

    ``degree`` and ``r`` set the fewest via-points; ``space`` (if given) is the space the
    caller needs. Every refusal is a :class:`ConfigError` naming the file, the line, what
    was wrong and what would be right.
    """
    p = Path(path)
    where = str(p)
    try:
        text = p.read_text()
    except OSError as exc:
        raise ConfigError(f"{where}: cannot read the path file: {exc.strerror or exc}") from None
    numbered = [(k, ln.strip()) for k, ln in enumerate(text.splitlines(), start=1)
                if ln.strip() and not ln.lstrip().startswith("#")]
    if not numbered:
        raise ConfigError(f"{where}: empty path file; expected a header "
                          f"({','.join(WORKSPACE_HEADER)} or q1,...,qN) and one via-point per row")
    head_line, head = numbered[0]
    header = [h.strip() for h in head.split(",")]
    kind = _header_space(header, f"{where}")
    if space is not None and PathSpace(space) is not kind:
        raise ConfigError(f"{where}: a {kind} path (header {head!r}) where a {PathSpace(space)} "
                          "path is needed; a task-frame path has the header "
                          f"{','.join(WORKSPACE_HEADER)}, a joint-space one q1,...,qN")
    rows: list[list[float]] = []
    lines: list[int] = []
    for k, line in numbered[1:]:
        cells = [c.strip() for c in line.split(",")]
        if len(cells) != len(header):
            raise ConfigError(f"{where} line {k}: {len(cells)} values, the header has "
                              f"{len(header)} ({','.join(header)})")
        values = []
        for name, cell in zip(header, cells, strict=True):
            try:
                v = float(cell)
            except ValueError:
                v = math.nan
            if not math.isfinite(v):
                raise ConfigError(f"{where} line {k} (via-point {len(rows)}): {name} = "
                                  f"{cell!r}; every value must be a finite number "
                                  f"({'m or rad' if kind is PathSpace.WORKSPACE else 'rad'})")
            values.append(v)
        rows.append(values)
        lines.append(k)
    m = (degree + 1) // 2
    need = degree + 1 if r is None else max(degree + 1, r + m + 2)
    need = max(need, 4)
    if len(rows) < need:
        why = f"degree {degree}" + ("" if r is None else f" and r = {r} (the rc needs "
                                                          f"n > r + m + 1 = {r + m + 1})")
        raise ConfigError(f"{where}: {len(rows)} via-points is too few for {why}; give at "
                          f"least {need} rows after the header (line {head_line})")
    arr = np.array(rows, dtype=float)
    steps = _steps(arr, kind)
    unit = "m" if kind is PathSpace.WORKSPACE else "rad"
    for i in range(len(arr) - 1):
        if steps[i] <= _SAME_POINT:
            raise ConfigError(f"{where} line {lines[i + 1]} (via-point {i + 1}): repeats the "
                              f"point of line {lines[i]}; every via-point must differ from "
                              "the one before it (delete the repeated row)")
    closing = float(steps[-1])
    typical = float(np.median(steps[:-1]))
    if closing <= _SAME_POINT:
        raise ConfigError(f"{where} line {lines[-1]} (via-point {len(arr) - 1}): repeats the "
                          f"first point (line {lines[0]}); the path is periodic -- after the "
                          "last via-point comes the first -- so list each point once "
                          "(delete the last row)")
    if closing > CLOSING_STEP_FACTOR * typical:
        raise ConfigError(f"{where} line {lines[-1]} (via-point {len(arr) - 1}): the path is "
                          f"not closed: the step back to the first point (line {lines[0]}) is "
                          f"{closing:.4g} {unit}, {closing / typical:.1f} times the median step "
                          f"{typical:.4g} {unit} (at most {CLOSING_STEP_FACTOR:g} times); the "
                          "path is periodic: end it where it can step back to its start")
    return PathFile(p, kind, tuple(header), arr, tuple(lines))


def task_via_points(path_file: Path | None, n: int, scale: float = 1.0, *,
                    degree: int = 3, r: int | None = None) -> FloatArray:
    """``(n, 4, 4)`` task-frame via-points: the Fig. 15 curve (``path_file`` None) or a
    task-frame path file, whose via-point count must be ``n``."""
    if path_file is None:
        return fig15_via_points(n, scale)
    pf = load_path_file(path_file, degree=degree, r=r, space=PathSpace.WORKSPACE)
    if pf.n != n:
        raise ConfigError(f"{path_file}: {pf.n} via-points, but n = {n} is asked; with a "
                          f"path file n comes from the file (set n = {pf.n} or leave it out)")
    return pf.task_T_marker(scale)
