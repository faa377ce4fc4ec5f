"""The rc's safety layer: bounded control points, joint limits, a latched fault, the guard.

- every control point handed out stays within ``max_deviation_m`` / ``max_deviation_deg``
  of its nominal value (:class:`~vision_rc.core.DeviationLimit`; a bounded point is
  written back, so the learning does not wind up beyond the bound);
- every setpoint chunk is checked against the joint limits
  (:class:`~vision_rc.services.rc.limits.SetpointLimits`); a chunk that breaks one, or
  an IK that cannot reach a pose, latches a fault: from the last safe setpoint every
  joint brakes at half its acceleration limit and then holds, and learning stops;
- the divergence guard (:class:`~vision_rc.core.DivergenceGuard`) after each cycle;
- learned control points in (checked against the path and the bound) and out.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from vision_rc.config.learned import LearnedControlPoints, load_learned
from vision_rc.errors import ConfigError
from vision_rc.services.rc.state import RcState
from vision_rc.wire.status import Fault

__all__ = ["SafetyLayer"]

log = logging.getLogger("vision_rc.services.rc")

FloatArray = NDArray[np.float64]


class SafetyLayer(RcState):
    """Bounds, limits, faults, the guard and learned control points."""

    def load(self, path: str | Path) -> None:
        """Start from learned control points (checked against this path and the limits)."""
        learned = load_learned(path)
        if learned.space != "workspace":
            raise ConfigError(f"{path}: space {learned.space!r}; the workspace rc needs "
                              "'workspace' control points")
        learned.check_matches(self.task.base_vectors, self.degree, self.launch.cell_config.T,
                              str(path))
        _, hit = self.deviation.clamp(learned.control_points, self.rc.nominal_control_points)
        if hit.any():
            raise ConfigError(f"{path}: control points {np.flatnonzero(hit).tolist()} deviate "
                              f"from nominal by more than {self.safety.max_deviation_m} m / "
                              f"{np.degrees(self.safety.max_deviation_rad):.3g} deg (the "
                              "launch file's max_deviation_m / max_deviation_deg)")
        self.rc.replace_control_points(learned.control_points)
        self.learned_from = str(path)
        log.info("control points from %s (%d cycles trained); learning %s", path,
                 learned.cycles_trained, "on" if self.safety.learning else "off")

    def learned(self) -> LearnedControlPoints:
        """The control points of the last cycle handed out, by via index."""
        first = max(0, self.j - self.n)
        points = self.rc.control_points
        for s in range(first, self.j):
            if s in self.sent:
                points[s % self.n] = self.sent[s]
        cfg = self.launch.cell_config
        fault = self.fault.value if self.fault is not None else ""
        return LearnedControlPoints(
            points, self.task.base_vectors, self.degree, cfg.T, "workspace",
            max(0, self.completed + 1),
            {"launch_file": str(self.launch.path), "seed": self.launch.seed, "kp": self.kp,
             "guard_frozen": self.guard.frozen, "fault": fault,
             "learned_from": self.learned_from or ""})

    def end_cycle(self, cycle: int) -> None:
        """The divergence guard after ``cycle``'s errors are all in (or given up on)."""
        errors = self.cycle_errors.pop(cycle, [])
        if not errors or not self.learning:
            return
        rms = float(np.sqrt(np.mean(np.square(errors))))
        points = np.array([self.sent.get(cycle * self.n + i, self.rc.control_points[i])
                           for i in range(self.n)])
        # below the floor growth is noise, not divergence
        decision = self.guard.observe(cycle, max(rms, self.safety.divergence_floor_m), points)
        if decision.frozen and decision.restored is not None:
            self.rc.replace_control_points(decision.restored)
            self.frozen_reason = decision.reason
            log.error("divergence guard: %s", decision.reason)
            self.report.event(f"divergence guard: {decision.reason}")

    def bound(self, index: int, point: FloatArray, stream: int) -> FloatArray:
        """Control point ``index`` (stream knot ``stream``) within the deviation limit; a
        bounded point is written back into the learning law and counted."""
        bounded, hit = self.deviation.clamp(point[None], self.rc.nominal_control_points[index:
                                                                                        index + 1])
        if hit[0]:
            self.rc.set_control_point(index, bounded[0])
            cycle = stream // self.n
            stats = self.stats[cycle]
            if not stats.bounded:
                text = (f"control point {index} of cycle {cycle} bounded to "
                        f"{self.safety.max_deviation_m * 1e3:g} mm / "
                        f"{np.degrees(self.safety.max_deviation_rad):g} deg from nominal")
                log.warning("%s (further ones this cycle are counted)", text)
                self.report.event(text)
            stats.bounded += 1
        self.sent[stream] = bounded[0]
        for old in [k for k in self.sent if k < stream - 2 * self.n]:
            del self.sent[old]
        return np.asarray(bounded[0], dtype=np.float64)

    def raise_fault(self, kind: Fault, detail: str) -> None:
        """Latch a fault (the first one only): the robot brakes and holds, learning stops."""
        if self.fault is None:
            self.fault = kind.health
            self.health = self.fault
            text = f"{kind}: {detail}; holding the last safe setpoint, learning stopped"
            log.error("%s", text)
            self.report.event(text)

    def brake(self, length: int) -> FloatArray:
        """``length`` setpoints that brake every joint from its last setpoint velocity at
        half its acceleration limit, then hold (the last safe reference, reached without
        a velocity step)."""
        if self.q_sent is None:
            raise RuntimeError("brake() before any setpoint was sent: nothing to brake from")
        q = self.q_sent[-1].copy()
        v = (self.q_sent[-1] - self.q_sent[-2]) / self.Ts if len(self.q_sent) > 1 else 0 * q
        dv = 0.5 * self.limits.acceleration * self.Ts
        out = np.empty((length, len(q)))
        for k in range(length):
            v = np.sign(v) * np.maximum(np.abs(v) - dv, 0.0)
            q = q + v * self.Ts
            out[k] = q
        return out

    def safe(self, q: FloatArray, first_sample: int) -> FloatArray:
        """``q`` if it keeps every joint limit, else (a latched fault) a hold chunk."""
        if self.fault is None and self.q_sent is not None:
            why = self.limits.violation(q, self.q_sent, first_sample)
            if why is not None:
                self.raise_fault(Fault.JOINT_LIMITS, f"setpoint chunk refused: {why}")
        if self.fault is not None and self.q_sent is not None:
            q = self.brake(len(q))
        self.q_sent = np.vstack([self.q_sent, q])[-2:] if self.q_sent is not None else q[-2:]
        return q
