"""The rc's setpoint stream: lead-in, warm-up, one chunk per control point, IK, bounds.

Before the first cycle a lead-in of ``lead_in_knots`` knots moves the robot from home
to the start of the path (a quintic joint motion within 80 % of the velocity limits that
arrives with the path's own velocity and acceleration, so the setpoints have no velocity
step), and ``warm_up_knots`` knots of the nominal cycle's last control points put
it on the path, so cycle 0 is measured after the start-up transient has died out. Then
each cyclic control point, bounded (:meth:`SafetyLayer.bound`), goes through the
generator and the streaming IK into one knot span of joint setpoints, checked against the
joint limits (:meth:`SafetyLayer.safe`: a chunk that breaks one becomes a stop).
"""

from __future__ import annotations

import logging
import time

import numpy as np
from numpy.typing import NDArray

from vision_rc.core import BSplineGenerator
from vision_rc.errors import ConfigError, UnreachableError
from vision_rc.services.rc.safety import SafetyLayer
from vision_rc.wire.status import Fault

__all__ = ["LEAD_IN_SPEED", "SetpointStream", "quintic"]

log = logging.getLogger("vision_rc.services.rc")

FloatArray = NDArray[np.float64]

#: the lead-in keeps every joint within this share of its velocity limit
LEAD_IN_SPEED = 0.8


def quintic(q0: FloatArray, total: int, q_path: FloatArray, Ts: float) -> FloatArray:
    """``total`` samples from ``q0`` at rest to ``q_path[0]`` (the sample after the last),
    arriving with the velocity and acceleration of ``q_path[:3]`` (no velocity step)."""
    v1 = (q_path[1] - q_path[0]) / Ts
    a1 = (q_path[2] - 2 * q_path[1] + q_path[0]) / Ts**2
    # q(t) = sum c_k t^k with q, q', q'' given at t = 0 (at rest) and t = total Ts
    t = total * Ts
    A = np.array([[1, 0, 0, 0, 0, 0], [0, 1, 0, 0, 0, 0], [0, 0, 2, 0, 0, 0],
                  [1, t, t**2, t**3, t**4, t**5],
                  [0, 1, 2 * t, 3 * t**2, 4 * t**3, 5 * t**4],
                  [0, 0, 2, 6 * t, 12 * t**2, 20 * t**3]])
    zero = np.zeros_like(q0)
    B = np.vstack([q0, zero, zero, q_path[0], v1, a1])
    coeffs = np.linalg.solve(A, B)
    times = np.arange(total) * Ts
    return np.asarray(np.vander(times, 6, increasing=True) @ coeffs, dtype=np.float64)


