"""``vision-rc cell check``: is every via-point of a cell usable, and if not, what to change.

:func:`check_cell_usable` takes a cell whose files load (:func:`vision_rc.apps.preflight.
check_cell` checks that first) and asks, per via-point of its path (``[scenario] path``):

* **reach** -- does IK on the nominal model reach the flange pose that puts the marker
  there (``base_T_camera(nominal) @ camera_T_task @ via @ inv(flange_T_marker)``, solved
  in path order from home), and how far is every joint from its limits;
* **manipulability** -- Yoshikawa's ``sqrt(det(J J^T))`` of the flange Jacobian
  (pinocchio), and the inverse condition number of ``J`` with its rotation rows scaled
  by :attr:`PlacementOptions.length_scale_m` (0 = singular; the verdict uses this one);
* **speed** -- the joint speeds and accelerations the path needs at this knot span
  ``T``: the periodic B-spline the generator produces
  (:func:`~vision_rc.core.bspline.sample_periodic` on the control points through the
  joint via-points, :func:`~vision_rc.core.bspline.periodic_control_points`), sampled at
  ``Ts`` over the span that starts at the via-point, against the URDF velocity limits and
  the acceleration limits the rc enforces (``[rc] joint_acceleration_limit`` of a launch
  file, else the URDF effort over the joint's own inertia at home, pinocchio CRBA);
* **stream** (a workspace path) -- the rc's own IK along the densely sampled path
  (:mod:`vision_rc.cellsetup.streaming`): the first warm-up sample solved from home, then
  :class:`~vision_rc.kinematics.StreamingIK` at ``Ts`` through the warm-up and one whole
  cycle, and the quintic lead-in from home to it; a sample that would need a joint
  faster than its limit (a configuration flip, a singularity, a null-space drift) fails
  the via-point whose knot span holds it, as the rc would fault there;
* **view** -- what the nominal camera sees there (``calib`` intrinsics, marker side):
  the marker's corners in the image with :attr:`PlacementOptions.image_margin_px`, the
  angle between the marker normal and the line of sight, the distance (the tracker's
  accuracy table covers :attr:`PlacementOptions.distance_range_m`) and the pixels per
  marker side.

A via-point is usable when it passes all four. Every failure comes with what to change:
move the task (by how much, in which direction, in the base and the camera frame), a
longer ``T`` (the factor by which the speeds exceed their limits), a different home, or
a camera that faces the marker. A joint-space path (header ``q1,...,qN``) is checked the
same way from its rows (reach = inside the joint limits; the camera looks at
``fk(q) @ flange_T_marker``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from vision_rc.cellsetup.fixes import fixes, ranges
from vision_rc.cellsetup.placement import (
    PlacementOptions,
    ViaCheck,
    conditioning,
    limit_margins,
    view_checks,
)
from vision_rc.config.calib import load_transform
from vision_rc.config.cell import CellConfig
from vision_rc.errors import UnreachableError
from vision_rc.kinematics import RobotModel, solve_path
from vision_rc.task.path import (
    PathFile,
    PathSpace,
    base_targets,
    flange_targets,
    load_path_file,
)

__all__ = ["CellCheck", "ViaVerdict", "check_cell_usable", "manipulability"]

FloatArray = NDArray[np.float64]

#: the checks' thresholds: those of ``vision-rc cell init``'s placement, except the
#: conditioning: init places a task at >= 0.05 (comfortable); a via-point below 0.01 is
#: refused here (so close to a singularity that IK steps and joint speeds blow up; the
#: checkout's own cell runs at 0.03)
DEFAULT_OPTIONS = PlacementOptions(min_conditioning=0.01)


def manipulability(J: FloatArray) -> float:
    """Yoshikawa's manipulability ``sqrt(det(J J^T))`` (0 at a singularity)."""
    return float(math.sqrt(max(0.0, float(np.linalg.det(J @ J.T)))))


