"""Where a new robot's task, marker and camera go (``vision-rc cell init``).

The frames are those of docs/architecture.md §3: the robot is asked for
``base_T_camera @ camera_T_task @ task_T_marker[i] @ inv(flange_T_marker)``. The task
frame here is built like the checkout's: x horizontal, pointing away from the robot's
base axis toward the camera, z up, y = z x x (left to right in the image); the camera
sits on the task's x axis at ``camera_distance_m`` looking back along -x, so the path
(in the task yz plane, marker facing +x) is seen face on.

The search (:func:`place_cell`) samples joint configurations of the nominal model and
turns each into a candidate: the marker goes ``marker_offset_m`` out along the tool axis
(the last joint's axis, in the flange frame), the task origin where the marker is, the
task x axis the horizontal direction from the base axis to it, and the marker mounting
``flange_T_marker`` is whatever makes the marker face the camera in that
configuration. A candidate is kept only if the tool axis is within
``max_tool_tilt_deg`` of the marker normal (the wrist behind the marker, not in front
of it) and the whole path stays above the base plane. The best-conditioned ones are
solved along the whole path (IK as ``vision-rc run`` does it: from ``home``, the
posture pull toward ``home`` on a 7-joint arm, consecutive via-points at most half of
what the velocity limits allow in one knot span apart) and scored by the worst
via-point's conditioning and joint-limit margin; the first of them that the rc's own
streaming IK runs (:mod:`vision_rc.cellsetup.streaming`: dense, at the launch file's
``T`` and ``Ts``, from home through the warm-up, no joint faster than its limit, the
lead-in within the rc's share of the limits) and whose every via-point is also seen
(:func:`view_checks`: in the image, facing the camera, at a distance the tracker's
accuracy table covers, no link of the robot on the line of sight) is the placement. If
none is seen because the robot hides the marker (a flange link whose shape reaches past
its frame), the search runs again with the marker on a longer bracket
(``larger_marker_offsets_m``).

Measures: ``conditioning`` is the inverse condition number of the flange Jacobian with
its rotation rows scaled by ``length_scale_m`` (1 isotropic, 0 singular);
``limit_margin`` the smallest distance of a joint to one of its limits, in rad and as a
share of half the joint's range.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from vision_rc.cellsetup.occlusion import Occluder
from vision_rc.errors import ConfigError, UnreachableError
from vision_rc.kinematics import RobotModel, solve_path
from vision_rc.task.path import TASK_R_MARKER, base_targets, flange_targets
from vision_rc.transforms import invert
from vision_rc.vision.intrinsics import CameraIntrinsics

__all__ = [
    "Placement",
    "PlacementOptions",
    "ViaCheck",
    "camera_T_task_at",
    "conditioning",
    "limit_margins",
    "place_cell",
    "tool_axis",
    "view_checks",
]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class PlacementOptions:
    """What the search asks of a placement (defaults: the checkout's cell, calib/)."""

    #: camera to task origin along the optical axis; the demo's 1.25 m
    camera_distance_m: float = 1.25
    #: marker distances the tracker's accuracy table covers (benchmarks/RESULTS.md)
    distance_range_m: tuple[float, float] = (1.0, 1.5)
    #: largest angle between the marker normal and the line of sight to the camera: the
    #: tilts the tracker's accuracy table covers (0-45 deg, benchmarks/RESULTS.md)
    max_view_angle_deg: float = 45.0
    #: the marker's corners at least this far inside the image
    image_margin_px: float = 20.0
    #: the marker this far out along the tool axis (the checkout's bracket: 30 mm) ...
    marker_offset_m: float = 0.03
    #: ... or, when the robot hides it, on a longer bracket (tried in this order)
    larger_marker_offsets_m: tuple[float, ...] = (0.06, 0.10, 0.15)
    #: largest angle between the tool axis and the marker normal
    max_tool_tilt_deg: float = 50.0
    #: every via-point: every joint at least this far from its limits
    min_limit_margin_rad: float = 0.15
    #: every via-point: at least this inverse condition number (scaled Jacobian)
    min_conditioning: float = 0.05
    #: the rotation rows of the Jacobian are scaled by this length
    length_scale_m: float = 0.25
    #: the lowest via-point at least this high above the base plane (a floor-mounted arm)
    floor_clearance_m: float = 0.10
    #: the marker at least this far from the base's z axis (horizontally)
    min_radius_m: float = 0.30
    #: the smallest knot span the cell will run (launch's T); joint steps are checked at it
    T_s: float = 0.25
    #: the rc's control period and warm-up (the launch file init writes): the placement
    #: runs the rc's streaming IK (:mod:`vision_rc.cellsetup.streaming`) at these
    Ts_s: float = 0.001
    warm_up_s: float = 1.0
    #: configurations sampled, candidates solved along the whole path
    samples: int = 6000
    candidates: int = 80
    #: with a given home: the spread of the samples around it (rad)
    home_spread_rad: float = 0.35
    seed: int = 0


@dataclass(frozen=True)
class ViaCheck:
    """How one via-point looks from the camera and to the robot."""

    index: int
    q: FloatArray
    limit_margin_rad: float
    limit_margin_share: float
    conditioning: float
    in_image: bool
    corner_margin_px: float  #: smallest distance of a corner to the image border
    view_angle_deg: float  #: marker normal vs the line of sight to the camera
    distance_m: float
    side_px: float  #: mean side of the marker in the image
    occluded_by: str | None  #: the first link on a line of sight, None if clear

    def problems(self, options: PlacementOptions) -> list[str]:
        """What is wrong at this via-point (empty: usable)."""
        out: list[str] = []
        if self.limit_margin_rad < options.min_limit_margin_rad:
            out.append(f"a joint {self.limit_margin_rad:.3f} rad from its limit (need "
                       f">= {options.min_limit_margin_rad:g})")
        if self.conditioning < options.min_conditioning:
            out.append(f"near a singularity (conditioning {self.conditioning:.3f}, need "
                       f">= {options.min_conditioning:g})")
        if not self.in_image:
            out.append(f"marker not inside the image with {options.image_margin_px:g} px "
                       f"margin (corner margin {self.corner_margin_px:.0f} px)")
        if self.view_angle_deg > options.max_view_angle_deg:
            out.append(f"marker turned {self.view_angle_deg:.1f} deg from the camera (max "
                       f"{options.max_view_angle_deg:g})")
        lo, hi = options.distance_range_m
        if not lo <= self.distance_m <= hi:
            out.append(f"marker {self.distance_m:.3f} m from the camera (need {lo:g}..{hi:g})")
        if self.occluded_by is not None:
            out.append(f"link {self.occluded_by!r} between the camera and the marker")
        return out


@dataclass(frozen=True)
class Placement:
    """A placement found by :func:`place_cell`.

    ``base_T_camera`` is the designed camera pose, the belief the robot is asked through
    (``base_T_task = base_T_camera @ camera_T_task``); ``true_base_T_camera`` the camera
    that looks (the simulator's), which the view checks used.
    """

    base_T_task: FloatArray
    camera_T_task: FloatArray
    base_T_camera: FloatArray
    true_base_T_camera: FloatArray
    flange_T_marker: FloatArray
    home: FloatArray
    q_path: FloatArray  #: (n, nq) IK solutions of the via-points from ``home``
    vias: tuple[ViaCheck, ...]
    tool_tilt_deg: float  #: angle between the tool axis and the marker normal
    score: float
    tried: int  #: candidates solved along the whole path
    notes: tuple[str, ...] = field(default_factory=tuple)

    @property
    def worst_conditioning(self) -> float:
        return min(v.conditioning for v in self.vias)

    @property
    def worst_limit_margin_rad(self) -> float:
        return min(v.limit_margin_rad for v in self.vias)


def tool_axis(robot: RobotModel, q: FloatArray | None = None) -> FloatArray:
    """The last joint's axis in the flange frame (unit; the tool axis of most arms)."""
    qq = np.zeros(robot.nq) if q is None else q
    qq = np.clip(qq, robot.limits.lower, robot.limits.upper)
    w = robot.jacobian(qq)[3:, -1]
    axis: FloatArray = w / np.linalg.norm(w)
    return axis


def conditioning(J: FloatArray, length_scale_m: float) -> float:
    """Inverse condition number of ``J`` with its rotation rows scaled (0 = singular)."""
    Js = J.copy()
    Js[3:] *= length_scale_m
    s = np.linalg.svd(Js, compute_uv=False)
    return float(s[-1] / s[0]) if s[0] > 0 else 0.0


def limit_margins(robot: RobotModel, q: FloatArray) -> tuple[float, float]:
    """Smallest distance to a joint limit: (rad, share of half the joint's range)."""
    lo, hi = robot.limits.lower, robot.limits.upper
    d = np.minimum(q - lo, hi - q)
    return float(d.min()), float((d / (0.5 * (hi - lo))).min())


def camera_T_task_at(distance_m: float) -> FloatArray:
    """The task frame seen by a camera ``distance_m`` in front of it along task +x.

    The checkout's ``calib/camera_T_task.yaml``: task x toward the camera (camera -z),
    task y left to right in the image (camera +x), task z up (camera -y).
    """
    T = np.eye(4)
    T[:3, :3] = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, -1.0], [-1.0, 0.0, 0.0]])
    T[2, 3] = distance_m
    return T


