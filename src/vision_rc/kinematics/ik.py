"""Inverse kinematics by warm-started damped least squares on the nominal model.

One iteration: ``e = log6(base_T_flange(q)^-1 @ target)`` (the error twist in the flange
frame), ``dq = J^T (J J^T + lambda^2 I)^-1 e`` with ``J`` the LOCAL flange Jacobian, plus
``(I - J^+ J) k (q_posture - q)`` on redundant arms, then a clamp to the joint limits.
Iterations stop when the position and rotation errors are below tolerance; if they do
not get there, the pose is reported unreachable (:class:`UnreachableError`) -- the
solver never returns an approximation.

:class:`StreamingIK` follows a reference streamed at ``dt``: each call is warm-started
from the previous solution, so consecutive solutions stay on one branch (no
configuration flips), and a solution that would need a joint faster than its velocity
limit is refused as unreachable too.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray
from scipy.linalg.lapack import dposv

from vision_rc.errors import ShapeError, UnreachableError
from vision_rc.kinematics.model import RobotModel
from vision_rc.transforms import as_transform

__all__ = ["IKOptions", "StreamingIK", "solve_ik", "solve_path"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class IKOptions:
    """Tolerances and gains of the solver.

    ``max_step_rad`` bounds one iteration's joint step (the largest component), which
    keeps a cold start from jumping branches; ``posture_gain`` weights the null-space
    pull toward the posture (redundant arms only).
    """

    position_tol_m: float = 1e-7
    rotation_tol_rad: float = 1e-6
    max_iterations: int = 100
    damping: float = 1e-3
    max_step_rad: float = 0.1
    posture_gain: float = 0.1

    def __post_init__(self) -> None:
        for name in ("position_tol_m", "rotation_tol_rad", "damping", "max_step_rad"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ShapeError(f"IKOptions.{name} must be a positive number, got {value!r}")
        if self.max_iterations < 1:
            raise ShapeError(f"IKOptions.max_iterations must be >= 1, got {self.max_iterations}")
        if not 0 <= self.posture_gain <= 1:
            raise ShapeError(f"IKOptions.posture_gain must be in [0, 1], got {self.posture_gain}")


class _Solver:
    """The iteration, with the model's buffers bound once (this is the hot path)."""

    def __init__(self, robot: RobotModel, options: IKOptions,
                 posture: FloatArray | None) -> None:
        self.robot = robot
        self.options = options
        self.model, self.data, self.frame = robot.model, robot.data, robot.flange_frame
        #: the flange placement in ``data`` (a reference: it follows every update)
        self.oMf = robot.data.oMf[robot.flange_frame]
        self.lower, self.upper = robot.limits.lower, robot.limits.upper
        self.redundant = robot.nq > 6
        self.posture = (0.5 * (self.lower + self.upper) if posture is None
                        else robot.check_q(posture, "posture"))
        self.damping2_eye = options.damping**2 * np.eye(6)
        self.eye_n = np.eye(robot.nq)
        # ||e_v / tol_v||^2 + ||e_w / tol_w||^2 <= 1 implies both parts within tolerance
        self.inv_tol = np.array([1.0 / options.position_tol_m] * 3
                                + [1.0 / options.rotation_tol_rad] * 3)
        self.iterations = 0  # of the last solve

    def solve(self, target: pin.SE3, q0: FloatArray, max_iterations: int) -> FloatArray:
        # ndarray.dot rather than @ on these 6-vectors and 6 x 6 matrices: the same BLAS
        # products (bit for bit), at half the call overhead
        opts = self.options
        model, data, frame, oMf = self.model, self.data, self.frame, self.oMf
        inv_tol = self.inv_tol
        q = q0
        for it in range(max_iterations + 1):
            pin.computeJointJacobians(model, data, q)  # also the joint placements
            pin.updateFramePlacement(model, data, frame)
            e = pin.log6(oMf.actInv(target)).vector
            scaled = e * inv_tol
            if scaled.dot(scaled) <= 1.0:
                self.iterations = it
                return q
            if it == max_iterations:
                break
            J = pin.getFrameJacobian(model, data, frame, pin.LOCAL)
            JJt = J.dot(J.T)
            JJt += self.damping2_eye
            _, x, info = dposv(JJt, e)
            if info != 0:  # cannot happen with damping > 0; keep the general path honest
                x = np.linalg.solve(JJt, e)
            dq = J.T.dot(x)
            if self.redundant:
                # exact (undamped) null-space projector, so the posture pull cannot leak
                # into the task; skipped where J J^T is singular
                _, JJt_inv_J, info = dposv(J @ J.T, J)
                if info == 0:
                    pull = opts.posture_gain * (self.posture - q)
                    dq += pull - J.T @ (JJt_inv_J @ pull)
            step = float(abs(dq).max())
            if step > opts.max_step_rad:
                dq *= opts.max_step_rad / step
            q = np.minimum(np.maximum(q + dq, self.lower), self.upper)
        pos_err, rot_err = float(np.linalg.norm(e[:3])), float(np.linalg.norm(e[3:]))
        self.iterations = max_iterations
        at_limit = [self.robot.joint_names[j] for j in range(self.robot.nq)
                    if q[j] <= self.lower[j] or q[j] >= self.upper[j]]
        limit_note = f"; at a limit: {', '.join(at_limit)}" if at_limit else ""
        raise UnreachableError(
            f"pose not reached after {max_iterations} iterations: residual {pos_err * 1e3:.4g} "
            f"mm, {np.degrees(rot_err):.4g} deg (tolerance {opts.position_tol_m * 1e3:g} mm, "
            f"{np.degrees(opts.rotation_tol_rad):.3g} deg){limit_note}; target position "
            f"{np.round(target.translation, 4).tolist()} m")