@dataclass(frozen=True)
class ViaVerdict:
    """What :func:`check_cell_usable` found at one via-point."""

    index: int
    reached: bool
    #: joint angles (rad); None where IK did not reach the pose
    q: FloatArray | None
    #: smallest distance of a joint to its limits (rad), nan when not reached
    limit_margin_rad: float
    manipulability: float
    conditioning: float
    #: largest |joint speed| / limit and |acceleration| / limit over the span from here
    speed_factor: float
    acceleration_factor: float
    in_image: bool
    corner_margin_px: float
    view_angle_deg: float
    distance_m: float
    side_px: float
    problems: tuple[str, ...] = ()

    @property
    def usable(self) -> bool:
        return not self.problems

    def to_json(self) -> dict[str, Any]:
        def num(x: float) -> float | None:
            return float(x) if math.isfinite(x) else None

        return {
            "index": self.index, "usable": self.usable, "reached": self.reached,
            "q": None if self.q is None else [float(v) for v in self.q],
            "limit_margin_rad": num(self.limit_margin_rad),
            "manipulability": num(self.manipulability), "conditioning": num(self.conditioning),
            "speed_factor": num(self.speed_factor),
            "acceleration_factor": num(self.acceleration_factor),
            "camera": {"in_image": self.in_image, "corner_margin_px": num(self.corner_margin_px),
                       "view_angle_deg": num(self.view_angle_deg),
                       "distance_m": num(self.distance_m), "side_px": num(self.side_px)},
            "problems": list(self.problems),
        }


@dataclass(frozen=True)
class CellCheck:
    """The verdict on a cell: one :class:`ViaVerdict` per via-point and what to change."""

    cell: Path
    space: PathSpace
    n: int
    T: float
    vias: tuple[ViaVerdict, ...]
    #: over the whole path: the largest speed and acceleration factors (1 = at the limit)
    speed_factor: float
    acceleration_factor: float
    #: one line per kind of failure: what is wrong, and what to change
    fixes: tuple[str, ...] = field(default=())

    @property
    def usable(self) -> bool:
        return all(v.usable for v in self.vias)

    def to_json(self) -> dict[str, Any]:
        return {"cell": str(self.cell), "space": str(self.space), "n": self.n, "T": self.T,
                "usable": self.usable,
                "speed_factor": _finite(self.speed_factor),
                "acceleration_factor": _finite(self.acceleration_factor),
                "fixes": list(self.fixes), "vias": [v.to_json() for v in self.vias]}

    def text(self, failures_only: bool = False) -> str:
        """The human-readable report: a table of the via-points (``failures_only``: of
        those that fail), the verdict, the fixes."""
        lines = [f"{self.cell}: {self.n} via-points ({self.space}), T = {self.T:g} s",
                 f"{'via':>4} {'reach':>5} {'margin':>7} {'manip':>7} {'cond':>6} "
                 f"{'speed':>6} {'accel':>6} {'view':>6} {'dist':>6} {'px':>5} {'edge':>5}"
                 "  verdict",
                 f"{'':>4} {'':>5} {'rad':>7} {'':>7} {'':>6} {'x lim':>6} {'x lim':>6} "
                 f"{'deg':>6} {'m':>6} {'side':>5} {'px':>5}"]
        for v in self.vias:
            if failures_only and v.usable:
                continue
            lines.append(
                f"{v.index:>4} {'yes' if v.reached else 'NO':>5} {v.limit_margin_rad:7.3f} "
                f"{v.manipulability:7.4f} {v.conditioning:6.3f} {v.speed_factor:6.2f} "
                f"{v.acceleration_factor:6.2f} {v.view_angle_deg:6.1f} {v.distance_m:6.3f} "
                f"{v.side_px:5.0f} {v.corner_margin_px:5.0f}  "
                + ("ok" if v.usable else "; ".join(v.problems)))
        bad = [v.index for v in self.vias if not v.usable]
        if not bad:
            lines.append(f"usable: every via-point is reached, fast enough and seen (speeds "
                         f"up to {self.speed_factor:.2f}x, accelerations up to "
                         f"{self.acceleration_factor:.2f}x their limits)")
        else:
            lines.append(f"NOT usable: {len(bad)} of {self.n} via-points fail "
                         f"({ranges(bad)}). What to change:")
            lines += [f"  - {fix}" for fix in self.fixes]
        return "\n".join(lines)