def _task_frame(position: FloatArray) -> FloatArray | None:
    radial = np.array([position[0], position[1], 0.0])
    r = float(np.linalg.norm(radial))
    if r < 1e-9:
        return None
    x = radial / r
    z = np.array([0.0, 0.0, 1.0])
    T = np.eye(4)
    T[:3, :3] = np.column_stack([x, np.cross(z, x), z])
    T[:3, 3] = position
    return T


def _sample_configs(robot: RobotModel, home: FloatArray | None, options: PlacementOptions,
                    rng: np.random.Generator) -> FloatArray:
    lo, hi = robot.limits.lower, robot.limits.upper
    # joints of more than a turn: one turn is enough to reach every pose
    lo_s, hi_s = np.maximum(lo, -math.pi), np.minimum(hi, math.pi)
    if home is None:
        return lo_s + (hi_s - lo_s) * rng.random((options.samples, robot.nq))
    spread = options.home_spread_rad * rng.standard_normal((options.samples - 1, robot.nq))
    return np.vstack([home[None, :], np.clip(home + spread, lo, hi)])


@dataclass(frozen=True)
class _Candidate:
    q: FloatArray
    base_T_task: FloatArray
    flange_T_marker: FloatArray
    tilt_deg: float
    quick: float


def _base_yaw_sign(robot: RobotModel) -> float:
    """+1 / -1 if the first joint turns everything about the base z axis (through the
    origin) in the positive / negative sense, 0 if it does not."""
    import pinocchio as pin

    q = np.clip(np.zeros(robot.nq), robot.limits.lower, robot.limits.upper)
    J = pin.computeFrameJacobian(robot.model, robot.data, q, robot.flange_frame, pin.WORLD)
    v0, w = J[:3, 0], J[3:, 0]
    if np.linalg.norm(v0) < 1e-9 and abs(abs(w[2]) - 1.0) < 1e-9:
        return float(np.sign(w[2]))
    return 0.0


