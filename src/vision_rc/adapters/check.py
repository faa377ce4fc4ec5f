"""The conformance run against a live robot adapter (contract v2, docs/robot-adapter.md).

:class:`Conformance` drives one adapter through the contract's checks with a
:class:`~vision_rc.adapters.probe.Probe` on the cell's transport and returns one
:class:`~vision_rc.adapters.probe.Row` per check; ``vision-rc adapter check``
(:mod:`vision_rc.apps.adapter`) prints them.
"""

from __future__ import annotations

import itertools
import math
import time
from collections.abc import Callable, Mapping

import numpy as np
from numpy.typing import NDArray

from vision_rc.adapters.contract import (
    MIN_JOINT_STATE_RATE_HZ,
    ROBOT_TOKEN,
    STATUS_HEARTBEAT_S,
    Refusal,
)
from vision_rc.adapters.probe import (
    DEGREES_PER_RAD,
    MOVE_RAD,
    MOVE_S,
    PREFIX_S,
    TAIL_S,
    WATCH_S,
    Check,
    NotReady,
    Outcome,
    Probe,
    Row,
    _Sent,
)
from vision_rc.kinematics import RobotModel
from vision_rc.wire import messages as msg
from vision_rc.wire.auth import SECRET_ENV, ChunkSigner, RunSecret
from vision_rc.wire.status import Health, Mode

__all__ = ["Conformance"]

FloatArray = NDArray[np.float64]


