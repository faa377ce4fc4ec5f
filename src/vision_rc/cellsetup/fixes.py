"""What ``vision-rc cell check`` tells a user to change: one line per kind of failure.

Each fix says by how much: move the task (how far, which direction, in the base and the
camera frame), a longer ``T`` (the factor by which the path's joint speeds and
accelerations exceed the limits), a different home, the camera in front of the marker.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from vision_rc.cellsetup.placement import (
    PlacementOptions,
)
from vision_rc.config.cell import CellConfig
from vision_rc.errors import UnreachableError
from vision_rc.kinematics import RobotModel, solve_path
from vision_rc.task.path import (
    PathSpace,
)

if TYPE_CHECKING:
    from vision_rc.cellsetup.check import ViaVerdict

__all__ = ["fixes", "ranges"]

FloatArray = NDArray[np.float64]


def ranges(indices: list[int]) -> str:
    out: list[str] = []
    start = prev = indices[0]
    for i in [*indices[1:], None]:
        if i is not None and i == prev + 1:
            prev = i
            continue
        out.append(str(start) if start == prev else f"{start}-{prev}")
        if i is not None:
            start = prev = i
    return ", ".join(out)


def _vec(v: FloatArray) -> str:
    return "(" + ", ".join(f"{x:+.3f}" for x in v) + ")"


def _reach_shift(robot: RobotModel, target: FloatArray, home: FloatArray) -> FloatArray | None:
    """The smallest move (base frame, m) of ``target`` toward the flange's home position
    that IK reaches (bisection on the segment), None if even home's position fails."""
    goal = robot.fk(home)[:3, 3]
    delta = goal - target[:3, 3]

    def ok(s: float) -> bool:
        T = target.copy()
        T[:3, 3] = target[:3, 3] + s * delta
        try:
            solve_path(robot, T[None], home, posture=home)
        except UnreachableError:
            return False
        return True

    if not ok(1.0):
        return None
    lo, hi = 0.0, 1.0
    for _ in range(10):
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if ok(mid) else (mid, hi)
    out: FloatArray = hi * delta
    return out


def fixes(cfg: CellConfig, robot: RobotModel, verdicts: list[ViaVerdict],
           targets: FloatArray | None, home: FloatArray, base_T_camera: FloatArray,
           span_v: FloatArray, span_a: FloatArray, joints: tuple[int, int], acc_source: str,
           space: PathSpace, opts: PlacementOptions) -> list[str]:
    """What to change, one line per kind of failure."""
    fixes: list[str] = []
    camera_R_base = base_T_camera[:3, :3].T
    missed = [v.index for v in verdicts if not v.reached]
    if missed:
        where = f"via-point(s) {ranges(missed)}"
        if space is PathSpace.JOINT:
            fixes.append(f"{where} of the joint path are outside the joint limits: change "
                         f"those rows of {cfg.path_file}")
        else:
            assert targets is not None
            worst = max(missed, key=lambda i: float(np.linalg.norm(
                targets[i][:3, 3] - robot.fk(home)[:3, 3])))
            shift = _reach_shift(robot, targets[worst], home)
            if shift is None:
                fixes.append(f"IK does not reach {where} (orientation unreachable even at "
                             "home's flange position): turn the task (camera_T_task) or the "
                             "marker mount (flange_T_marker), or start from a different home "
                             "([robot] home)")
            else:
                d = float(np.linalg.norm(shift))
                unit = shift / d if d > 0 else shift
                fixes.append(
                    f"IK does not reach {where}: move the task about {1000 * d:.0f} mm toward "
                    f"the robot, along {_vec(unit)} in the base frame -- with the camera (add "
                    f"{_vec(shift)} m to base_T_camera's translation; the view stays the "
                    f"same) or alone (add {_vec(camera_R_base @ shift)} m to camera_T_task's "
                    "translation, camera frame) -- or try a different home ([robot] home) "
                    "near these poses")
    weak = [v.index for v in verdicts if v.reached and (
        v.limit_margin_rad < opts.min_limit_margin_rad or v.conditioning < opts.min_conditioning)]
    if weak:
        fixes.append(f"via-point(s) {ranges(weak)} are near a joint limit or a singularity: "
                     "move the task toward the middle of the robot's reach or give a home "
                     "([robot] home) in another configuration (elbow, wrist)")
    fv = float(np.nanmax(span_v)) if np.any(np.isfinite(span_v)) else math.nan
    fa = float(np.nanmax(span_a)) if np.any(np.isfinite(span_a)) else math.nan
    if (math.isfinite(fv) and fv > 1.0) or (math.isfinite(fa) and fa > 1.0):
        factor = max(fv if math.isfinite(fv) else 0.0, math.sqrt(fa) if math.isfinite(fa)
                     else 0.0)
        T_new = math.ceil(cfg.T * factor * 1.05 / cfg.Ts - 1e-9) * cfg.Ts
        parts = []
        if fv > 1.0:
            parts.append(f"joint speeds up to {fv:.2f}x the limit (joint "
                         f"{robot.joint_names[joints[0]]!r}, "
                         f"{robot.limits.velocity[joints[0]]:g} rad/s)")
        if fa > 1.0:
            parts.append(f"accelerations up to {fa:.2f}x the limit (joint "
                         f"{robot.joint_names[joints[1]]!r}, {acc_source})")
        fixes.append(f"T = {cfg.T:g} s is too short: the path needs {' and '.join(parts)}; "
                     f"speeds scale with 1/T and accelerations with 1/T^2, so use T >= "
                     f"{T_new:.4g} s ({factor:.2f}x longer, with 5 % to spare) or fewer "
                     "via-points on a shorter path")
    fixes += view_fixes(verdicts, opts)
    return fixes