def _score(conditioning: float, margin_share: float) -> float:
    """The worse of the two, each against what counts as comfortable."""
    return min(conditioning / _GOOD_CONDITIONING, margin_share / _GOOD_MARGIN_SHARE)


#: a via-point with this conditioning and this share of every joint's half range left is
#: comfortable; the score is the worst via-point's worse ratio to these (1: comfortable)
_GOOD_CONDITIONING = 0.15
_GOOD_MARGIN_SHARE = 0.3


def _candidate(robot: RobotModel, q: FloatArray, a_f: FloatArray, z_min_task: float,
               options: PlacementOptions, yaw_sign: float) -> _Candidate | None:
    F = robot.fk(q)
    t = F[:3, :3] @ a_f
    p_m = F[:3, 3] + options.marker_offset_m * t
    if yaw_sign != 0.0:
        # turn the first joint so the task lies in front of the robot (base +x)
        q_front = q.copy()
        q_front[0] -= yaw_sign * math.atan2(p_m[1], p_m[0])
        lo, hi = robot.limits.lower[0], robot.limits.upper[0]
        if lo + options.min_limit_margin_rad <= q_front[0] <= hi - options.min_limit_margin_rad:
            q = q_front
            F = robot.fk(q)
            t = F[:3, :3] @ a_f
            p_m = F[:3, 3] + options.marker_offset_m * t
    base_T_task = _task_frame(p_m)
    if base_T_task is None or float(np.hypot(p_m[0], p_m[1])) < options.min_radius_m:
        return None
    if p_m[2] + z_min_task < options.floor_clearance_m:
        return None
    normal = base_T_task[:3, 0]
    tilt = math.degrees(math.acos(float(np.clip(t @ normal, -1.0, 1.0))))
    if tilt > options.max_tool_tilt_deg:
        return None
    base_R_marker = base_T_task[:3, :3] @ TASK_R_MARKER
    flange_T_marker = np.eye(4)
    flange_T_marker[:3, :3] = F[:3, :3].T @ base_R_marker
    flange_T_marker[:3, 3] = options.marker_offset_m * a_f
    margin_rad, margin_share = limit_margins(robot, q)
    if margin_rad < options.min_limit_margin_rad:
        return None
    cond = conditioning(robot.jacobian(q), options.length_scale_m)
    if cond < options.min_conditioning:
        return None
    return _Candidate(q, base_T_task, flange_T_marker, tilt, _score(cond, margin_share))