def _se3(target: ArrayLike, name: str = "target") -> pin.SE3:
    return pin.SE3(as_transform(target, name))


def _se3_fast(target: ArrayLike, name: str) -> pin.SE3:
    # the streaming path: the checks of as_transform at a fraction of the cost, on Python
    # floats (NaN and inf fail the comparisons; R R^T - I is checked in the Frobenius
    # norm, ||t|| below 1e6 m)
    arr = np.asarray(target, dtype=float)
    if arr.shape != (4, 4):
        raise ShapeError(f"{name} must have shape (4, 4), got {arr.shape}")
    (a0, a1, a2, x), (b0, b1, b2, y), (c0, c1, c2, z), row = arr.tolist()
    aa = a0 * a0 + a1 * a1 + a2 * a2 - 1.0
    bb = b0 * b0 + b1 * b1 + b2 * b2 - 1.0
    cc = c0 * c0 + c1 * c1 + c2 * c2 - 1.0
    ab = a0 * b0 + a1 * b1 + a2 * b2
    ac = a0 * c0 + a1 * c1 + a2 * c2
    bc = b0 * c0 + b1 * c1 + b2 * c2
    off = aa * aa + bb * bb + cc * cc + 2.0 * (ab * ab + ac * ac + bc * bc)
    if not (off < 1e-12 and x * x + y * y + z * z < 1e12 and row == _LAST_ROW):
        raise ShapeError(f"{name} is not a finite rigid transform (orthonormal R, last row "
                         "[0 0 0 1])")
    return pin.SE3(arr)


_LAST_ROW = [0.0, 0.0, 0.0, 1.0]


def solve_ik(robot: RobotModel, base_T_flange: ArrayLike, seed: ArrayLike,
             options: IKOptions | None = None, posture: ArrayLike | None = None) -> FloatArray:
    """One pose from a seed configuration (cold start allowed; raises if unreachable)."""
    solver = _Solver(robot, options or IKOptions(),
                     None if posture is None else np.asarray(posture, dtype=float))
    q0 = np.clip(robot.check_q(seed, "seed"), robot.limits.lower, robot.limits.upper)
    return solver.solve(_se3(base_T_flange), q0, solver.options.max_iterations)