class Conformance:
    """One conformance run: :meth:`run` returns the rows of the table."""

    def __init__(self, probe: Probe, model: RobotModel, Ts_ns: int, knot_samples: int,
                 home: FloatArray | None, mode: Mode, *, tolerance: float = 0.03,
                 timeout: float = 10.0, startup_timeout: float = 60.0, token: str = ROBOT_TOKEN,
                 joint: int | None = None, secret: RunSecret | None = None) -> None:
        self.probe, self.model, self.Ts_ns, self.home, self.mode = probe, model, Ts_ns, home, mode
        self.tolerance, self.timeout, self.startup_timeout = tolerance, timeout, startup_timeout
        self.token = token
        #: signs every chunk with the adapter's run secret; None: unsigned (``--insecure``)
        self.signer = ChunkSigner(secret) if secret is not None else None
        self.secret = secret
        self.Ts = Ts_ns * 1e-9
        self.N = knot_samples
        lim = model.limits
        self.joint = joint if joint is not None else int(np.argmax(lim.upper - lim.lower))
        self.sent: list[_Sent] = []
        self.rows: list[Row] = []
        self.q0 = np.zeros(model.nq)
        self.stamps_ok = True
        self.holds = True  # whether the robot held on an underrun: then a refusal is judged

    # ------------------------------------------------------------------ helpers

    def _row(self, check: Check, ok: bool, measured: str, expected: str) -> bool:
        self.rows.append(Row(check, Outcome.PASS if ok else Outcome.FAIL, measured, expected))
        return ok

    def _skip(self, check: Check, why: str, expected: str = "") -> None:
        self.rows.append(Row(check, Outcome.SKIP, why, expected))

    def _samples(self, seconds: float) -> int:
        return max(1, round(seconds / self.Ts))

    def _last_row(self) -> FloatArray:
        return self.sent[-1].rows[-1] if self.sent else self.q0

    def setpoint_at(self, k: int) -> FloatArray:
        """The setpoint the adapter applied at sample ``k`` (holding past a chunk's end)."""
        for c in reversed(self.sent):
            if c.start <= k:
                row: FloatArray = c.rows[min(k - c.start, len(c.rows) - 1)]
                return row
        return self.q0

    def _next_start(self) -> int:
        s = self.probe.latest()
        return 0 if s is None else max(s.buffer_end, s.sample)

    def _refused(self) -> dict[str, int]:
        s = self.probe.latest()
        return dict(s.refused) if s is not None else {}

    def _send(self, rows: FloatArray, start: int | None = None,
              period_ns: int | None = None, signer: ChunkSigner | None = None
              ) -> tuple[int, int]:
        """Put one chunk (signed by ``signer``, else by the check's own signer, if any);
        returns (start, index of the first status after it)."""
        with self.probe.cond:
            seen = len(self.probe.statuses)
        start = self._next_start() if start is None else start
        chunk = msg.SetpointChunk(start, period_ns or self.Ts_ns, np.asarray(rows, dtype=float))
        signer = signer or self.signer
        self.probe.setpoints.put(signer.sign(chunk) if signer is not None else chunk.encode())
        return start, seen

    def _await_chunk(self, start: int, rows: FloatArray, seen: int,
                     before: dict[str, int]) -> tuple[bool, str]:
        """Wait for the status that says the chunk is buffered, or that it was refused."""
        end = start + len(rows)
        new = self.probe.statuses

        def answered() -> bool:
            return any(s.buffer_end >= end or _grew(before, s.refused) for s in new[seen:])

        t0 = time.monotonic()
        if not self.probe.wait(answered, self.timeout):
            return False, (f"no sim/status with buffer_end >= {end} after {self.timeout:.0f} s "
                           "(waited for the chunk to be buffered or refused)")
        for s in new[seen:]:
            if _grew(before, s.refused):
                return False, f"refused: {_diff(before, s.refused)}"
        self.sent.append(_Sent(start, np.asarray(rows, dtype=float)))
        return True, f"buffer_end {end} after {time.monotonic() - t0:.2f} s"

    def _await_clock(self, sample: int) -> bool:
        """Wait until the adapter's clock has reached ``sample`` (its status says so)."""
        return self.probe.wait(lambda: any(s.sample >= sample for s in self.probe.statuses),
                               self.timeout)

    def _states_between(self, first: int, last: int) -> list[tuple[int, msg.JointStates]]:
        """Joint states of samples ``first .. last`` (by their stamps), with the sample."""
        with self.probe.cond:
            states = list(self.probe.states)
        out = []
        for s in states:
            k = round(s.stamp_ns / self.Ts_ns)
            if first <= k <= last:
                out.append((k, s))
        return out

    def _bump(self, fraction: float = 1.0) -> FloatArray:
        """Hold, move one joint by MOVE_RAD and back (a raised cosine), hold; ``fraction``
        < 1 cuts the move there (0.25: at its fastest)."""
        base = self._last_row()
        n = self._samples(MOVE_S)
        t = np.arange(1, round(n * fraction) + 1) / n
        sign = 1.0 if base[self.joint] + MOVE_RAD < self.model.limits.upper[self.joint] else -1.0
        move = np.tile(base, (len(t), 1))
        move[:, self.joint] += sign * MOVE_RAD * (0.5 - 0.5 * np.cos(2 * np.pi * t))
        prefix = np.tile(base, (self._samples(PREFIX_S), 1))
        tail = np.tile(base, (self._samples(TAIL_S) if fraction == 1 else 0, 1))
        return np.vstack([prefix, move, tail])

    def _ramp_to(self, target: FloatArray, duration_s: float) -> FloatArray:
        base = self._last_row()
        n = self._samples(duration_s)
        s = 0.5 - 0.5 * np.cos(np.pi * np.arange(1, n + 1) / n)
        return np.vstack([np.tile(base, (self._samples(PREFIX_S), 1)),
                          base + s[:, None] * (target - base)])

    def _tracking(self, start: int, end: int) -> tuple[float, int, int, float | None]:
        """Largest |joint state - setpoint| over samples start..end: (error, joint, count,
        the measured / commanded scale where the joints are far from 0)."""
        worst, worst_j, count = 0.0, 0, 0
        ratios = []
        for k, s in self._states_between(start + 1, end):
            expected = self.setpoint_at(k - 1)
            err = np.abs(s.positions - expected)
            count += 1
            if float(err.max()) > worst:
                worst, worst_j = float(err.max()), int(err.argmax())
            far = np.abs(expected) > 0.1
            ratios.extend((s.positions[far] / expected[far]).tolist())
        scale = float(np.median(ratios)) if ratios else None
        return worst, worst_j, count, scale

    def _tracking_line(self, err: float, j: int, count: int, scale: float | None) -> str:
        text = (f"largest error {err:.4g} rad on {self.model.joint_names[j]} over {count} "
                f"joint states")
        if scale is not None and abs(scale / DEGREES_PER_RAD - 1) < 0.05:
            text += (f"; the positions are {scale:.1f} x the setpoints: joint states in degrees,"
                     " expected radians")
        return text

    # ------------------------------------------------------------------ the checks

    def run(self) -> list[Row]:
        steps: tuple[Callable[[], None], ...] = (
            self.check_liveliness, self.check_status, self.check_hold, self.check_move,
            self.check_underrun, self.check_refusals, self.check_resume)
        for step in steps:
            try:
                step()
            except NotReady as exc:
                done = {r.check for r in self.rows}
                for check in Check:
                    if check not in done and check not in (Check.KNOT, Check.LIVELINESS_END):
                        self._skip(check, f"not run: {exc}")
                break
        self.check_knot()
        self.check_liveliness_end()
        return self.rows

    def check_liveliness(self) -> None:
        t0 = time.monotonic()
        missing = self.probe.alive.wait_for({self.token}, self.startup_timeout)
        if not self._row(Check.LIVELINESS, not missing,
                         f"present after {time.monotonic() - t0:.1f} s" if not missing else
                         f"absent after {self.startup_timeout:.0f} s (waited for the token)",
                         f"token @alive/{self.token}"):
            raise NotReady(f"no @alive/{self.token}")
        ok = self.probe.setpoints.wait_matched(self.timeout)
        if not self._row(Check.SUBSCRIBER, ok, "subscribed" if ok else
                         f"nobody subscribes after {self.timeout:.0f} s",
                         f"a subscriber on {msg.ROBOT_SETPOINTS}"):
            raise NotReady("nobody takes setpoints")

    def check_status(self) -> None:
        wait = 4 * STATUS_HEARTBEAT_S
        got = self.probe.wait(lambda: bool(self.probe.statuses), wait)
        s = self.probe.latest()
        expected = f"sim/status within {wait:.0f} s, before any chunk"
        if s is not None:
            self._row(Check.STATUS, True, f"buffer_end {s.buffer_end}, sample {s.sample}, "
                      f"health {s.health!r}, message {s.message!r}", expected)
        elif self.mode == Mode.REALTIME:
            self._skip(Check.STATUS, f"none in {wait:.0f} s before the first chunk (allowed in "
                       "realtime: the clock starts with it)", expected)
        elif not got:
            self._row(Check.STATUS, False, f"none in {wait:.0f} s (waited for the lockstep "
                      "heartbeat)", expected)
            raise NotReady("no sim/status")

    def check_hold(self) -> None:
        with self.probe.cond:
            last = self.probe.states[-1] if self.probe.states else None
        where = "home (launch file)"
        if self.home is not None:
            self.q0 = self.home.copy()
        if last is not None and (self.home is None or np.max(np.abs(last.positions - self.q0))
                                 > self.tolerance):
            self.q0, where = last.positions.copy(), "the last joint state"
        rows = np.tile(self.q0, (self._samples(PREFIX_S), 1))
        before = self._refused()
        start, seen = self._send(rows)
        ok, text = self._await_chunk(start, rows, seen, before)
        if not self._row(Check.HOLD, ok, f"{text}; held at {where}",
                         f"a {PREFIX_S:.1f} s chunk at the current position buffered"):
            raise NotReady("the hold chunk was not taken")

    def check_move(self) -> None:
        rows = self._bump()
        before = self._refused()
        start, seen = self._send(rows)
        ok, text = self._await_chunk(start, rows, seen, before)
        end = start + len(rows)
        name = self.model.joint_names[self.joint]
        vmax = math.pi * MOVE_RAD / MOVE_S
        amax = 2 * math.pi**2 * MOVE_RAD / MOVE_S**2
        expect_track = (f"<= {self.tolerance:g} rad while {name} moves {MOVE_RAD:g} rad and "
                        f"back in {MOVE_S:g} s ({vmax:.2g} rad/s, {amax:.2g} rad/s^2 peak)")
        if not ok:
            self._row(Check.TRACKING, False, f"move chunk not taken: {text}", expect_track)
            raise NotReady("the move chunk was not taken")
        reached = self._await_clock(end)
        time.sleep(0.2)  # joint states still on their way after the status
        with self.probe.cond:
            states = list(self.probe.states)
        names = states[-1].names if states else ()
        self._row(Check.NAMES, bool(states) and names == tuple(self.model.joint_names),
                  ", ".join(names) if states else "no joint states",
                  ", ".join(self.model.joint_names) + " (the URDF's, in its order)")
        if not states:
            raise NotReady(f"no {msg.ROBOT_JOINT_STATES}")
        stamps = [s.stamp_ns for s in states]
        back = [(a, b) for a, b in itertools.pairwise(stamps) if b <= a]
        self.stamps_ok = not back
        self._row(Check.STAMPS, self.stamps_ok,
                  f"{len(stamps)} stamps increase" if not back else
                  f"{len(back)} of {len(stamps) - 1} steps do not advance (first {back[0][0]} -> "
                  f"{back[0][1]} ns)", "every stamp later than the one before (integer ns, "
                  "the cell's clock)")
        if not self.stamps_ok:
            self._skip(Check.RATE, "not measured: the stamps do not advance")
            self._skip(Check.TRACKING, "not measured: the stamps do not advance", expect_track)
            return
        span = (stamps[-1] - stamps[0]) * 1e-9
        rate = (len(stamps) - 1) / span if span > 0 else 0.0
        self._row(Check.RATE, rate >= MIN_JOINT_STATE_RATE_HZ * (1 - 1e-6),
                  f"{rate:.1f} Hz over {span:.2f} s of the adapter's clock",
                  f">= {MIN_JOINT_STATE_RATE_HZ:g} Hz in the adapter's stamps")
        err, j, count, scale = self._tracking(start, end)
        measured = self._tracking_line(err, j, count, scale)
        if not reached:
            measured += f"; the clock did not reach sample {end} in {self.timeout:.0f} s"
        self._row(Check.TRACKING, reached and count >= 5 and err <= self.tolerance,
                  measured, expect_track + ", >= 5 joint states")

    def check_underrun(self) -> None:
        rows = self._bump(0.25)  # ends while the joint moves at its fastest
        before = self._refused()
        start, seen = self._send(rows)
        ok, text = self._await_chunk(start, rows, seen, before)
        end = start + len(rows)
        held = rows[-1]
        expected = (f"the robot stays at its last setpoint (within {self.tolerance:g} rad); "
                    "sim/status says underrun or waiting")
        if not ok:
            self._row(Check.UNDERRUN, False, f"chunk not taken: {text}", expected)
            raise NotReady("a chunk was not taken")

        def holding() -> bool:
            return any(s.buffer_end == end and s.sample >= end
                       and (s.health == Health.UNDERRUN or s.message == msg.SIM_WAITING)
                       for s in self.probe.statuses[seen:])

        said = self.probe.wait(holding, self.timeout)
        time.sleep(WATCH_S)
        if not self.stamps_ok:
            self._skip(Check.UNDERRUN, "not measured: the stamps do not advance", expected)
            return
        after = self._states_between(end + 1, 1 << 62)
        drift = max((float(np.max(np.abs(s.positions - held))) for _, s in after), default=0.0)
        s = self.probe.latest()
        words = f"health {s.health!r}, message {s.message!r}" if s is not None else "no status"
        if not said:
            measured = f"no status said the hold in {self.timeout:.0f} s (last: {words})"
        elif after:
            span = (after[-1][0] - end) * self.Ts
            measured = (f"{drift:.4g} rad from the last setpoint over {span:.2f} s of the "
                        f"adapter's clock ({len(after)} joint states); {words}")
        else:
            measured = f"no joint states after the buffer end (the clock stopped); {words}"
        enough = bool(after) or self.mode == Mode.LOCKSTEP
        if said and not enough:
            measured += "; expected joint states while it holds (realtime)"
        self.holds = self._row(Check.UNDERRUN, said and enough and drift <= self.tolerance,
                               measured, expected)

    def _refusal(self, check: Check, reason: Refusal, rows: FloatArray, start: int | None,
                 period_ns: int | None, what: str, signer: ChunkSigner | None = None) -> None:
        held = self._last_row()
        before = self._refused()
        end_before = self._next_start()
        start, seen = self._send(rows, start, period_ns, signer)
        got = self.probe.wait(lambda: any(s.refused.get(reason, 0) > before.get(reason, 0)
                                          for s in self.probe.statuses[seen:]), self.timeout)
        time.sleep(WATCH_S if self.mode == Mode.REALTIME else 0.0)
        s = self.probe.latest()
        moved = 0.0
        if self.stamps_ok and self.holds:
            after = self._states_between(end_before + 1, 1 << 62)
            moved = max((float(np.max(np.abs(x.positions - held))) for _, x in after),
                        default=0.0)
        grew = s is not None and s.buffer_end > max(end_before, start)
        counts = f"refused[{reason.value!r}] {before.get(reason, 0)} -> " + (
            str(s.refused.get(reason, 0)) if s is not None else "?")
        if not got:
            counts += f" (waited {self.timeout:.0f} s for the count to grow)"
        if grew:
            counts += f"; taken: buffer_end grew to {s.buffer_end}"  # type: ignore[union-attr]
        counts += (f"; the robot stayed within {moved:.3g} rad of its last setpoint"
                   if self.holds else "; motion not judged (it does not hold on an underrun)")
        self._row(check, got and not grew and moved <= self.tolerance, counts,
                  f"{what}: refused whole, counted as {reason.value!r}, the robot does not move")

    def check_refusals(self) -> None:
        held = self._last_row()
        lim = self.model.limits
        j = self.joint
        target = held.copy()
        target[j] = lim.upper[j] + 0.1
        duration = math.pi * (target[j] - held[j]) / lim.velocity[j]  # peak: half the limit
        self._refusal(Check.LIMITS, Refusal.LIMITS, self._ramp_to(target, duration), None, None,
                      f"a smooth ramp of {self.model.joint_names[j]} to 0.1 rad beyond its "
                      f"upper limit {lim.upper[j]:.4g} rad")
        rows = np.tile(held, (self._samples(PREFIX_S), 1))
        self._refusal(Check.SAMPLE_PERIOD, Refusal.SAMPLE_PERIOD, rows, None, 2 * self.Ts_ns,
                      f"a hold chunk at {2 * self.Ts_ns} ns per sample")
        self._refusal(Check.GAP, Refusal.DISCONTINUOUS, rows,
                      self._next_start() + self._samples(100.0), None,
                      "a hold chunk starting 100 s after the next sample needed")
        self.check_forged(rows)

    def check_forged(self, rows: FloatArray) -> None:
        """A well-formed hold chunk with this run's id and a fresh sequence number, signed
        with another key: refused as ``auth`` (contract v2)."""
        expected = "refused whole, counted as 'auth', the robot does not move"
        if self.secret is None or self.signer is None:
            self._skip(Check.FORGED, f"not checked: no --secret-file (nor ${SECRET_ENV}); the "
                       "chunks went unsigned", expected)
            return
        forger = ChunkSigner(RunSecret(self.secret.run_id, RunSecret.new().key))
        forger.seq = self.signer.seq  # above every seq taken: only the key is wrong
        self._refusal(Check.FORGED, Refusal.AUTH, rows, None, None,
                      "a hold chunk of this run, the next sequence number, another key",
                      forger)

    def check_resume(self) -> None:
        rows = self._ramp_to(self.q0, MOVE_S)
        rows = np.vstack([rows, np.tile(self.q0, (self._samples(TAIL_S), 1))])
        before = self._refused()
        start, seen = self._send(rows)
        ok, text = self._await_chunk(start, rows, seen, before)
        end = start + len(rows)
        expected = (f"a chunk from the held setpoint back to the start taken and followed "
                    f"(within {self.tolerance:g} rad)")
        if not ok:
            self._row(Check.RESUME, False, f"not taken: {text}", expected)
            return
        reached = self._await_clock(end)
        time.sleep(0.2)
        if not self.stamps_ok:
            self._skip(Check.RESUME, "not measured: the stamps do not advance", expected)
            return
        # from the end of the hold prefix: a realtime adapter takes the chunk from the
        # sample it needs, and until then holds (what the underrun line judged)
        err, j, count, scale = self._tracking(start + self._samples(PREFIX_S), end)
        measured = f"{text}; " + self._tracking_line(err, j, count, scale)
        if not reached:
            measured += f"; the clock did not reach sample {end} in {self.timeout:.0f} s"
        self._row(Check.RESUME, reached and count >= 1 and err <= self.tolerance, measured,
                  expected)

    def check_knot(self) -> None:
        with self.probe.cond:
            statuses = list(self.probe.statuses)
        wrong = [s for s in statuses if s.knot != s.sample // self.N]
        expected = f"knot = sample // N (N = {self.N} = T / Ts): the rc paces on it"
        if not statuses:
            self._skip(Check.KNOT, "no status", expected)
            return
        self._row(Check.KNOT, not wrong, f"{len(statuses)} statuses" + (
            f", {len(wrong)} wrong (first: sample {wrong[0].sample}, knot {wrong[0].knot})"
            if wrong else " agree"), expected)

    def check_liveliness_end(self) -> None:
        alive = self.token in self.probe.alive.alive()
        lost = self.token in self.probe.alive.lost() or not alive
        self._row(Check.LIVELINESS_END, alive and not lost,
                  "present throughout" if alive and not lost else
                  ("lost during the run, back now" if alive else "gone"),
                  f"token @alive/{self.token} held throughout")


def _grew(before: Mapping[str, int], after: Mapping[str, int]) -> bool:
    return any(n > before.get(reason, 0) for reason, n in after.items()
               if reason != Refusal.REPEATED_OR_LATE)


def _diff(before: Mapping[str, int], after: Mapping[str, int]) -> str:
    return ", ".join(f"{r} +{n - before.get(r, 0)}" for r, n in sorted(after.items())
                     if n > before.get(r, 0))