def view_fixes(verdicts: list[ViaVerdict], opts: PlacementOptions) -> list[str]:
    """What to change where the camera does not see the marker well."""
    fixes: list[str] = []
    unseen = [v for v in verdicts if not v.in_image or v.view_angle_deg > opts.max_view_angle_deg]
    if unseen:
        idx = ranges([v.index for v in unseen])
        behind = [v for v in unseen if v.view_angle_deg > 90.0 or v.side_px == 0.0]
        if behind:
            fixes.append(f"via-point(s) {idx}: the marker faces away from the camera (up to "
                         f"{max(v.view_angle_deg for v in unseen):.0f} deg from the line of "
                         "sight) or is behind it: put the camera in front of the marker's "
                         "face (base_T_camera), looking at the task, or turn the marker "
                         "mount (flange_T_marker) toward the camera")
        else:
            fixes.append(f"via-point(s) {idx}: the camera does not see the marker well "
                         f"(view angle up to {max(v.view_angle_deg for v in unseen):.0f} deg, "
                         f"max {opts.max_view_angle_deg:g}; image edge margin down to "
                         f"{min(v.corner_margin_px for v in unseen):.0f} px): aim the camera "
                         "at the task's centre (base_T_camera) or make the path smaller")
    dlo, dhi = opts.distance_range_m
    near = [v for v in verdicts if v.distance_m < dlo and v.side_px > 0]
    too_far = [v for v in verdicts if v.distance_m > dhi]
    if near:
        d = dlo - min(v.distance_m for v in near)
        fixes.append(f"via-point(s) {ranges([v.index for v in near])}: the marker is closer "
                     f"than {dlo:g} m: move the camera {1000 * d:.0f} mm back along its "
                     "optical axis (base_T_camera; camera_T_task's z grows by as much)")
    if too_far:
        d = max(v.distance_m for v in too_far) - dhi
        fixes.append(f"via-point(s) {ranges([v.index for v in too_far])}: the marker is farther "
                     f"than {dhi:g} m: move the camera {1000 * d:.0f} mm toward the task "
                     "(base_T_camera; camera_T_task's z shrinks by as much)")
    return fixes