def solve_path(robot: RobotModel, base_T_flange: ArrayLike, seed: ArrayLike,
               options: IKOptions | None = None, posture: ArrayLike | None = None,
               max_joint_step_rad: float | ArrayLike | None = None) -> FloatArray:
    """Joint configurations ``(n, nq)`` of a pose sequence, each warm-started from the
    previous one (the first from ``seed``).

    ``max_joint_step_rad`` (scalar or per joint) bounds the change between consecutive
    poses; a larger one -- a branch flip or a near-singular step -- is unreachable.
    """
    targets = np.asarray(base_T_flange, dtype=float)
    if targets.ndim != 3 or targets.shape[1:] != (4, 4):
        raise ShapeError(f"base_T_flange must have shape (n, 4, 4), got {targets.shape}")
    solver = _Solver(robot, options or IKOptions(),
                     None if posture is None else np.asarray(posture, dtype=float))
    q = np.clip(robot.check_q(seed, "seed"), robot.limits.lower, robot.limits.upper)
    bound = None if max_joint_step_rad is None else np.broadcast_to(
        np.asarray(max_joint_step_rad, dtype=float), (robot.nq,))
    out = np.empty((len(targets), robot.nq))
    for i, T in enumerate(targets):
        try:
            q_new = solver.solve(_se3(T, f"base_T_flange[{i}]"), q, solver.options.max_iterations)
        except UnreachableError as exc:
            raise UnreachableError(f"pose {i} of {len(targets)}: {exc}") from exc
        if bound is not None and i > 0:
            _check_step(robot, q_new - q, bound, f"between poses {i - 1} and {i}", "rad")
        out[i] = q = q_new
    return out


def _check_step(robot: RobotModel, dq: FloatArray, bound: NDArray[np.float64], where: str,
                unit: str, scale: float = 1.0) -> None:
    if (abs(dq) <= bound).all():
        return
    excess = np.abs(dq) - bound
    if np.any(excess > 0):
        j = int(np.argmax(excess))
        raise UnreachableError(
            f"{where}: joint {robot.joint_names[j]!r} would move {abs(dq[j]) * scale:.4g} "
            f"{unit}, more than its bound {bound[j] * scale:.4g} {unit} (a configuration "
            "flip or a singularity on the path)")


class StreamingIK:
    """IK for a pose reference streamed at ``dt`` seconds, warm-started sample to sample.

    ``step(base_T_flange)`` returns the next joint configuration; the solution may not
    move any joint faster than ``velocity_scale`` times its URDF velocity limit. The
    iteration starts from the last solution extrapolated by the last step (a smooth
    reference at 1 kHz then often needs no iteration at all, only the check);
    ``iterations`` counts the DLS iterations of the last step.
    """

    def __init__(self, robot: RobotModel, q_start: ArrayLike, dt: float,
                 options: IKOptions | None = None, posture: ArrayLike | None = None,
                 velocity_scale: float = 1.0) -> None:
        if not (np.isfinite(dt) and dt > 0):
            raise ShapeError(f"dt must be a positive number of seconds, got {dt!r}")
        if not 0 < velocity_scale <= 1:
            raise ShapeError(f"velocity_scale must be in (0, 1], got {velocity_scale!r}")
        self.robot = robot
        self.dt = dt
        self._solver = _Solver(robot, options or IKOptions(),
                               None if posture is None else np.asarray(posture, dtype=float))
        self._bound = robot.limits.velocity * velocity_scale * dt * (1.0 + 1e-9)
        self._velocity_scale = 1.0 / dt
        self.q = robot.check_q(q_start, "q_start").copy()
        if not robot.within_limits(self.q):
            raise ShapeError(f"q_start {self.q.tolist()} is outside the joint limits")
        self._q_prev = self.q.copy()
        self._lower, self._upper = robot.limits.lower, robot.limits.upper

    @property
    def iterations(self) -> int:
        return self._solver.iterations

    def reset(self, q: ArrayLike) -> None:
        self.q = self.robot.check_q(q).copy()
        self._q_prev = self.q.copy()

    def step(self, base_T_flange: ArrayLike) -> FloatArray:
        """Solve the next sample; raises :class:`UnreachableError` (state unchanged)."""
        target = _se3_fast(base_T_flange, "base_T_flange")
        q = self.q
        seed = np.minimum(np.maximum(q + q - self._q_prev, self._lower), self._upper)
        q_new = self._solver.solve(target, seed, self._solver.options.max_iterations)
        _check_step(self.robot, q_new - q, self._bound, "streaming IK", "rad/s",
                    self._velocity_scale)
        self._q_prev = q
        self.q = q_new
        return q_new.copy()