def _path_score(robot: RobotModel, q_path: FloatArray, options: PlacementOptions
                ) -> tuple[float, float, float, FloatArray, FloatArray]:
    margins = np.array([limit_margins(robot, q) for q in q_path])
    conds = np.array([conditioning(robot.jacobian(q), options.length_scale_m) for q in q_path])
    score = _score(float(conds.min()), float(margins[:, 1].min()))
    return score, float(margins[:, 0].min()), float(conds.min()), margins, conds


def _streams(robot: RobotModel, base_T_marker: FloatArray, flange_T_marker: FloatArray,
             home: FloatArray, opts: PlacementOptions) -> bool:
    """Does the rc's streaming IK run the path at ``opts.T_s`` from ``home`` (dense, from
    the warm-up on), with the lead-in within the rc's share of the velocity limits?"""
    from vision_rc.cellsetup.streaming import lead_in_speed, rc_flange_stream, stream_path
    from vision_rc.services.rc.stream import LEAD_IN_SPEED

    N = max(1, round(opts.T_s / opts.Ts_s))
    warm = math.ceil(opts.warm_up_s / opts.T_s - 1e-9)
    flange, via = rc_flange_stream(base_T_marker, flange_T_marker, 3, N, warm)
    result = stream_path(robot, flange, via, home, opts.Ts_s)
    if not result.ok:
        return False
    lead = max(1, math.ceil(_LEAD_IN_S / opts.T_s - 1e-9))
    return lead_in_speed(robot, home, result.q, lead, N, opts.Ts_s) <= LEAD_IN_SPEED


#: the lead-in the launch file init writes (``[scenario] lead_in_s``)
_LEAD_IN_S = 2.0


