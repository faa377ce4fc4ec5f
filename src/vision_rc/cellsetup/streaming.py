"""The rc's own IK along a workspace path, offline: does it stay on one branch?

The workspace rc (:mod:`vision_rc.services.rc.stream`) solves the first warm-up sample
once from home (:func:`~vision_rc.kinematics.solve_ik`, posture ``home``), then follows
the generator's samples at ``Ts`` with :class:`~vision_rc.kinematics.StreamingIK`
(warm-started, posture that first solution, every joint within its URDF velocity limit
per sample).
A 7-joint arm can pass a via-point-wise check and still need a joint faster than its
limit between two samples (a configuration flip, a wrist singularity, a null-space
drift). :func:`stream_path` runs that same sequence on the nominal path -- the warm-up
knots, then one whole cycle -- and :func:`lead_in_speed` the rc's quintic lead-in from
home to it, so ``vision-rc cell check`` and ``vision-rc cell init`` refuse what the rc
would refuse.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from vision_rc.errors import UnreachableError
from vision_rc.kinematics import RobotModel, StreamingIK, solve_ik

__all__ = ["StreamFailure", "StreamResult", "lead_in_speed", "rc_flange_stream", "stream_path"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class StreamFailure:
    """Where the streaming IK refused a sample, and why."""

    sample: int  #: index into the stream (0 = the first warm-up sample)
    via: int  #: the via-point whose knot span holds the sample
    reason: str


@dataclass(frozen=True)
class StreamResult:
    """The joint stream (up to a failure) and, per joint, its largest speed / limit."""

    q: FloatArray  #: (k, nq) rad, the samples solved
    speed_factor: FloatArray  #: (nq,) max |dq/dt| / velocity limit
    failure: StreamFailure | None

    @property
    def ok(self) -> bool:
        return self.failure is None


def rc_flange_stream(base_T_marker: FloatArray, flange_T_marker: FloatArray, degree: int,
                     N: int, warm_up_knots: int) -> tuple[FloatArray, FloatArray]:
    """The flange poses the rc streams on the nominal path (``(k, 4, 4)``) and the via-point
    each sample's knot span belongs to (``(k,)``): ``warm_up_knots`` knots of the cycle's
    end, then one whole cycle, as :meth:`SetpointStream.start` and ``path_chunk`` push them.
    """
    from vision_rc.core import BSplineGenerator
    from vision_rc.core.bspline import periodic_control_points
    from vision_rc.transforms import invert

    n = len(base_T_marker)
    R0 = base_T_marker[0, :3, :3]
    rot = Rotation.from_matrix(base_T_marker[:, :3, :3] @ R0.T).as_rotvec()
    vectors = np.concatenate([base_T_marker[:, :3, 3], rot], axis=1)
    Q = periodic_control_points(vectors, degree)
    warm = min(n, warm_up_knots)
    gen = BSplineGenerator.periodic_start(np.roll(Q, warm, axis=0), N, degree)
    order = [n - warm + k for k in range(warm)] + list(range(n))
    samples = np.vstack([gen.push(Q[i]) for i in order])
    poses = np.tile(np.eye(4), (len(samples), 1, 1))
    poses[:, :3, :3] = Rotation.from_rotvec(samples[:, 3:]).as_matrix() @ R0
    poses[:, :3, 3] = samples[:, :3]
    flange = np.einsum("kij,jl->kil", poses, invert(flange_T_marker))
    via = np.repeat(np.array(order), N)[:len(flange)]
    return flange, via


def stream_path(robot: RobotModel, flange: FloatArray, via: FloatArray, home: FloatArray,
                Ts: float) -> StreamResult:
    """The rc's IK along ``flange`` (from :func:`rc_flange_stream`): solve the first
    sample from home (posture ``home``), then stream at ``Ts`` (posture that first
    solution), as the rc does."""
    nq = robot.nq
    try:
        q = solve_ik(robot, flange[0], home, posture=home)
    except UnreachableError as exc:
        return StreamResult(np.empty((0, nq)), np.full(nq, np.nan),
                            StreamFailure(0, int(via[0]), f"the start of the path is "
                                          f"unreachable from home: {exc}"))
    ik = StreamingIK(robot, q, Ts, posture=q)
    out = np.empty((len(flange), nq))
    out[0] = q
    failure = None
    k = 1
    for k in range(1, len(flange)):
        try:
            out[k] = ik.step(flange[k])
        except UnreachableError as exc:
            failure = StreamFailure(k, int(via[k]), str(exc))
            break
    else:
        k = len(flange)
    solved = out[:k]
    speed = (np.abs(np.diff(solved, axis=0)).max(axis=0) / Ts if len(solved) > 1
             else np.zeros(nq))
    return StreamResult(solved, speed / robot.limits.velocity, failure)


def lead_in_speed(robot: RobotModel, home: FloatArray, q_path: FloatArray, lead_in_knots: int,
                  N: int, Ts: float) -> float:
    """The rc's lead-in (home to ``q_path[0]``, a quintic over ``lead_in_knots`` knots):
    its largest joint speed as a share of the velocity limit (the rc allows
    :data:`~vision_rc.services.rc.stream.LEAD_IN_SPEED`)."""
    from vision_rc.services.rc.stream import quintic

    q = quintic(home, lead_in_knots * N, q_path[:3], Ts)
    speed = np.abs(np.diff(np.vstack([q, q_path[:1]]), axis=0)) / Ts
    return float(np.max(speed / robot.limits.velocity))
