"""The rc's service loop as an object: one :meth:`RcLoop.step` per control point handed out.

Lockstep: before handing out cyclic control point ``j`` the rc waits (up to
``error_timeout_s``) for the errors of stream knots up to ``j - n + r`` -- the last ones
eq. (20) needs for it -- so it runs ``n - r - m`` knots ahead of the measurements and the
run is deterministic; it never runs more than a cycle ahead of the sim. Realtime: it
keeps ``lookahead`` knots ahead of the sim's progress (``sim/status``), uses whatever
errors have arrived and brings the robot back to the path after an underrun
(:meth:`~vision_rc.services.rc.reentry.Reentry.reenter`).

A sim whose liveliness token is gone gets nothing until it is back (then the recent
chunks go out again); a tracker that is gone freezes learning until it is back.

Given the run secret every chunk put is signed (:class:`~vision_rc.wire.auth.ChunkSigner`),
a resend too, with a sequence number of its own, so the robot takes a resend and refuses a
replay (docs/robot-adapter.md "Authentication").
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Iterator

import numpy as np
from numpy.typing import NDArray

from vision_rc.config.launch import LaunchFile
from vision_rc.config.learned import save_learned
from vision_rc.errors import DecodeError
from vision_rc.services.base import wait_for_consumers
from vision_rc.services.rc.workspace import WorkspaceRC
from vision_rc.wire import messages as msg
from vision_rc.wire.auth import ChunkSigner, RunSecret
from vision_rc.wire.status import Fault, Health, Mode
from vision_rc.wire.transport import AliveSet, Transport

__all__ = ["RcLoop", "chunk_message"]

log = logging.getLogger("vision_rc.services.rc")

FloatArray = NDArray[np.float64]

#: seconds a lockstep wait (for the sim, for errors) lasts before the loop looks at
#: ``stop`` again: a stop is taken within this, not within the 0.2 s it used to be
STOP_POLL_S = 0.05


def chunk_message(rc: WorkspaceRC, start: int, q: FloatArray,
                  path: bool = True) -> msg.SetpointChunk:
    """``path=False``: a chunk that is not a knot span of the path (a re-entry), cycle -1."""
    knot = start // rc.N
    first = rc.schedule.first_cyclic_knot
    cycle = (knot - first) // rc.n if path and knot >= first else -1
    return msg.SetpointChunk(start, rc.Ts_ns, q, cycle, knot)


class RcLoop:
    """A :class:`WorkspaceRC` between a transport and the sim's clock.

    :meth:`open` declares the subscribers and publishers and waits for the consumers;
    :meth:`begin` sends the lead-in, the warm-up and the first chunk; each :meth:`step`
    hands out at most one control point (False: ``stop`` was set while it waited);
    :meth:`finish` logs the run and saves the learned control points.
    """

    def __init__(self, launch: LaunchFile, transport: Transport, stop: threading.Event, *,
                 lookahead: int = 2, secret: RunSecret | None = None) -> None:
        self.launch = launch
        #: signs every chunk put; None: unsigned chunks (``--insecure``, the in-memory cell)
        self.signer = ChunkSigner(secret) if secret is not None else None
        self.stop = stop
        self.lookahead = lookahead
        self.rc = WorkspaceRC(launch)
        self.mode = Mode(launch.cell_config.mode)
        self.errors = transport.subscribe(msg.TRACKER_ERROR)
        self.sim_status = transport.subscribe(msg.SIM_STATUS, latest_only=True)
        self.pubs = {name: transport.publisher(name) for name in (
            msg.ROBOT_SETPOINTS, msg.RC_STATUS, msg.RC_CONTROL_POINTS, msg.RC_DESIRED_POSE,
            msg.SCENE)}
        self.transport = transport
        self.alive: AliveSet | None = None
        self.watch_tracker = any(spec.name == "tracker" for spec in launch.services)
        self.watch_sim = any(spec.name == "sim" for spec in launch.services)
        self.sim_lost = False
        self.sim_knot = -1
        self.sim_state: msg.SimStatus | None = None

    def open(self) -> bool:
        """Alive, and the consumers are there (False: ``stop`` was set first)."""
        self.transport.declare_alive("rc")
        self.alive = wait_for_consumers("rc", self.launch, self.transport, self.stop,
                                        [self.pubs[msg.ROBOT_SETPOINTS]])
        return self.alive is not None

    def begin(self) -> None:
        rc = self.rc
        self.publish_cycle_start()
        for knot, q in rc.start():
            self.publish(knot * rc.N, q)
        log.info("rc streaming: n = %d, N = %d, degree %d, kp = %g I6, %s", rc.n, rc.N,
                 rc.degree, rc.kp, self.mode)

    # ---------------------------------------------------------------- the step

    def step(self) -> bool:
        """Hand out the next control point when it is due (or wait a little for it).

        False: ``stop`` was set while waiting (the loop ends); True: call again.
        """
        rc = self.rc
        if self.mode == Mode.REALTIME:
            self.read_sim_status()
        self.drain()
        if self.sim_gone():  # nothing goes out until the sim is back
            self.receive(0.2)
            return True
        if self.mode == Mode.REALTIME:
            if not self.realtime_due():
                return True
        else:
            due = self.lockstep_due()
            if due is None:
                return False
            if not due:
                return True
        if self.sim_gone():
            return True  # nothing goes out until the sim is back
        knot, q = rc.next_chunk()
        self.publish(knot * rc.N, q)
        if rc.j % rc.n == 1:
            self.publish_cycle_start()
        return True

    def realtime_due(self) -> bool:
        """Realtime: whether the next control point may go out now (else an error is
        waited for briefly); after an underrun, the re-entry goes out here."""
        rc = self.rc
        self.read_sim_status()
        state = self.sim_state
        if (state is not None and state.health == Health.UNDERRUN and rc.fault is None
                and (rc.reentry_from is None or state.sample >= rc.reentry_from)):
            # the robot holds and the path has run on: no path chunk can continue the
            # stream. Once the sim's clock has passed all that was sent (nothing in
            # flight can land after the re-entry), bring it back to the path.
            if state.sample >= rc.sent_end:
                cycle_before = rc.j // rc.n
                chunks = rc.reenter(state, state.sample + (self.lookahead + 1) * rc.N)
                for i, (start, q) in enumerate(chunks):
                    self.publish(start, q, path=i > 0)
                if rc.j // rc.n != cycle_before:
                    self.publish_cycle_start()
                self.sim_state = None
            self.receive(0.005)
            return False
        if rc.schedule.first_cyclic_knot + rc.j > self.sim_knot + self.lookahead:
            self.receive(0.005)
            return False
        return True

    def lockstep_due(self) -> bool | None:
        """Lockstep: wait for the sim to be within a cycle, then for the errors eq. (20)
        needs (giving up on them after ``error_timeout_s``). None: ``stop`` was set;
        False: not yet (the sim went away while waiting)."""
        rc = self.rc
        # never more than a cycle ahead of the sim: in a normal run the errors hold the
        # rc n - r - m knots ahead at most, but without a tracker nothing would, and
        # errors from a sim cycles behind would be stale when the tracker returns
        t_wait = time.perf_counter()
        while not self.stop.is_set():
            self.sim_gone()  # says so while the rc waits for a sim that is gone
            self.poll_sim()
            if rc.schedule.first_cyclic_knot + rc.j <= self.sim_knot + rc.n:
                break
            self.poll_sim(timeout=STOP_POLL_S)
        rc.timing["waiting for the sim"] += time.perf_counter() - t_wait
        if self.stop.is_set():
            return None
        needed = rc.needed()
        if not needed:
            return True
        t_wait = time.perf_counter()
        deadline = time.monotonic() + self.launch.error_timeout_s
        while needed and not self.stop.is_set() and time.monotonic() < deadline:
            if self.sim_gone():
                break  # no frames are coming; wait for the sim, not for errors
            if not self.tracker_here():
                break
            if self.receive(STOP_POLL_S):
                self.drain()
            self.poll_sim()  # a sim starved of lost chunks renders no frames
            needed = rc.needed()
        rc.timing["waiting for errors"] += time.perf_counter() - t_wait
        if self.stop.is_set():
            return None
        if self.sim_lost:
            return False  # they come once the sim is back
        rc.give_up(needed)
        return True

    # ---------------------------------------------------------------- inputs

    def receive(self, timeout: float) -> bool:
        """Wait up to ``timeout`` for one error and take it; whether one came."""
        payload = self.errors.recv(timeout=timeout)
        if payload is None:
            return False
        self.rc.take(payload)
        return True

    def drain(self) -> None:
        while (payload := self.errors.try_recv()) is not None:
            self.rc.take(payload)

    def tracker_here(self) -> bool:
        """Whether errors can come: the tracker's liveliness token (within the 1 s lease).
        A tracker that goes freezes learning; one that comes back resumes it."""
        rc = self.rc
        if self.watch_tracker and self.alive is not None and "tracker" not in self.alive.alive():
            # the tracker is gone: nothing is coming, do not wait for it
            if rc.tracker_present:
                log.warning("tracker lost: learning frozen, the robot keeps moving on the "
                            "current control points")
            rc.tracker_present = False
            return False
        if not rc.tracker_present:
            log.info("tracker back: learning resumes")
            rc.tracker_present = True
        return True

    def sim_gone(self) -> bool:
        """Whether the sim's liveliness token is gone (said once, and when it is back)."""
        rc = self.rc
        gone = (self.watch_sim and self.alive is not None
                and "sim" not in self.alive.alive())
        knot = rc.schedule.first_cyclic_knot + rc.j
        if gone and not self.sim_lost:
            log.warning("sim lost: setpoint streaming stopped at knot %d", knot)
            self.publish_status(knot * rc.N * rc.Ts_ns, knot, Fault.SIM_LOST.health)
        elif self.sim_lost and not gone:
            # chunks put while it was going away may be lost: resend the recent ones (the
            # sim drops what it already has and takes the rest from where it stopped)
            recent = rc.history
            log.info("sim back: streaming resumes from knot %d (%d recent chunks resent "
                     "from knot %d)", knot, len(recent),
                     recent[0].start // rc.N if recent else knot)
            for c in recent:
                self.put_chunk(c.chunk)
        self.sim_lost = gone
        return gone

    def sim_statuses(self, timeout: float = 0.0) -> Iterator[msg.SimStatus]:
        """The sim's statuses that are in (waiting up to ``timeout`` for the first);
        undecodable ones are counted and skipped."""
        while (status := (self.sim_status.recv(timeout=timeout) if timeout > 0
                          else self.sim_status.try_recv())) is not None:
            timeout = 0.0
            try:
                yield msg.SimStatus.decode(status)
            except DecodeError:
                self.rc.refused["sim_status_decode"] += 1

    def poll_sim(self, timeout: float = 0.0) -> None:
        """Lockstep: the sim's progress; a sim that says it waits for setpoints this rc
        has sent lost them in transport: they go out again (it drops what it has)."""
        rc = self.rc
        for state in self.sim_statuses(timeout):
            self.sim_knot = max(self.sim_knot, state.knot)
            if state.message == msg.SIM_WAITING and state.buffer_end < rc.sent_end:
                # only what went out over a second ago: not a chunk still on its way
                now = time.monotonic()
                lost = [c.chunk for c in rc.history
                        if c.start + len(c.q) > state.buffer_end and now - c.sent > 1.0]
                if not lost:
                    continue
                log.warning("the sim waits at sample %d for setpoints sent up to sample %d "
                            "(lost in transport): %d chunks resent", state.buffer_end,
                            rc.sent_end, len(lost))
                for chunk in lost:
                    self.put_chunk(chunk)

    def read_sim_status(self) -> None:
        """Realtime: the sim's latest status; an underrun or its end goes to the rc."""
        for status in self.sim_statuses():
            self.sim_state = status
            self.sim_knot = status.knot
        state = self.sim_state
        if state is not None and state.health == Health.UNDERRUN:
            self.rc.hold_seen(state.buffer_end)  # before any error measured while it holds
        elif state is not None and state.health == Health.OK:
            self.rc.hold_ended(state.sample)

    # ---------------------------------------------------------------- outputs

    def publish_cycle_start(self) -> None:
        rc = self.rc
        stamp = (rc.schedule.first_cyclic_knot + rc.cycle * rc.n) * rc.N * rc.Ts_ns
        points = rc.rc.control_points
        self.pubs[msg.RC_CONTROL_POINTS].put(msg.ControlPoints(stamp, rc.cycle, points).encode())
        self.pubs[msg.SCENE].put(msg.Scene(stamp, (
            msg.SceneEntity("control/base", "base", "spheres", points[:, :3]),
            msg.SceneEntity("via/base", "base", "spheres", rc.task.base_vectors[:, :3]),
        )).encode())

    def publish_status(self, stamp: int, knot: int, health: Health | None = None) -> None:
        rc = self.rc
        done = rc.stats[rc.completed]
        for text in rc.status_messages():
            self.pubs[msg.RC_STATUS].put(msg.RcStatus(
                stamp, rc.cycle, knot, rc.kp, rc.degree, self.mode, health or rc.health,
                rc.learning, done.used, done.missing, done.rejected, dict(rc.refused),
                text).encode())

    def publish(self, start: int, q: FloatArray, path: bool = True) -> None:
        rc = self.rc
        knot = start // rc.N
        chunk = chunk_message(rc, start, q, path)
        rc.remember(start, q, chunk)
        self.put_chunk(chunk)
        stamp = start * rc.Ts_ns
        self.pubs[msg.RC_DESIRED_POSE].put(
            msg.PoseStamped(stamp, "base", rc.last_desired).encode())
        self.publish_status(stamp, knot)

    def put_chunk(self, chunk: msg.SetpointChunk) -> None:
        """One put of ``chunk`` on ``robot/setpoints``: signed with the next sequence
        number, or unsigned without a run secret."""
        payload = self.signer.sign(chunk) if self.signer is not None else chunk.encode()
        self.pubs[msg.ROBOT_SETPOINTS].put(payload)

    # ---------------------------------------------------------------- the end

    def finish(self) -> None:
        rc = self.rc
        log.info("rc stopped at cycle %d knot %d; refused %s", rc.cycle,
                 rc.schedule.first_cyclic_knot + rc.j, dict(rc.refused))
        log.info("safety: health %s, divergence guard %s, %d lasting steps, %d errors held "
                 "back, %d control points bounded", rc.health,
                 f"frozen ({rc.frozen_reason})" if rc.guard.frozen else "not triggered",
                 len(rc.steps), sum(s.held for s in rc.stats.values()),
                 sum(s.bounded for s in rc.stats.values()))
        save = self.launch.safety.save_learned
        if save is not None:
            save_learned(save, rc.learned())
            log.info("learned control points saved to %s", save)
        t = rc.timing
        samples = max(1, (rc.j - 1) * rc.N)
        log.info("timing: generator %.2f s, IK %.2f s for %d samples (%.1f us/sample), waiting "
                 "for errors %.2f s, for the sim %.2f s", t["generator"], t["ik"], samples,
                 1e6 * t["ik"] / samples, t["waiting for errors"], t["waiting for the sim"])