def _finite(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def _acceleration_limits(robot: RobotModel, home: FloatArray,
                         given: tuple[float, ...] | None) -> tuple[FloatArray, str]:
    """The rc's acceleration limits (services.rc.limits.SetpointLimits does the same)."""
    if given is not None:
        acc = np.asarray(given, dtype=float)
        return (np.full(robot.nq, float(acc[0])) if acc.size == 1 else acc), "launch file"
    import pinocchio as pin

    M = pin.crba(robot.model, robot.model.createData(), np.asarray(home, dtype=float))
    return robot.limits.effort / np.diag(M), "URDF effort / own inertia at home"


def _solve_each(robot: RobotModel, targets: FloatArray, home: FloatArray
                ) -> tuple[list[FloatArray | None], list[str]]:
    """IK of each target in path order (seeded by the last solution); failures noted."""
    qs: list[FloatArray | None] = []
    why: list[str] = []
    seed = home
    for i, T in enumerate(targets):
        try:
            q = solve_path(robot, T[None], seed, posture=home)[0]
        except UnreachableError as exc:
            try:  # a seed far along the path can mislead: once more from home
                q = solve_path(robot, T[None], home, posture=home)[0]
            except UnreachableError:
                qs.append(None)
                why.append(str(exc).replace("pose 0 of 1: ", ""))
                continue
        qs.append(q)
        why.append("")
        seed = q if i else seed
    return qs, why


def _span_factors(q_vias: FloatArray, degree: int, N: int, Ts: float, velocity: FloatArray,
                  acceleration: FloatArray) -> tuple[FloatArray, FloatArray, int, int]:
    """Per span (from via-point i): largest speed and acceleration over their limits, and
    which joints need it most (of the whole path)."""
    from vision_rc.core.bspline import periodic_control_points, sample_periodic

    q = sample_periodic(periodic_control_points(q_vias, degree), degree, N)
    v = (np.roll(q, -1, axis=0) - q) / Ts
    a = (np.roll(v, -1, axis=0) - v) / Ts
    rv = np.abs(v) / velocity
    ra = np.abs(a) / acceleration
    n = len(q_vias)
    span_v = rv.reshape(n, N, -1).max(axis=(1, 2))
    span_a = ra.reshape(n, N, -1).max(axis=(1, 2))
    return span_v, span_a, int(np.argmax(rv.max(axis=0))), int(np.argmax(ra.max(axis=0)))


def _path_poses(cfg: CellConfig, robot: RobotModel, path: PathFile | None, home: FloatArray,
                base_T_camera: FloatArray, camera_T_task: FloatArray,
                flange_T_marker: FloatArray, scale: float
                ) -> tuple[list[FloatArray | None], list[str], FloatArray, FloatArray | None]:
    """Per via-point: the joint configuration (None: not reached), why not, the marker
    pose in the base frame, and the flange targets (None for a joint-space path)."""
    lo, hi = robot.limits.lower, robot.limits.upper
    if path is not None and path.space is PathSpace.JOINT:
        rows = path.rows
        if rows.shape[1] != robot.nq:
            raise UnreachableError(f"{path.path}: {rows.shape[1]} joint columns, but "
                                   f"{robot.urdf.name} has {robot.nq} joints; give "
                                   f"q1..q{robot.nq}")
        qs: list[FloatArray | None] = []
        why: list[str] = []
        for i, q in enumerate(rows):
            out = np.flatnonzero((q < lo) | (q > hi))
            qs.append(None if out.size else q)
            why.append("" if not out.size else
                       f"q{int(out[0]) + 1} = {q[out[0]]:g} rad outside "
                       f"[{lo[out[0]]:g}, {hi[out[0]]:g}] (line {path.lines[i]})")
        base_T_marker = np.array([robot.fk(np.clip(q, lo, hi)) @ flange_T_marker
                                  for q in rows])
        return qs, why, base_T_marker, None
    from vision_rc.task.path import task_via_points

    vias = task_via_points(cfg.path_file, cfg.n, scale, degree=cfg.degree)
    base_T_marker = base_targets(vias, base_T_camera, camera_T_task)
    targets = flange_targets(base_T_marker, flange_T_marker)
    qs, why = _solve_each(robot, targets, home)
    return qs, why, base_T_marker, targets


def _problems(robot: RobotModel, q: FloatArray | None, why: str, speed: float, acc: float,
              view: ViaCheck, opts: PlacementOptions) -> tuple[list[str], float, float, float]:
    """What makes one via-point unusable, and its (limit margin, manipulability,
    conditioning)."""
    problems: list[str] = []
    margin = manip = cond = math.nan
    if q is None:
        problems.append(f"not reached: {why}")
    else:
        margin = limit_margins(robot, q)[0]
        J = robot.jacobian(q)
        manip, cond = manipulability(J), conditioning(J, opts.length_scale_m)
        if margin < opts.min_limit_margin_rad:
            problems.append(f"a joint {margin:.3f} rad from its limit (need >= "
                            f"{opts.min_limit_margin_rad:g})")
        if cond < opts.min_conditioning:
            problems.append(f"near a singularity (conditioning {cond:.3f}, need >= "
                            f"{opts.min_conditioning:g}; manipulability {manip:.4f})")
    if speed > 1.0:
        problems.append(f"joint speed {speed:.2f}x its limit")
    if acc > 1.0:
        problems.append(f"joint acceleration {acc:.2f}x its limit")
    if not view.in_image:
        problems.append("marker not in the image" if view.corner_margin_px == -math.inf
                        or view.corner_margin_px < 0 else
                        f"marker {view.corner_margin_px:.0f} px from the image edge "
                        f"(need >= {opts.image_margin_px:g})")
    if view.view_angle_deg > opts.max_view_angle_deg:
        problems.append(f"marker turned {view.view_angle_deg:.0f} deg from the camera "
                        f"(max {opts.max_view_angle_deg:g})")
    dlo, dhi = opts.distance_range_m
    if not dlo <= view.distance_m <= dhi:
        problems.append(f"marker {view.distance_m:.2f} m from the camera (need "
                        f"{dlo:g}..{dhi:g})")
    return problems, margin, manip, cond


def check_cell_usable(cfg: CellConfig, *, options: PlacementOptions | None = None,
                      acceleration_limit: tuple[float, ...] | None = None,
                      scale: float = 1.0, lead_in_s: float = 2.0,
                      warm_up_s: float = 1.0) -> CellCheck:
    """Check every via-point of ``cfg``'s path (see the module doc).

    ``acceleration_limit`` is a launch file's ``[rc] joint_acceleration_limit`` (None:
    the URDF's, as the rc takes it); ``scale`` its ``[scenario] scale``; ``lead_in_s`` and
    ``warm_up_s`` its ``[scenario]`` ones (defaults: a launch file's).
    """
    from vision_rc.vision.intrinsics import load_camera
    from vision_rc.vision.markers import MarkerSpec

    opts = options or DEFAULT_OPTIONS
    robot = RobotModel(cfg.urdf, cfg.flange_link)
    home = np.asarray(cfg.home, dtype=float) if cfg.home is not None else np.zeros(robot.nq)
    base_T_camera = load_transform(cfg.base_T_camera, "base", "camera")
    camera_T_task = load_transform(cfg.camera_T_task, "camera", "task")
    flange_T_marker = load_transform(cfg.flange_T_marker, "flange", "marker")
    camera = load_camera(cfg.camera_info)
    side = MarkerSpec.from_yaml(cfg.marker).side_m
    path = None if cfg.path_file is None else load_path_file(cfg.path_file, degree=cfg.degree)
    space = PathSpace.WORKSPACE if path is None else path.space
    n = cfg.n
    qs, why, base_T_marker, targets = _path_poses(cfg, robot, path, home, base_T_camera,
                                                  camera_T_task, flange_T_marker, scale)
    q_used = np.array([home if q is None else q for q in qs])
    views = view_checks(robot, q_used, base_T_marker, base_T_camera, camera, side, opts,
                        occlusion=False)
    acc_lim, acc_source = _acceleration_limits(robot, home, acceleration_limit)
    reached = [q is not None for q in qs]
    if all(reached):
        span_v, span_a, jv, ja = _span_factors(q_used, cfg.degree, cfg.N, cfg.Ts,
                                               robot.limits.velocity, acc_lim)
    else:
        span_v = span_a = np.full(n, math.nan)
        jv = ja = 0
    stream_problems: dict[int, list[str]] = {}
    stream_fixes: list[str] = []
    if targets is not None and all(reached):
        stream_problems, stream_fixes = _stream_check(cfg, robot, home, base_T_marker,
                                                      flange_T_marker, lead_in_s, warm_up_s)
    verdicts: list[ViaVerdict] = []
    for i in range(n):
        q, view = qs[i], views[i]
        problems, margin, manip, cond = _problems(robot, q, why[i], float(span_v[i]),
                                                  float(span_a[i]), view, opts)
        problems += stream_problems.get(i, [])
        verdicts.append(ViaVerdict(
            index=i, reached=q is not None, q=q, limit_margin_rad=margin, manipulability=manip,
            conditioning=cond, speed_factor=float(span_v[i]),
            acceleration_factor=float(span_a[i]), in_image=view.in_image,
            corner_margin_px=view.corner_margin_px, view_angle_deg=view.view_angle_deg,
            distance_m=view.distance_m, side_px=view.side_px, problems=tuple(problems)))
    what_to_change = fixes(cfg, robot, verdicts, targets, home, base_T_camera, span_v,
                           span_a, (jv, ja), acc_source, space, opts) + stream_fixes
    return CellCheck(cfg.path, space, n, cfg.T, tuple(verdicts),
                     float(np.max(span_v)) if all(reached) else math.nan,
                     float(np.max(span_a)) if all(reached) else math.nan, tuple(what_to_change))


def _stream_check(cfg: CellConfig, robot: RobotModel, home: FloatArray,
                  base_T_marker: FloatArray, flange_T_marker: FloatArray, lead_in_s: float,
                  warm_up_s: float) -> tuple[dict[int, list[str]], list[str]]:
    """The rc's streaming IK and lead-in on the nominal path: problems per via-point and
    the fixes (none when the rc would run it)."""
    from vision_rc.cellsetup.streaming import lead_in_speed, rc_flange_stream, stream_path
    from vision_rc.services.rc.stream import LEAD_IN_SPEED

    lead = max(1, math.ceil(lead_in_s / cfg.T - 1e-9))
    warm = min(cfg.n, math.ceil(warm_up_s / cfg.T - 1e-9))
    flange, via = rc_flange_stream(base_T_marker, flange_T_marker, cfg.degree, cfg.N, warm)
    result = stream_path(robot, flange, via, home, cfg.Ts)
    if result.failure is not None:
        f = result.failure
        return ({f.via: [f"the rc's streaming IK fails in the span from here (sample {f.sample}"
                         f" of the warm-up and cycle at Ts = {cfg.Ts:g} s): {f.reason}"]},
                [f"the rc's streaming IK (T = {cfg.T:g} s, Ts = {cfg.Ts:g} s, from home through "
                 f"the warm-up) fails at via-point {f.via}: {f.reason}; give a home ([robot] "
                 "home) in the configuration the path should run in, move the task away from "
                 "the singular pose, or run `vision-rc cell init` again (its placement runs "
                 "this same IK)"])
    factor = lead_in_speed(robot, home, result.q, lead, cfg.N, cfg.Ts)
    if factor > LEAD_IN_SPEED:
        need = factor / LEAD_IN_SPEED * lead * cfg.T
        return ({0: [f"the lead-in from home needs {factor:.2f}x the velocity limit (the rc "
                     f"allows {LEAD_IN_SPEED:g})"]},
                [f"the lead-in of {lead * cfg.T:g} s from home to the path is too short "
                 f"({factor:.2f}x the velocity limits, the rc allows {LEAD_IN_SPEED:g}): "
                 f"raise [scenario] lead_in_s to about {need:.2f} s or give a home ([robot] "
                 "home) nearer the path's start"])
    return {}, []


