"""The rc's error intake: take, fill, interpolate, give up.

Errors from ``tracker/error`` are keyed by ``(cycle, via index)`` and fed to
:meth:`~vision_rc.core.BSplineRC.observe` (eq. 20 on the knot stream). A refused
measurement (the tracker's ``accepted = False``), one held back by the outlier gate, one
measured off the path or one that never came is left out, never a zero error: its term
is filled from the prediction of the trusted ones (or interpolated once the next trusted
one is in). Each error (and fill) is scaled by its via-point's learning gain
(:mod:`vision_rc.core.gain`, ``[rc] gain_schedule``) before the learning law; a lasting
step the outlier gate confirms raises the gain back to 1, the errors it held back in the
step's run are learned after all (they were the step) and the ``r`` errors before it are
revised by the step (:meth:`ErrorIntake._release`). Bad input (does not decode,
wrong stamp, repeated, out of range, late) is refused and counted by reason. What became
of each cycle's errors is its :class:`~vision_rc.services.rc.state.CycleStats`.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from vision_rc.errors import DecodeError
from vision_rc.services.rc.state import RcState
from vision_rc.wire import messages as msg
from vision_rc.wire.status import ReportList, Verdict

__all__ = ["MAX_INTERPOLATION", "ErrorIntake"]

log = logging.getLogger("vision_rc.services.rc")

FloatArray = NDArray[np.float64]

#: a run of missing via-points longer than this (knots) is not interpolated across
MAX_INTERPOLATION = 8


class ErrorIntake(RcState):
    """``tracker/error`` messages into the learning law, and what is needed next."""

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
        stats = self.stats[e.cycle]
        if self.untrusted and self.measured_off_path(e.cycle, e.via_index):
            # measured while the robot held or returned to the path after an underrun
            self.resolved.add(s)
            stats.ignored += 1
            stats.off_path += 1
            self.report.add(ReportList.IGNORED, [e.cycle, e.via_index])
            self._fill(s)
            return
        if not e.accepted:
            self.resolved.add(s)
            stats.rejected += 1
            stats.rejected_reasons[e.reason or "unknown"] += 1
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
            self.report.event(text)
            self.gain.restart()  # learn the new level at full gain again
            self._release(step.cycle * self.n + step.via_index, step.step)
        if verdict == Verdict.HELD:
            self.resolved.add(s)
            stats.held += 1
            self.report.add(ReportList.HELD, key)
            log.info("(cycle %d, via %d) held back: its error jumps beyond the outlier gate",
                     e.cycle, e.via_index)
            self.held_run.append((s, e.error.copy(), self._fill(s)))
            return
        if step is None:
            self.held_run.clear()  # a trusted error ends a run of jumps
        self.cycle_errors[e.cycle].append(float(np.linalg.norm(e.error[:3])))
        if not self.learning:
            self.resolved.add(s)
            stats.ignored += 1
            self.report.add(ReportList.IGNORED, key)
            return
        restarts = self.gain.restarts
        k = self.gain.observe(e.cycle, e.via_index, e.error)
        if self.gain.restarts != restarts:
            text = (f"the via-point errors changed from (cycle {e.cycle}, via {e.via_index}) "
                    "on: learning gain back to 1")
            log.warning("%s", text)
            self.report.event(text)
        try:
            self.rc.observe(e.cycle, e.via_index, k * e.error)
        except ValueError as exc:
            self._refuse("core", str(exc))
            self.resolved.add(s)
            return
        self.resolved.add(s)
        stats.used += 1
        self.report.add(ReportList.USED, key)
        if self.unfilled:
            self._interpolate(s, e.error)

    def _release(self, first: int, step: FloatArray) -> None:
        """A lasting step is confirmed: the errors held back in its run (from stream knot
        ``first`` on) were the step itself, not outliers. Each is learned after all, at the
        restarted gain, in place of the term filled in for it
        (:meth:`~vision_rc.core.BSplineRC.revise`, for the control points not handed out
        yet): the via-points the step reached first are then not learned a cycle late.

        The ``r`` errors before ``first`` are revised by the ``step`` too. Eq. (20) mixes
        them into the control points of the via-points just after the step, which need
        the step's correction; left as measured (without it) those via-points come out
        short next cycle, and that shortfall is learned from them again while the errors
        of the cycle's later via-points bring the missing share as well: counted twice,
        they overshoot a cycle later (via-point 0 by 1.2 mm after a bump at the cycle
        seam). Only control points not handed out yet are changed, and those shape
        via-points after the step."""
        held, self.held_run = self.held_run, []
        if not self.learning:  # nothing was filled in, nothing is learned
            return
        for s, error, filled in held:
            cycle, via = divmod(s, self.n)
            if s < first:
                continue
            target = self.gain.gain(via) * error
            change = target if filled is None else target - filled
            try:
                if filled is None:  # nothing was filled in: it waited to be interpolated
                    if s not in self.unfilled:
                        continue
                    self.unfilled.remove(s)
                    self.rc.observe(cycle, via, change)
                else:
                    self.rc.revise(cycle, via, change)
            except ValueError as exc:
                log.info("(cycle %d, via %d) held back, not released: %s", cycle, via, exc)
                continue
            stats = self.stats[cycle]
            stats.held -= 1
            stats.used += 1
            stats.released += 1
            stats.filled -= filled is not None
            self.report.add(ReportList.RELEASED, [cycle, via, *change.tolist()])  # exact
            log.info("(cycle %d, via %d) held back, released: the step's own measurement",
                     cycle, via)
        for s in range(max(0, first - self.r), first):
            cycle, via = divmod(s, self.n)
            change = self.gain.gain(via) * step
            try:
                self.rc.revise(cycle, via, change)
            except ValueError as exc:  # never observed, or too old: nothing to revise
                log.info("(cycle %d, via %d) before the step, not revised: %s", cycle, via,
                         exc)
                continue
            self.report.add(ReportList.REVISED, [cycle, via, *change.tolist()])  # exact
        log.info("the %d errors before the step revised by it (eq. 20 mixes them into the "
                 "via-points after it)", min(self.r, first))

    def _fill(self, s: int) -> FloatArray | None:
        """A via-point without a trusted error: its term in eq. (20) from the prediction of
        the trusted ones (see :class:`~vision_rc.services.rc.gate.OutlierGate`), never from
        what was left out.

        Leaving the term out of ``H e`` would act as a zero error there, and the centre tap
        of ``H`` is about 1.7 (degree 3, r = 4): a missing centre pulls its control point
        the wrong way by 0.7 e. With nothing trusted to predict it from, it stays out.
        """
        via = s % self.n
        if not self.learning:
            return None
        prediction = self.gate.predict(via, self.commanded(s), s)
        if prediction is None:
            self.unfilled.append(s)  # interpolated once the next trusted error is in
            return None
        return self._observe_fill(s, prediction[0])

    def _interpolate(self, s: int, error: FloatArray) -> None:
        """Fill the via-points before ``s`` that had nothing to be predicted from (a run of
        missing ones longer than the gate's reach) from the trusted errors on both sides,
        linearly. Their corrections come late; the core applies them on the next pass."""
        pending = [p for p in self.unfilled if p < s]
        self.unfilled = [p for p in self.unfilled if p > s]
        trail = self.gate.trail
        before = trail[0] if len(trail) == 2 and trail[0][0] < min(pending, default=s) else None
        for p in pending:
            if s - p > MAX_INTERPOLATION or not self.learning:
                continue
            if before is None:
                estimate = error.copy()
            else:
                s0, e0 = before
                estimate = e0 + (error - e0) * (p - s0) / (s - s0)
            self._observe_fill(p, estimate)

    def _observe_fill(self, s: int, estimate: FloatArray) -> FloatArray | None:
        """Observe ``estimate`` for stream knot ``s`` at its gain; what was observed."""
        cycle, via = divmod(s, self.n)
        observed = self.gain.gain(via) * estimate
        try:
            self.rc.observe(cycle, via, observed)
        except ValueError as exc:
            log.info("(cycle %d, via %d) not filled: %s", cycle, via, exc)
            return None
        self.stats[cycle].filled += 1
        self.report.add(ReportList.FILLED, [cycle, via, *estimate.tolist()])  # exact (repr)
        return observed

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
            self.stats[s // self.n].missing += 1
            self._fill(s)
        if streams:
            log.warning("errors of stream knots %s never came: left out", list(streams))