def view_checks(robot: RobotModel, q_path: FloatArray, base_T_marker: FloatArray,
                base_T_camera: FloatArray, intrinsics: CameraIntrinsics, marker_side_m: float,
                options: PlacementOptions, *, occlusion: bool = True,
                occluder: Occluder | None = None) -> tuple[ViaCheck, ...]:
    """Per via-point: joint margins, conditioning and how the camera sees the marker.

    ``base_T_marker`` are where the marker is at each via-point, ``base_T_camera`` the
    camera that looks (the true one in the simulator). ``occlusion`` casts rays from the
    camera to the marker's centre and corners through the robot's visual shapes (what
    the camera renders) at each ``q_path`` row (PyBullet; the URDF's meshes must load).
    """
    camera_T_base = invert(base_T_camera)
    h = marker_side_m / 2
    corners = np.array([[-h, h, 0, 1], [h, h, 0, 1], [h, -h, 0, 1], [-h, -h, 0, 1],
                        [0, 0, 0, 1]], dtype=float)
    blocked: list[str | None] = [None] * len(q_path)
    if occlusion:
        own = occluder is None
        rays = Occluder(robot) if occluder is None else occluder
        try:
            blocked = rays.blocked(q_path, base_T_marker, base_T_camera, corners)
        finally:
            if own:
                rays.close()
    out = []
    for i, q in enumerate(q_path):
        camera_T_marker = camera_T_base @ base_T_marker[i]
        pts = (camera_T_marker @ corners.T).T[:, :3]
        front = bool(np.all(pts[:, 2] > 0.05))
        uv = intrinsics.project(pts[:4]) if front else np.full((4, 2), np.nan)
        margin = float(np.min(np.concatenate([uv[:, 0], intrinsics.width - 1 - uv[:, 0],
                                              uv[:, 1], intrinsics.height - 1 - uv[:, 1]])))
        if not np.isfinite(margin):
            margin = -math.inf
        t = camera_T_marker[:3, 3]
        dist = float(np.linalg.norm(t))
        to_camera = -t / dist
        angle = math.degrees(math.acos(float(np.clip(camera_T_marker[:3, 2] @ to_camera,
                                                     -1.0, 1.0))))
        side = float(np.mean(np.linalg.norm(np.roll(uv, -1, axis=0) - uv, axis=1))) \
            if front else 0.0
        margin_rad, margin_share = limit_margins(robot, q)
        out.append(ViaCheck(
            index=i, q=q, limit_margin_rad=margin_rad, limit_margin_share=margin_share,
            conditioning=conditioning(robot.jacobian(q), options.length_scale_m),
            in_image=front and margin >= options.image_margin_px, corner_margin_px=margin,
            view_angle_deg=angle, distance_m=dist, side_px=side, occluded_by=blocked[i]))
    return tuple(out)


def place_cell(robot: RobotModel, task_T_marker: FloatArray, intrinsics: CameraIntrinsics,
               marker_side_m: float, home: FloatArray | None = None,
               options: PlacementOptions | None = None,
               camera_error: FloatArray | None = None) -> Placement:
    """Find a task, marker and camera placement for ``robot`` (see the module doc).

    ``home`` (given): IK seeds from it and the task is searched near where it puts the
    flange; otherwise the best centre configuration becomes the home. ``camera_error``
    is ``inv(true) @ believed`` of the camera (default: none): the robot is asked for
    the via-points through the belief, the marker is seen by the true camera. Raises
    :class:`ConfigError` naming the most common reason when no candidate works.
    """
    error_inv = np.eye(4) if camera_error is None else invert(camera_error)
    opts = options or PlacementOptions()
    vias = np.asarray(task_T_marker, dtype=float)
    if vias.ndim != 3 or vias.shape[1:] != (4, 4):
        raise ConfigError(f"task_T_marker must have shape (n, 4, 4), got {vias.shape}")
    if home is not None:
        home = np.asarray(home, dtype=float)
        if home.shape != (robot.nq,):
            raise ConfigError(f"home has {home.size} joint angles, but {robot.urdf.name} has "
                              f"{robot.nq} arm joints ({', '.join(robot.joint_names)}); give "
                              f"{robot.nq}")
        home = robot.check_q(home, "home")
        if not robot.within_limits(home):
            raise ConfigError(f"home {home.tolist()} is outside the joint limits "
                              f"[{robot.limits.lower.tolist()}, {robot.limits.upper.tolist()}]")
    reasons: dict[str, int] = {}
    tried = 0
    occluder = Occluder(robot)
    try:
        for offset in (opts.marker_offset_m, *[o for o in opts.larger_marker_offsets_m
                                               if o > opts.marker_offset_m]):
            attempt = dataclasses.replace(opts, marker_offset_m=offset)
            found = _search(robot, vias, intrinsics, marker_side_m, home, attempt, error_inv,
                            occluder, reasons)
            if isinstance(found, Placement):
                return dataclasses.replace(found, tried=tried + found.tried)
            tried += found
            if not any("between the camera and the marker" in k for k in reasons):
                break  # a longer bracket helps only a marker hidden by the robot
    finally:
        occluder.close()
    summary = "; ".join(f"{k} ({v})" for k, v in sorted(reasons.items(), key=lambda kv: -kv[1]))
    raise ConfigError(f"{Path(robot.urdf).name}: no placement among {tried} candidates "
                      f"solved along the path: {summary or 'none to try'}"
                      + ("; try another --home or none" if home is not None else ""))