class SetpointStream(SafetyLayer):
    """Control points -> generator -> IK -> checked joint setpoint chunks."""

    def _poses(self, samples: FloatArray) -> FloatArray:
        return self.task.pose_from_vector(samples) @ self.marker_T_flange

    def _ik_chunk(self, flange: FloatArray) -> FloatArray:
        out = np.empty((len(flange), self.robot.nq))
        if self.fault is not None:
            out[:] = self.q_last
            return out
        if self.ik is None:
            raise RuntimeError("a path chunk before start(): the streaming IK is not set up")
        for k, target in enumerate(flange):
            try:
                self.q_last = self.ik.step(target)
            except UnreachableError as exc:
                self.raise_fault(Fault.UNREACHABLE, f"IK: {exc}")
                out[:] = self.q_last  # replaced by a stop in safe()
                return out
            out[k] = self.q_last
        return out

    def start(self) -> list[tuple[int, FloatArray]]:
        """Lead-in, warm-up and the first cyclic chunk: ``[(knot, q (N, nq)), ...]``."""
        from vision_rc.kinematics import StreamingIK, solve_ik

        sched = self.schedule
        current = self.rc.control_points  # nominal, or learned ones loaded
        warm = sched.warm_up_knots
        # the generator as if the current cycle had run forever, `warm` knots before p_0
        self.gen = BSplineGenerator.periodic_start(np.roll(current, warm, axis=0), self.N,
                                                   self.degree)
        points = [current[self.n - warm + k] for k in range(warm)]
        for k, point in enumerate(points):  # what the spline runs on before stream 0
            self.sent[k - warm] = point
        first = self.rc.next_control_point()
        points.append(self.bound(0, first, 0))
        sample_blocks = [self.gen.push(p) for p in points]
        flange0 = self._poses(sample_blocks[0][:1])[0]
        try:
            q_start = solve_ik(self.robot, flange0, self.home, posture=self.home)
        except UnreachableError as exc:
            raise ConfigError(f"the start of the path is unreachable from home: {exc}") from exc
        # a 7-joint arm's null space (6-joint arms have none): the start is solved near
        # home, the stream is pulled toward that start (no pull at the first sample, so no
        # null-space transient), not toward the joints' mid-range (cellsetup.streaming)
        self.ik = StreamingIK(self.robot, q_start, self.Ts, posture=q_start)
        self.q_last = q_start.copy()
        path_chunks = []
        for samples in sample_blocks:
            path_chunks.append(self._ik_chunk(self._poses(samples)))
            self.last_desired = self.task.pose_from_vector(samples[0])
        if self.fault is not None:
            raise ConfigError(f"{self.launch.path}: the warm-up of the path is unreachable "
                              f"({self.fault})")
        q_path = np.vstack(path_chunks)
        lead = sched.lead_in_knots
        q_lead = self._lead_in(lead * self.N, q_path[:3])
        chunks = [(k, q_lead[k * self.N:(k + 1) * self.N]) for k in range(lead)]
        chunks += [(lead + k, q) for k, q in enumerate(path_chunks)]
        q_all = np.vstack([q for _, q in chunks])
        why = self.limits.violation(q_all, self.home[None], 0)
        if why is not None:
            raise ConfigError(f"{self.launch.path}: the lead-in and warm-up break a joint limit"
                              f" ({why}); raise [scenario] lead_in_s or check the path")
        self.q_sent = q_all[-2:].copy()
        self.j = 1
        return chunks

    def _lead_in(self, total: int, q_path: FloatArray) -> FloatArray:
        """Home to the path: a quintic over ``total`` samples that arrives at
        ``q_path[0]`` with the path's velocity and acceleration (no velocity step)."""
        q = quintic(self.home, total, q_path, self.Ts)
        duration = total * self.Ts
        speed = np.abs(np.diff(np.vstack([q, q_path[:1]]), axis=0)) / self.Ts
        vmax = self.robot.limits.velocity
        if np.any(speed > LEAD_IN_SPEED * vmax):
            need = float(np.max(speed / (LEAD_IN_SPEED * vmax))) * duration
            raise ConfigError(
                f"{self.launch.path}: the lead-in of {duration:.2f} s is too short to reach the "
                f"path from home within {LEAD_IN_SPEED:.0%} of the velocity limits (needs about "
                f"{need:.2f} s); "
                "raise [scenario] lead_in_s")
        return q

    def next_chunk(self) -> tuple[int, FloatArray]:
        """Control point ``j`` through the generator and IK: ``(knot, q (N, nq))``."""
        knot, q = self.path_chunk()
        t0 = time.perf_counter()
        chunk = self.safe(q, knot * self.N)
        self.timing["ik"] += time.perf_counter() - t0
        return knot, chunk

    def close_cycle(self) -> None:
        """Before control point ``j``: a cycle whose errors are all in (or given up on) ends."""
        last = self.j - self.n + self.r  # the last error this control point needed
        if last >= 0 and (last + 1) % self.n == 0:
            done = last // self.n
            self.completed = done
            st = self.stats[done]
            log.info("cycle %d: %d errors used, %d refused by the tracker %s, %d missing, %d "
                     "held back by the outlier gate, %d while learning was off, %d off the "
                     "path (re-entry), %d filled from the trusted ones; %d control points "
                     "bounded", done, st.used, st.rejected, dict(st.rejected_reasons),
                     st.missing, st.held, st.ignored - st.off_path, st.off_path, st.filled,
                     st.bounded)
            if st.released:
                log.info("cycle %d: %d of the errors used were held back first, then released "
                         "by the lasting step they belong to", done, st.released)
            self.end_cycle(done)

    def path_chunk(self) -> tuple[int, FloatArray]:
        """The joint setpoints of control point ``j`` (not yet checked against the limits)."""
        self.close_cycle()
        t0 = time.perf_counter()
        index = self.rc.next_index
        point = self.bound(index, self.rc.next_control_point(), self.j)
        samples = self.gen.push(point)
        knot = self.schedule.first_cyclic_knot + self.j
        t1 = time.perf_counter()
        q = self._ik_chunk(self._poses(samples))
        self.timing["generator"] += t1 - t0
        self.timing["ik"] += time.perf_counter() - t1
        self.last_desired = self.task.pose_from_vector(samples[0])
        self.j += 1
        if len(self.resolved) > 4 * self.n:
            self.resolved = {s for s in self.resolved if s >= self.j - 2 * self.n}
        return knot, q
