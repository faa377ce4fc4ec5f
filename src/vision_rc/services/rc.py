"""The workspace ``rc`` service: 6-D control points, generator and IK at Ts, on zenoh.

The learning loop of the paper's Scenario B (Fig. 22) around :mod:`vision_rc.core`:

- control points are 6-D in the base frame: position and the rotation vector of
  ``R R0^T`` relative to the fixed nominal orientation ``R0``; the via-points are the
  task via-points seen through the *nominal* calibration (DESIGN §3);
- :class:`~vision_rc.core.BSplineGenerator` turns one control point per knot into ``N``
  pose samples, :class:`~vision_rc.kinematics.StreamingIK` turns them into joint
  setpoints at ``Ts`` (through the nominal ``flange_T_marker``), and each knot span goes
  to the sim as one ``robot/setpoints`` chunk, ahead of time;
- errors from ``tracker/error`` are keyed by ``(cycle, via index)`` and fed to
  :meth:`~vision_rc.core.BSplineRC.observe` (eq. 20 on the knot stream, ``seam =
  "continuous"``), ``Kp = kp I6``; a refused measurement (the tracker's ``accepted =
  False``) or one that never came is left out, never a zero error; bad input (does not
  decode, wrong stamp, repeated, out of range, late) is refused and counted by reason.

Safety (the launch file's ``[rc]`` fields, :class:`~vision_rc.config.launch.RcSafety`):

- every control point handed out stays within ``max_deviation_m`` / ``max_deviation_deg``
  of its nominal value (:class:`~vision_rc.core.DeviationLimit`; a bounded point is
  written back, so the learning does not wind up beyond the bound);
- every setpoint chunk is checked against the joint position, velocity and acceleration
  limits (URDF; acceleration: ``joint_acceleration_limit`` or the URDF effort over the
  joint's own inertia at home) and an IK that cannot reach a pose raises
  ``UnreachableError``: either way that chunk is not sent; from the last safe setpoint
  every joint brakes at half its acceleration limit and then holds (a latched fault:
  ``health = "fault:..."`` on ``rc/status`` and in the log) and learning stops;
- the divergence guard (:class:`~vision_rc.core.DivergenceGuard`): when the RMS of the
  measured via-point errors of a cycle grows ``divergence_patience`` cycles running
  (growth below ``divergence_floor_m`` does not count), learning freezes and the control
  points of the best cycle come back;
- the outlier gate (:class:`OutlierGate`, StepDetector-style): an error that jumps
  against what the last trusted error of its via-point and the control-point change since
  predict is held back, never used; ``step_persist`` aligned jumps in a row are a lasting
  step (a bumped camera), reported and then accepted as the new level.

Every ``rc/status`` says in ``message`` (JSON) which ``(cycle, via)`` errors went into
the update since the previous status (``used``), which were held back (``held``) or came
while learning was off (``ignored``), and any event (a bound hit, a step, a fault, the
guard). Learned control points (paper §V): ``save_learned`` writes the last cycle's
control points at the end of a run; ``learned`` starts from a saved file (checked
against this path) and ``learning = false`` applies them without adaptation (also
``--learned PATH --no-learning --save-learned PATH``).

Before the first cycle a lead-in of ``lead_in_knots`` knots moves the robot from home
to the start of the path (a quintic joint motion within 80 % of the velocity limits that
arrives with the path's own velocity and acceleration, so the setpoints have no velocity
step), and ``warm_up_knots`` knots of the nominal cycle's last control points put
it on the path, so cycle 0 is measured after the start-up transient has died out.

Lockstep: before handing out cyclic control point ``j`` the rc waits (up to
``error_timeout_s``) for the errors of stream knots up to ``j - n + r`` -- the last ones
eq. (20) needs for it -- so it runs ``n - r - m`` knots ahead of the measurements and the
run is deterministic. Realtime: it keeps ``lookahead`` knots ahead of the sim's progress
(``sim/status``) and uses whatever errors have arrived.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import threading
import time
from collections import Counter, defaultdict, deque
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from vision_rc.config.launch import LaunchFile, RcSafety
from vision_rc.config.learned import LearnedControlPoints, load_learned, save_learned
from vision_rc.core import BSplineGenerator, BSplineRC, DeviationLimit, DivergenceGuard, StepEvent
from vision_rc.core.bspline import fir_coefficients
from vision_rc.errors import ConfigError, DecodeError, UnreachableError
from vision_rc.services.base import base_parser, serve, wait_for_consumers
from vision_rc.transforms import invert
from vision_rc.wire import messages as msg
from vision_rc.wire.transport import Transport

__all__ = ["OutlierGate", "SetpointLimits", "WorkspaceRC", "main", "run"]

log = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]

#: the lead-in keeps every joint within this share of its velocity limit
LEAD_IN_SPEED = 0.8
#: a run of missing via-points longer than this (knots) is not interpolated across
MAX_INTERPOLATION = 8
#: the end of a window of samples measured off the path that is still open
_OPEN = 2**62


class SentChunk(NamedTuple):
    """A setpoint chunk the rc handed to the sim."""

    start: int  #: its first sample
    q: FloatArray  #: (k, nq) rad
    payload: bytes  #: as it went on the wire
    sent: float  #: time.monotonic() when it went out


class SetpointLimits:
    """Joint position, velocity and acceleration limits on a stream of setpoints."""

    def __init__(self, robot: Any, Ts: float, acceleration: Sequence[float] | None,
                 q_home: FloatArray | None = None) -> None:
        lim = robot.limits
        self.names = robot.joint_names
        self.lower, self.upper, self.velocity = lim.lower, lim.upper, lim.velocity
        if acceleration is None:
            import pinocchio as pin

            q = np.zeros(robot.nq) if q_home is None else np.asarray(q_home, dtype=float)
            M = pin.crba(robot.model, robot.model.createData(), q)
            self.acceleration = lim.effort / np.diag(M)
            self.source = "URDF effort / own inertia (pinocchio CRBA)"
        else:
            acc = np.asarray(acceleration, dtype=float)
            if acc.size == 1:
                acc = np.full(robot.nq, float(acc.reshape(-1)[0]))
            if acc.shape != (robot.nq,):
                raise ConfigError(f"joint_acceleration_limit has {acc.size} values; the robot "
                                  f"has {robot.nq} joints (give one or {robot.nq})")
            self.acceleration = acc
            self.source = "launch file"
        self.Ts = Ts

    def violation(self, q: FloatArray, before: FloatArray, first_sample: int) -> str | None:
        """What the chunk ``q`` breaks (after the setpoints ``before``), or None."""
        tol = 1.0 + 1e-9
        lo, hi = self.lower, self.upper
        bad = (q < lo) | (q > hi)
        if bad.any():
            i, j = (int(x) for x in np.argwhere(bad)[0])
            return (f"joint {self.names[j]!r} at sample {first_sample + i} is {q[i, j]:.6g} rad,"
                    f" beyond its position range [{lo[j]:.6g}, {hi[j]:.6g}] rad")
        full = np.vstack([before, q])
        k = len(before)
        v = np.diff(full, axis=0) / self.Ts
        bad = np.abs(v[k - 1:]) > self.velocity * tol
        if bad.any():
            i, j = (int(x) for x in np.argwhere(bad)[0])
            return (f"joint {self.names[j]!r} at sample {first_sample + i} would move at "
                    f"{v[k - 1 + i, j]:.6g} rad/s, beyond its velocity limit "
                    f"{self.velocity[j]:.6g} rad/s")
        a = np.diff(v, axis=0) / self.Ts
        bad = np.abs(a[max(0, k - 2):]) > self.acceleration * tol
        if bad.any():
            i, j = (int(x) for x in np.argwhere(bad)[0])
            i0 = max(0, k - 2) + i
            return (f"joint {self.names[j]!r} at sample {first_sample + i0 - k + 1} would "
                    f"accelerate at {a[i0, j]:.6g} rad/s^2, beyond its acceleration limit "
                    f"{self.acceleration[j]:.6g} rad/s^2 ({self.source})")
        return None


class OutlierGate:
    """Leave out what cannot be trusted: single jumps held back, lasting steps accepted.

    The prediction for the error of stream knot ``s`` (via-point ``i``) is the last
    trusted error of via-point ``i`` minus what the control points sent since have moved
    that via-point (``commanded(s) - commanded(s_ref)``): the learning's own effect is
    not a jump. The gate is ``position_m`` / ``rotation_rad`` plus ``relative`` times that
    predicted change (a large correction is predicted less exactly). A via-point with no
    trusted error yet (the first cycle) is predicted from the last two trusted errors along
    the path, extrapolated linearly (the errors are smooth along the path), with the gate
    ``spatial`` times the larger of the gate and the extrapolated change (a coarsely
    sampled path varies more from one via-point to the next); with fewer than two trusted
    errors, or none within ``reach`` via-points, it is taken as it is (there is nothing
    to compare it with).

    A jump beyond the gate (position and rotation scaled by their own gates, norm > 1) is
    held back. ``persist`` such jumps in a row, in the same direction (cosine >=
    ``min_alignment``), are a lasting step: the gate reports it, takes the mean jump as
    the new level for every via-point and accepts the confirming measurement; the ones
    before it stay left out. Missing measurements neither confirm nor break a run (the
    rule of :class:`vision_rc.core.StepDetector`).
    """

    def __init__(self, position_m: float, rotation_rad: float, persist: int = 4,
                 min_alignment: float = 0.8, *, relative: float = 0.5, spatial: float = 3.0,
                 reach: int = 3) -> None:
        self.scale = np.array([position_m] * 3 + [rotation_rad] * 3)
        self.persist = persist
        self.min_alignment = min_alignment
        self.relative, self.spatial, self.reach = relative, spatial, reach
        self._ref: dict[int, tuple[FloatArray, FloatArray]] = {}  # via -> (error, commanded)
        self._trail: list[tuple[int, FloatArray]] = []  # (stream, error), last two trusted
        self._run: list[tuple[int, int, FloatArray]] = []

    @property
    def trail(self) -> list[tuple[int, FloatArray]]:
        """The last two trusted errors, ``[(stream, error), ...]``, oldest first."""
        return list(self._trail)

    def _gate(self, change: FloatArray) -> FloatArray:
        pos = np.linalg.norm(change[:3]) * self.relative
        rot = np.linalg.norm(change[3:]) * self.relative
        gate: FloatArray = self.scale + np.array([pos] * 3 + [rot] * 3)
        return gate

    def predict(self, via_index: int, commanded: FloatArray, stream: int
                ) -> tuple[FloatArray, FloatArray] | None:
        """``(predicted error, gate)`` of via-point ``via_index`` at ``stream`` from the
        trusted errors alone, or None when there is nothing to predict it from."""
        ref = self._ref.get(via_index)
        if ref is not None:
            change = commanded - ref[1]
            return ref[0] - change, self._gate(change)
        if len(self._trail) > 1 and stream - self._trail[-1][0] <= self.reach:
            (s0, e0), (s1, e1) = self._trail
            slope = (e1 - e0) / (s1 - s0)
            predicted = e1 + slope * (stream - s1)
            # as rough as the path is sampled: the gate opens with the last difference
            rough = np.abs(slope) * (stream - s1)
            trend = np.array([np.linalg.norm(rough[:3])] * 3 + [np.linalg.norm(rough[3:])] * 3)
            return predicted, self.spatial * np.maximum(self.scale, trend)
        return None

    def check(self, cycle: int, via_index: int, error: FloatArray, commanded: FloatArray,
              stream: int | None = None) -> tuple[str, StepEvent | None]:
        """``("used" | "held", step event or None)`` for one accepted measurement."""
        s = stream if stream is not None else via_index
        prediction = self.predict(via_index, commanded, s)
        if prediction is None:
            self._trust(via_index, error, commanded, s)
            return "used", None
        predicted, gate = prediction
        jump = error - predicted
        scaled = jump / gate
        size = float(np.linalg.norm(scaled))
        if size <= 1.0:
            self._run.clear()
            self._trust(via_index, error, commanded, s)
            return "used", None
        if self._run:
            mean = np.mean([j for _, _, j in self._run], axis=0) / self.scale
            unit = jump / self.scale
            cos = float(unit @ mean) / (float(np.linalg.norm(unit))
                                        * float(np.linalg.norm(mean)) + 1e-300)
            if cos < self.min_alignment:
                self._run.clear()
        self._run.append((cycle, via_index, jump))
        if len(self._run) < self.persist:
            return "held", None
        step = np.mean([j for _, _, j in self._run], axis=0)
        event = StepEvent(self._run[0][0], self._run[0][1], step)
        self._ref = {k: (e + step, c) for k, (e, c) in self._ref.items()}
        self._trail = []
        self._run.clear()
        self._trust(via_index, error, commanded, s)
        return "used", event

    def _trust(self, via_index: int, error: FloatArray, commanded: FloatArray,
               stream: int) -> None:
        self._ref[via_index] = (error.copy(), commanded.copy())
        self._trail = [*self._trail[-1:], (stream, error.copy())]


class WorkspaceRC:
    """The rc's state and arithmetic; the service loop in :func:`run` drives it."""

    def __init__(self, launch: LaunchFile) -> None:
        from vision_rc.kinematics import RobotModel

        cfg = launch.cell_config
        self.launch = launch
        self.schedule = launch.schedule
        self.task = launch.task()
        self.n, self.N, self.degree, self.r = cfg.n, cfg.N, cfg.degree, cfg.r
        self.Ts, self.Ts_ns = cfg.Ts, self.schedule.Ts_ns
        self.kp = cfg.kp
        self.robot = RobotModel(cfg.urdf, cfg.flange_link)
        home = cfg.home if cfg.home is not None else np.zeros(self.robot.nq)
        self.home = self.robot.check_q(home, "home")
        self.marker_T_flange = invert(self.task.flange_T_marker)
        self.rc = BSplineRC(self.task.base_vectors, cfg.degree, cfg.kp * np.eye(6), cfg.r,
                             seam="continuous")
        self.gen = BSplineGenerator.periodic_start(self.rc.nominal_control_points, cfg.N,
                                                   cfg.degree)  # replaced in start()
        self.ik: Any = None
        self.q_last = self.home.copy()
        self.j = 0  # next cyclic control point (stream index)
        self.resolved: set[int] = set()
        self.used: Counter[int] = Counter()
        self.rejected: Counter[int] = Counter()
        self.missing: Counter[int] = Counter()
        self.refused: Counter[str] = Counter()
        self.rejected_reasons: dict[int, Counter[str]] = defaultdict(Counter)
        self.health = "ok"
        self.learning = True  # False while the tracker is lost (liveliness)
        self.timing: defaultdict[str, float] = defaultdict(float)
        self.completed = -1  # the last cycle whose errors are all in (or given up on)
        self.last_desired: FloatArray = np.eye(4)
        # ---- safety
        safety: RcSafety = launch.safety
        self.safety = safety
        self.deviation = DeviationLimit.workspace(safety.max_deviation_m,
                                                  safety.max_deviation_rad)
        self.limits = SetpointLimits(self.robot, self.Ts, safety.joint_acceleration_limit,
                                     self.home)
        self.guard = DivergenceGuard(patience=safety.divergence_patience)
        self.gate = OutlierGate(safety.gate_position_m, safety.gate_rotation_rad,
                                safety.step_persist)
        self.fault: str | None = None  # latched: the robot holds q_safe from then on
        self.q_sent: FloatArray | None = None  # the last setpoints sent (>= 2 samples)
        self.sent: dict[int, FloatArray] = {}  # stream index -> control point handed out
        self.taps = fir_coefficients(cfg.degree)[1:]  # via i = sum taps[k] p[i + h - k]
        self.bounded: Counter[int] = Counter()
        self.held: Counter[int] = Counter()
        self.ignored: Counter[int] = Counter()
        self.off_path: Counter[int] = Counter()  # of the ignored: measured off the path
        self.filled: Counter[int] = Counter()
        self.unfilled: list[int] = []  # stream knots with nothing to predict them from yet
        self.steps: list[StepEvent] = []
        self.frozen_reason = ""
        self.cycle_errors: defaultdict[int, list[float]] = defaultdict(list)
        self.report: dict[str, list[Any]] = {"used": [], "held": [], "ignored": [],
                                             "filled": [], "events": []}
        #: chunks handed out: (start sample, setpoints, wire bytes, monotonic time sent)
        self.history: deque[SentChunk] = deque(maxlen=2 * self.n + 8)
        self.sent_end = 0  # the first sample after every chunk handed out
        self.untrusted: list[tuple[int, int]] = []  # [from, to) samples off the path
        #: where the re-entry sent last starts moving (sample); None: none pending
        self.reentry_from: int | None = None
        self.learning_enabled = safety.learning  # False: apply control points as they are
        self.learned_from: str | None = None
        if safety.learned is not None:
            self.load(safety.learned)

    # ------------------------------------------------------------------- errors

    def take(self, payload: bytes) -> None:
        """One ``tracker/error`` message: observed, or left out / refused with a reason."""
        try:
            e = msg.PoseError.decode(payload)
        except DecodeError as exc:
            self._refuse("decode", str(exc))
            return
        if not 0 <= e.via_index < self.n:
            self._refuse("via_index", f"via index {e.via_index}; the path has {self.n}")
            return
        s = e.cycle * self.n + e.via_index
        expected = self.schedule.via_sample(e.cycle, e.via_index) * self.Ts_ns
        if e.stamp_ns != expected:
            self._refuse("stamp", f"(cycle {e.cycle}, via {e.via_index}) stamped "
                         f"{e.stamp_ns} ns; that via-point is at {expected} ns")
            return
        if s in self.resolved:
            self._refuse("repeated_or_late", f"(cycle {e.cycle}, via {e.via_index}) already "
                         "used, refused or given up on")
            return
        if s >= self.j:
            self._refuse("future", f"(cycle {e.cycle}, via {e.via_index}) is from the future")
            return
        if self.untrusted and self._untrusted(e.cycle, e.via_index):
            # measured while the robot held or returned to the path after an underrun
            self.resolved.add(s)
            self.ignored[e.cycle] += 1
            self.off_path[e.cycle] += 1
            self.report["ignored"].append([e.cycle, e.via_index])
            self._fill(s)
            return
        if not e.accepted:
            self.resolved.add(s)
            self.rejected[e.cycle] += 1
            self.rejected_reasons[e.cycle][e.reason or "unknown"] += 1
            self._fill(s)
            return
        key = [e.cycle, e.via_index]
        verdict, step = self.gate.check(e.cycle, e.via_index, e.error, self.commanded(s), s)
        if step is not None:
            self.steps.append(step)
            text = (f"lasting step in the via-point errors from (cycle {step.cycle}, via "
                    f"{step.via_index}): {np.round(step.step[:3] * 1e3, 2).tolist()} mm, "
                    f"{np.round(np.degrees(step.step[3:]), 3).tolist()} deg (camera or "
                    "fixture moved?); accepted as the new level")
            log.warning("%s", text)
            self.report["events"].append(text)
        if verdict == "held":
            self.resolved.add(s)
            self.held[e.cycle] += 1
            self.report["held"].append(key)
            log.info("(cycle %d, via %d) held back: its error jumps beyond the outlier gate",
                     e.cycle, e.via_index)
            self._fill(s)
            return
        self.cycle_errors[e.cycle].append(float(np.linalg.norm(e.error[:3])))
        if not self.learning_on:
            self.resolved.add(s)
            self.ignored[e.cycle] += 1
            self.report["ignored"].append(key)
            return
        try:
            self.rc.observe(e.cycle, e.via_index, e.error)
        except ValueError as exc:
            self._refuse("core", str(exc))
            self.resolved.add(s)
            return
        self.resolved.add(s)
        self.used[e.cycle] += 1
        self.report["used"].append(key)
        if self.unfilled:
            self._interpolate(s, e.error)

    def _fill(self, s: int) -> None:
        """A via-point without a trusted error: its term in eq. (20) from the prediction of
        the trusted ones (see :class:`OutlierGate`), never from what was left out.

        Leaving the term out of ``H e`` would act as a zero error there, and the centre tap
        of ``H`` is about 1.7 (degree 3, r = 4): a missing centre pulls its control point
        the wrong way by 0.7 e. With nothing trusted to predict it from, it stays out.
        """
        via = s % self.n
        if not self.learning_on:
            return
        prediction = self.gate.predict(via, self.commanded(s), s)
        if prediction is None:
            self.unfilled.append(s)  # interpolated once the next trusted error is in
            return
        self._observe_fill(s, prediction[0])

    def _interpolate(self, s: int, error: FloatArray) -> None:
        """Fill the via-points before ``s`` that had nothing to be predicted from (a run of
        missing ones longer than the gate's reach) from the trusted errors on both sides,
        linearly. Their corrections come late; the core applies them on the next pass."""
        pending = [p for p in self.unfilled if p < s]
        self.unfilled = [p for p in self.unfilled if p > s]
        trail = self.gate.trail
        before = trail[0] if len(trail) == 2 and trail[0][0] < min(pending, default=s) else None
        for p in pending:
            if s - p > MAX_INTERPOLATION or not self.learning_on:
                continue
            if before is None:
                estimate = error.copy()
            else:
                s0, e0 = before
                estimate = e0 + (error - e0) * (p - s0) / (s - s0)
            self._observe_fill(p, estimate)

    def _observe_fill(self, s: int, estimate: FloatArray) -> None:
        cycle, via = divmod(s, self.n)
        try:
            self.rc.observe(cycle, via, estimate)
        except ValueError as exc:
            log.info("(cycle %d, via %d) not filled: %s", cycle, via, exc)
            return
        self.filled[cycle] += 1
        self.report["filled"].append([cycle, via, *estimate.tolist()])  # exact (repr)

    @property
    def learning_on(self) -> bool:
        """Whether an accepted, trusted error may go into the update now."""
        return (self.learning and self.learning_enabled and not self.guard.frozen
                and self.fault is None)

    def commanded(self, stream: int) -> FloatArray:
        """The via-point the control points handed out around ``stream`` put the spline at."""
        h = len(self.taps) // 2
        points = [self.sent.get(stream + h - k) for k in range(len(self.taps))]
        if any(p is None for p in points):
            nominal: FloatArray = self.rc.via_points[stream % self.n].copy()
            return nominal
        via: FloatArray = np.sum([w * p for w, p in zip(self.taps, points, strict=True)],
                                 axis=0)
        return via

    # ------------------------------------------------------------------- safety

    def load(self, path: Any) -> None:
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
                 learned.cycles_trained, "on" if self.learning_enabled else "off")

    def learned(self) -> LearnedControlPoints:
        """The control points of the last cycle handed out, by via index."""
        first = max(0, self.j - self.n)
        points = self.rc.control_points
        for s in range(first, self.j):
            if s in self.sent:
                points[s % self.n] = self.sent[s]
        cfg = self.launch.cell_config
        return LearnedControlPoints(
            points, self.task.base_vectors, self.degree, cfg.T, "workspace",
            max(0, self.completed + 1),
            {"launch_file": str(self.launch.path), "seed": self.launch.seed, "kp": self.kp,
             "guard_frozen": self.guard.frozen, "fault": self.fault or "",
             "learned_from": self.learned_from or ""})

    def end_cycle(self, cycle: int) -> None:
        """The divergence guard after ``cycle``'s errors are all in (or given up on)."""
        errors = self.cycle_errors.pop(cycle, [])
        if not errors or not self.learning_on:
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
            self.report["events"].append(f"divergence guard: {decision.reason}")

    def _bound(self, index: int, point: FloatArray, stream: int) -> FloatArray:
        bounded, hit = self.deviation.clamp(point[None], self.rc.nominal_control_points[index:
                                                                                        index + 1])
        if hit[0]:
            self.rc.set_control_point(index, bounded[0])
            cycle = stream // self.n
            if not self.bounded[cycle]:
                text = (f"control point {index} of cycle {cycle} bounded to "
                        f"{self.safety.max_deviation_m * 1e3:g} mm / "
                        f"{np.degrees(self.safety.max_deviation_rad):g} deg from nominal")
                log.warning("%s (further ones this cycle are counted)", text)
                self.report["events"].append(text)
            self.bounded[cycle] += 1
        self.sent[stream] = bounded[0]
        for old in [k for k in self.sent if k < stream - 2 * self.n]:
            del self.sent[old]
        return np.asarray(bounded[0], dtype=np.float64)

    def _raise_fault(self, kind: str, detail: str) -> None:
        if self.fault is None:
            self.fault = f"fault:{kind}"
            self.health = self.fault
            text = f"{kind}: {detail}; holding the last safe setpoint, learning stopped"
            log.error("%s", text)
            self.report["events"].append(text)

    def _stop(self, length: int) -> FloatArray:
        """``length`` setpoints that brake every joint from its last setpoint velocity at
        half its acceleration limit, then hold (the last safe reference, reached without
        a velocity step)."""
        assert self.q_sent is not None
        q = self.q_sent[-1].copy()
        v = (self.q_sent[-1] - self.q_sent[-2]) / self.Ts if len(self.q_sent) > 1 else 0 * q
        dv = 0.5 * self.limits.acceleration * self.Ts
        out = np.empty((length, len(q)))
        for k in range(length):
            v = np.sign(v) * np.maximum(np.abs(v) - dv, 0.0)
            q = q + v * self.Ts
            out[k] = q
        return out

    def _safe(self, q: FloatArray, first_sample: int) -> FloatArray:
        """``q`` if it keeps every joint limit, else (a latched fault) a hold chunk."""
        if self.fault is None and self.q_sent is not None:
            why = self.limits.violation(q, self.q_sent, first_sample)
            if why is not None:
                self._raise_fault("joint_limits", f"setpoint chunk refused: {why}")
        if self.fault is not None and self.q_sent is not None:
            q = self._stop(len(q))
        self.q_sent = np.vstack([self.q_sent, q])[-2:] if self.q_sent is not None else q[-2:]
        return q

    def _refuse(self, reason: str, detail: str) -> None:
        self.refused[reason] += 1
        log.warning("tracker/error refused (%s): %s", reason, detail)

    def needed(self) -> list[int]:
        """Stream knots whose errors eq. (20) needs before control point ``j``."""
        last = self.j - self.n + self.r
        first = max(0, self.j - self.n - self.r)
        return [s for s in range(first, last + 1) if s not in self.resolved]

    def give_up(self, streams: Sequence[int]) -> None:
        for s in streams:
            self.resolved.add(s)
            self.missing[s // self.n] += 1
            self._fill(s)
        if streams:
            log.warning("errors of stream knots %s never came: left out", list(streams))

    # ------------------------------------------------------------------- setpoints

    def _poses(self, samples: FloatArray) -> FloatArray:
        return self.task.pose_from_vector(samples) @ self.marker_T_flange

    def _ik_chunk(self, flange: FloatArray) -> FloatArray:
        out = np.empty((len(flange), self.robot.nq))
        if self.fault is not None:
            out[:] = self.q_last
            return out
        for k, target in enumerate(flange):
            try:
                self.q_last = self.ik.step(target)
            except UnreachableError as exc:
                self._raise_fault("unreachable", f"IK: {exc}")
                out[:] = self.q_last  # replaced by a stop in _safe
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
        points.append(self._bound(0, first, 0))
        sample_blocks = [self.gen.push(p) for p in points]
        flange0 = self._poses(sample_blocks[0][:1])[0]
        try:
            q_start = solve_ik(self.robot, flange0, self.home)
        except UnreachableError as exc:
            raise ConfigError(f"the start of the path is unreachable from home: {exc}") from exc
        self.ik = StreamingIK(self.robot, q_start, self.Ts)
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
        q = _quintic(self.home, total, q_path, self.Ts)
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
        knot, q = self._path_chunk()
        t0 = time.perf_counter()
        chunk = self._safe(q, knot * self.N)
        self.timing["ik"] += time.perf_counter() - t0
        return knot, chunk

    def _close_cycle(self) -> None:
        """Before control point ``j``: a cycle whose errors are all in (or given up on) ends."""
        last = self.j - self.n + self.r  # the last error this control point needed
        if last >= 0 and (last + 1) % self.n == 0:
            done = last // self.n
            self.completed = done
            log.info("cycle %d: %d errors used, %d refused by the tracker %s, %d missing, %d "
                     "held back by the outlier gate, %d while learning was off, %d off the "
                     "path (re-entry), %d filled from the trusted ones; %d control points "
                     "bounded", done, self.used[done], self.rejected[done],
                     dict(self.rejected_reasons[done]), self.missing[done], self.held[done],
                     self.ignored[done] - self.off_path[done], self.off_path[done],
                     self.filled[done], self.bounded[done])
            self.end_cycle(done)

    def _path_chunk(self) -> tuple[int, FloatArray]:
        """The joint setpoints of control point ``j`` (not yet checked against the limits)."""
        self._close_cycle()
        t0 = time.perf_counter()
        index = self.rc.next_index
        point = self._bound(index, self.rc.next_control_point(), self.j)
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

    # ------------------------------------------------------------------- re-entry

    def remember(self, start_sample: int, q: FloatArray, payload: bytes) -> None:
        """Keep a chunk handed to the sim: what it holds after an underrun, what to resend."""
        self.history.append(SentChunk(start_sample, q, payload, time.monotonic()))
        self.sent_end = max(self.sent_end, start_sample + len(q))

    def _setpoint_at(self, sample: int) -> FloatArray | None:
        for c in reversed(self.history):
            if c.start <= sample < c.start + len(c.q):
                return np.asarray(c.q[sample - c.start], dtype=np.float64)
        return None

    def reenter(self, status: msg.SimStatus, move_from: int
                ) -> list[tuple[int, FloatArray]]:
        """Bring the robot back to the path after a realtime underrun.

        The sim holds the setpoint of ``status.buffer_end - 1`` and the path's clock has
        run on. Returns ``[(start sample, q), ...]``: a chunk that holds that setpoint up to
        ``move_from`` and then moves on a quintic that arrives at the path at the start of
        a later knot with the path's velocity and acceleration (the lead-in's rule: within
        :data:`LEAD_IN_SPEED` of the velocity limits and within the acceleration limits),
        then the path from that knot on. Path knots the robot cannot be back on in time are
        skipped (generated, so the generator and the IK stay continuous, never sent). The
        via-points from the hold to one knot after the return are measured off the path:
        their errors are left out (filled from the trusted ones, as missing ones are).
        With no feasible return within two cycles, or an unknown held setpoint, the rc
        faults and the robot keeps holding.
        """
        N = self.N
        self.reentry_from = None
        hold_from = status.buffer_end
        q_hold = self._setpoint_at(hold_from - 1)
        if q_hold is None:
            self._raise_fault("reentry", f"the sim holds the setpoint of sample {hold_from - 1}"
                              ", which this rc no longer knows")
            return []
        first = max(hold_from, status.sample)  # the sim takes it from where its clock is
        move_from = max(move_from, first)
        rest = np.vstack([q_hold, q_hold])
        for _ in range(2 * self.n):
            knot, q = self._path_chunk()
            total = knot * N - move_from
            if total < N or self.fault is not None:
                continue
            ramp = _quintic(q_hold, total, q, self.Ts)
            chunk = np.vstack([np.tile(q_hold, (move_from - first, 1)), ramp])
            fast = np.abs(np.diff(np.vstack([chunk, q[:1]]), axis=0)) / self.Ts
            if np.any(fast > LEAD_IN_SPEED * self.limits.velocity):
                continue
            if self.limits.violation(np.vstack([chunk, q]), rest, first) is not None:
                continue
            self.q_sent = chunk[-2:].copy()
            q = self._safe(q, knot * N)
            self.untrusted = [w for w in self.untrusted if not w[0] <= hold_from < w[1]]
            self.untrusted.append((hold_from, (knot + 1) * N))
            self.reentry_from = move_from
            text = (f"sim underrun: the robot holds from sample {hold_from}; re-entry from the "
                    f"held setpoint at sample {move_from}, back on the path at knot {knot} "
                    f"(sample {knot * N}); errors of the via-points in samples "
                    f"[{hold_from}, {(knot + 1) * N}) are left out")
            log.warning("%s", text)
            self.report["events"].append(text)
            return [(first, chunk), (knot * N, q)]
        if self.fault is None:
            self._raise_fault("reentry", f"no return to the path within {2 * self.n} knots "
                              "keeps the joint limits")
        return []

    def hold_seen(self, hold_from: int) -> None:
        """The sim says it holds from ``hold_from``: nothing measured from there on is
        trusted until a re-entry says when the robot is back on the path."""
        if not any(lo <= hold_from < hi for lo, hi in self.untrusted):
            self.untrusted.append((hold_from, _OPEN))

    def hold_ended(self, sample: int) -> None:
        """The sim follows setpoints again at ``sample`` without a re-entry of this rc (it
        took a chunk that started at its held setpoint): trusted again a knot later. Past
        the start of a re-entry's motion, that re-entry is done."""
        self.untrusted = [(lo, hi if hi != _OPEN else sample + self.N)
                          for lo, hi in self.untrusted]
        if self.reentry_from is not None and sample >= self.reentry_from:
            self.reentry_from = None

    def _untrusted(self, cycle: int, via_index: int) -> bool:
        sample = self.schedule.via_sample(cycle, via_index)
        return any(lo <= sample < hi for lo, hi in self.untrusted)

    def status_messages(self) -> list[str]:
        """What went into the update since the last status, as JSON texts (then cleared).

        One text normally; more when the lists would not fit the 2000 characters of the
        status message (nothing is dropped: each goes out in its own ``rc/status``).
        """
        report = {k: v for k, v in self.report.items() if v}
        for k in self.report:
            self.report[k] = []
        head: dict[str, Any] = {}
        if self.fault is not None:
            head["fault"] = self.fault
        if self.guard.frozen:
            head["frozen"] = self.frozen_reason or "divergence guard"
        if not self.learning_enabled:
            head["learning"] = "off (learned control points applied as they are)"
        out: list[str] = []
        events = [e[:400] for e in report.pop("events", [])]
        while events or report or not out:
            part = dict(head)
            if events:
                part["events"] = events[:2]
                events = events[2:]
            for k in list(report):
                size = 8 if k == "filled" else 40  # [c, v, 6 values] or [c, v]
                part[k], report[k] = report[k][:size], report[k][size:]
                if not report[k]:
                    del report[k]
            out.append(json.dumps(part, separators=(",", ":")))
        return out

    @property
    def cycle(self) -> int:
        """The cycle of the last control point handed out."""
        return max(0, self.j - 1) // self.n


def _quintic(q0: FloatArray, total: int, q_path: FloatArray, Ts: float) -> FloatArray:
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


def _chunk_message(rc: WorkspaceRC, start: int, q: FloatArray, path: bool = True) -> bytes:
    """``path=False``: a chunk that is not a knot span of the path (a re-entry), cycle -1."""
    knot = start // rc.N
    first = rc.schedule.first_cyclic_knot
    cycle = (knot - first) // rc.n if path and knot >= first else -1
    return msg.SetpointChunk(start, rc.Ts_ns, q, cycle, knot).encode()


def run(launch: LaunchFile, transport: Transport, stop: threading.Event, *,
        lookahead: int = 2, learned: Any = None, learning: bool | None = None,
        save: Any = None) -> int:
    """The service loop; ``learned``, ``learning`` and ``save`` override the launch
    file's ``[rc] learned``, ``learning`` and ``save_learned``."""
    changes: dict[str, Any] = {}
    if learned is not None:
        changes["learned"] = learned
    if learning is not None:
        changes["learning"] = learning
    if save is not None:
        changes["save_learned"] = save
    if changes:
        launch = dataclasses.replace(launch, safety=dataclasses.replace(launch.safety,
                                                                        **changes))
    cfg = launch.cell_config
    rc = WorkspaceRC(launch)
    errors = transport.subscribe(msg.TRACKER_ERROR)
    sim_status = transport.subscribe(msg.SIM_STATUS, latest_only=True)
    pubs = {name: transport.publisher(name) for name in (
        msg.ROBOT_SETPOINTS, msg.RC_STATUS, msg.RC_CONTROL_POINTS, msg.RC_DESIRED_POSE,
        msg.SCENE)}
    transport.declare_alive("rc")
    alive = wait_for_consumers("rc", launch, transport, stop, [pubs[msg.ROBOT_SETPOINTS]])
    if alive is None:
        return 0
    realtime = cfg.mode == "realtime"
    sim_knot = -1
    watch_tracker = any(spec.name == "tracker" for spec in launch.services)
    watch_sim = any(spec.name == "sim" for spec in launch.services)
    sim_lost = False

    def sim_gone() -> bool:
        """Whether the sim's liveliness token is gone (said once, and when it is back)."""
        nonlocal sim_lost
        gone = watch_sim and "sim" not in alive.alive()
        knot = rc.schedule.first_cyclic_knot + rc.j
        if gone and not sim_lost:
            log.warning("sim lost: setpoint streaming stopped at knot %d", knot)
            publish_status(knot * rc.N * rc.Ts_ns, knot, "fault:sim_lost")
        elif sim_lost and not gone:
            # chunks put while it was going away may be lost: resend the recent ones (the
            # sim drops what it already has and takes the rest from where it stopped)
            recent = rc.history
            log.info("sim back: streaming resumes from knot %d (%d recent chunks resent "
                     "from knot %d)", knot, len(recent),
                     recent[0].start // rc.N if recent else knot)
            for c in recent:
                pubs[msg.ROBOT_SETPOINTS].put(c.payload)
        sim_lost = gone
        return gone

    def drain() -> None:
        while (payload := errors.try_recv()) is not None:
            rc.take(payload)

    def publish_cycle_start() -> None:
        stamp = (rc.schedule.first_cyclic_knot + rc.cycle * rc.n) * rc.N * rc.Ts_ns
        points = rc.rc.control_points
        pubs[msg.RC_CONTROL_POINTS].put(msg.ControlPoints(stamp, rc.cycle, points).encode())
        pubs[msg.SCENE].put(msg.Scene(stamp, (
            msg.SceneEntity("control/base", "base", "spheres", points[:, :3]),
            msg.SceneEntity("via/base", "base", "spheres", rc.task.base_vectors[:, :3]),
        )).encode())

    def publish_status(stamp: int, knot: int, health: str | None = None) -> None:
        done = rc.completed
        for text in rc.status_messages():
            pubs[msg.RC_STATUS].put(msg.RcStatus(
                stamp, rc.cycle, knot, rc.kp, rc.degree, cfg.mode, health or rc.health,
                rc.learning_on, rc.used[done], rc.missing[done], rc.rejected[done],
                dict(rc.refused), text).encode())

    def publish(start: int, q: FloatArray, path: bool = True) -> None:
        knot = start // rc.N
        payload = _chunk_message(rc, start, q, path)
        rc.remember(start, q, payload)
        pubs[msg.ROBOT_SETPOINTS].put(payload)
        stamp = start * rc.Ts_ns
        pubs[msg.RC_DESIRED_POSE].put(msg.PoseStamped(stamp, "base", rc.last_desired).encode())
        publish_status(stamp, knot)

    publish_cycle_start()
    for knot, q in rc.start():
        publish(knot * rc.N, q)
    sim_state: msg.SimStatus | None = None
    log.info("rc streaming: n = %d, N = %d, degree %d, kp = %g I6, %s", rc.n, rc.N,
             rc.degree, rc.kp, cfg.mode)

    def sim_statuses(timeout: float = 0.0) -> Iterator[msg.SimStatus]:
        """The sim's statuses that are in (waiting up to ``timeout`` for the first);
        undecodable ones are counted and skipped."""
        while (status := (sim_status.recv(timeout=timeout) if timeout > 0
                          else sim_status.try_recv())) is not None:
            timeout = 0.0
            try:
                yield msg.SimStatus.decode(status)
            except DecodeError:
                rc.refused["sim_status_decode"] += 1

    def poll_sim(timeout: float = 0.0) -> None:
        """Lockstep: the sim's progress; a sim that says it waits for setpoints this rc
        has sent lost them in transport: they go out again (it drops what it has)."""
        nonlocal sim_knot
        for state in sim_statuses(timeout):
            sim_knot = max(sim_knot, state.knot)
            if state.message == msg.SIM_WAITING and state.buffer_end < rc.sent_end:
                # only what went out over a second ago: not a chunk still on its way
                now = time.monotonic()
                lost = [c.payload for c in rc.history
                        if c.start + len(c.q) > state.buffer_end and now - c.sent > 1.0]
                if not lost:
                    continue
                log.warning("the sim waits at sample %d for setpoints sent up to sample %d "
                            "(lost in transport): %d chunks resent", state.buffer_end,
                            rc.sent_end, len(lost))
                for payload in lost:
                    pubs[msg.ROBOT_SETPOINTS].put(payload)

    def read_sim_status() -> None:
        nonlocal sim_state, sim_knot
        for sim_state in sim_statuses():
            sim_knot = sim_state.knot
        if sim_state is not None and sim_state.health == "underrun":
            rc.hold_seen(sim_state.buffer_end)  # before any error measured while it holds
        elif sim_state is not None and sim_state.health == "ok":
            rc.hold_ended(sim_state.sample)

    while not stop.is_set():
        if realtime:
            read_sim_status()
        drain()
        if sim_gone():  # nothing goes out until the sim is back
            payload = errors.recv(timeout=0.2)
            if payload is not None:
                rc.take(payload)
            continue
        if realtime:
            read_sim_status()
            if (sim_state is not None and sim_state.health == "underrun"
                    and rc.fault is None
                    and (rc.reentry_from is None or sim_state.sample >= rc.reentry_from)):
                # the robot holds and the path has run on: no path chunk can continue the
                # stream. Once the sim's clock has passed all that was sent (nothing in
                # flight can land after the re-entry), bring it back to the path.
                if sim_state.sample >= rc.sent_end:
                    cycle_before = rc.j // rc.n
                    chunks = rc.reenter(sim_state, sim_state.sample + (lookahead + 1) * rc.N)
                    for i, (start, q) in enumerate(chunks):
                        publish(start, q, path=i > 0)
                    if rc.j // rc.n != cycle_before:
                        publish_cycle_start()
                    sim_state = None
                payload = errors.recv(timeout=0.005)
                if payload is not None:
                    rc.take(payload)
                continue
            if rc.schedule.first_cyclic_knot + rc.j > sim_knot + lookahead:
                payload = errors.recv(timeout=0.005)
                if payload is not None:
                    rc.take(payload)
                continue
        else:
            # never more than a cycle ahead of the sim: in a normal run the errors hold the
            # rc n - r - m knots ahead at most, but without a tracker nothing would, and
            # errors from a sim cycles behind would be stale when the tracker returns
            t_wait = time.perf_counter()
            while not stop.is_set():
                sim_gone()  # says so while the rc waits for a sim that is gone
                poll_sim()
                if rc.schedule.first_cyclic_knot + rc.j <= sim_knot + rc.n:
                    break
                poll_sim(timeout=0.2)
            rc.timing["waiting for the sim"] += time.perf_counter() - t_wait
            if stop.is_set():
                break
            needed = rc.needed()
            if needed:
                t_wait = time.perf_counter()
                deadline = time.monotonic() + launch.error_timeout_s
                while needed and not stop.is_set() and time.monotonic() < deadline:
                    if sim_gone():
                        break  # no frames are coming; wait for the sim, not for errors
                    if watch_tracker and "tracker" not in alive.alive():
                        # the tracker is gone (its liveliness token dropped, within the
                        # 1 s lease): nothing is coming, do not wait for it
                        if rc.learning:
                            log.warning("tracker lost: learning frozen, the robot keeps "
                                        "moving on the current control points")
                        rc.learning = False
                        break
                    if not rc.learning:
                        log.info("tracker back: learning resumes")
                        rc.learning = True
                    payload = errors.recv(timeout=0.2)
                    if payload is not None:
                        rc.take(payload)
                        drain()
                    poll_sim()  # a sim starved of lost chunks renders no frames
                    needed = rc.needed()
                rc.timing["waiting for errors"] += time.perf_counter() - t_wait
                if stop.is_set():
                    break
                if sim_lost:
                    continue  # they come once the sim is back
                rc.give_up(needed)
        if sim_gone():
            continue  # nothing goes out until the sim is back
        knot, q = rc.next_chunk()
        publish(knot * rc.N, q)
        if rc.j % rc.n == 1:
            publish_cycle_start()
    log.info("rc stopped at cycle %d knot %d; refused %s", rc.cycle,
             rc.schedule.first_cyclic_knot + rc.j, dict(rc.refused))
    log.info("safety: health %s, divergence guard %s, %d lasting steps, %d errors held back, "
             "%d control points bounded", rc.health,
             f"frozen ({rc.frozen_reason})" if rc.guard.frozen else "not triggered",
             len(rc.steps), sum(rc.held.values()), sum(rc.bounded.values()))
    if launch.safety.save_learned is not None:
        save_learned(launch.safety.save_learned, rc.learned())
        log.info("learned control points saved to %s", launch.safety.save_learned)
    t = rc.timing
    samples = max(1, (rc.j - 1) * rc.N)
    log.info("timing: generator %.2f s, IK %.2f s for %d samples (%.1f us/sample), waiting for "
             "errors %.2f s, for the sim %.2f s", t["generator"], t["ik"], samples,
             1e6 * t["ik"] / samples, t["waiting for errors"], t["waiting for the sim"])
    return 0


def _options(args: argparse.Namespace) -> dict[str, Any]:
    return {"lookahead": args.lookahead, "learned": args.learned,
            "learning": False if args.no_learning else None, "save": args.save_learned}


def main(argv: Sequence[str] | None = None) -> int:
    parser = base_parser("rc", __doc__.splitlines()[0])
    parser.add_argument("--lookahead", type=int, default=2,
                        help="realtime: knots of setpoints kept ahead of the sim")
    parser.add_argument("--learned", type=Path, metavar="PATH",
                        help="start from these learned control points (checked against the "
                             "path)")
    parser.add_argument("--no-learning", action="store_true",
                        help="apply the control points as they are, never update them")
    parser.add_argument("--save-learned", type=Path, metavar="PATH",
                        help="save the last cycle's control points here at the end")
    return serve("rc", argv, parser, run, _options)