def _search(robot: RobotModel, vias: FloatArray, intrinsics: CameraIntrinsics,
            marker_side_m: float, home: FloatArray | None, opts: PlacementOptions,
            error_inv: FloatArray, occluder: Occluder, reasons: dict[str, int]
            ) -> Placement | int:
    """One search at ``opts.marker_offset_m``: the placement, or how many candidates
    were solved (``reasons`` counts why each failed)."""
    rng = np.random.default_rng(opts.seed)
    a_f = tool_axis(robot, home)
    z_min = float(vias[:, 2, 3].min())
    camera_T_task = camera_T_task_at(opts.camera_distance_m)
    task_T_camera = invert(camera_T_task)
    candidates = []
    yaw_sign = _base_yaw_sign(robot) if home is None else 0.0
    for q in _sample_configs(robot, home, opts, rng):
        c = _candidate(robot, q, a_f, z_min, opts, yaw_sign)
        if c is not None:
            candidates.append(c)
    if not candidates:
        raise ConfigError(
            f"{robot.urdf.name}: none of {opts.samples} sampled configurations holds the "
            f"marker {opts.min_radius_m:g} m or more from the base axis, the path above the "
            f"base plane, the tool axis within {opts.max_tool_tilt_deg:g} deg of the camera "
            f"direction, every joint {opts.min_limit_margin_rad:g} rad from its limits and "
            f"conditioning >= {opts.min_conditioning:g}"
            + ("; try another --home" if home is not None else ""))
    candidates.sort(key=lambda c: -c.quick)
    step = 0.5 * robot.limits.velocity * opts.T_s
    ranked: list[tuple[float, _Candidate, FloatArray, FloatArray]] = []
    tried = 0
    for c in candidates[:opts.candidates]:
        tried += 1
        seed = c.q if home is None else home
        base_T_camera = c.base_T_task @ task_T_camera
        targets = flange_targets(base_targets(vias, base_T_camera, camera_T_task),
                                 c.flange_T_marker)
        try:
            q_path = solve_path(robot, targets, seed, posture=seed, max_joint_step_rad=step)
        except UnreachableError:
            reasons["IK did not reach every via-point"] = reasons.get(
                "IK did not reach every via-point", 0) + 1
            continue
        score, margin, cond, _, _ = _path_score(robot, q_path, opts)
        if margin < opts.min_limit_margin_rad:
            reasons["a joint near its limit"] = reasons.get("a joint near its limit", 0) + 1
            continue
        if cond < opts.min_conditioning:
            reasons["near a singularity"] = reasons.get("near a singularity", 0) + 1
            continue
        ranked.append((score, c, q_path, base_T_camera))
    ranked.sort(key=lambda r: -r[0])
    for score, c, q_path, base_T_camera in ranked:
        base_T_marker = base_targets(vias, base_T_camera, camera_T_task)
        checks = view_checks(robot, q_path, base_T_marker, base_T_camera @ error_inv,
                             intrinsics, marker_side_m, opts, occluder=occluder)
        bad = [p for v in checks for p in v.problems(opts)]
        if bad:
            reasons[f"not seen: {bad[0]}"] = reasons.get(f"not seen: {bad[0]}", 0) + 1
            continue
        seed = c.q if home is None else home
        if not _streams(robot, base_T_marker, c.flange_T_marker, seed, opts):
            reasons["the rc's streaming IK flips on the path"] = reasons.get(
                "the rc's streaming IK flips on the path", 0) + 1
            continue
        return Placement(base_T_task=c.base_T_task, camera_T_task=camera_T_task,
                         base_T_camera=base_T_camera,
                         true_base_T_camera=base_T_camera @ error_inv,
                         flange_T_marker=c.flange_T_marker,
                         home=seed.copy(), q_path=q_path, vias=checks,
                         tool_tilt_deg=c.tilt_deg, score=score, tried=tried)
    return tried
