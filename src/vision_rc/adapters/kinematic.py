"""The reference robot adapter: a robot that is exactly where its setpoints put it.

It implements the robot-adapter contract v2 (docs/robot-adapter.md) with no physics, so
it is short enough to copy: a team writing the driver of its own robot keeps the wire
side (:class:`KinematicAdapter`) and the buffer with its refusal rules, and replaces the
four robot methods of :class:`KinematicRobot` (:meth:`~KinematicRobot.apply`,
:meth:`~KinematicRobot.hold`, :meth:`~KinematicRobot.measured`,
:meth:`~KinematicRobot.stamp_ns`) by calls to the robot's controller.

- consumes ``robot/setpoints``: each chunk is checked whole (decode; given the run
  secret ``--secret-file``, its tag, run id and sequence number; sample period,
  continuity, the URDF's position and velocity limits; after an underrun it must start
  at the held setpoint) and either buffered or refused with a counted
  :class:`~vision_rc.adapters.contract.Refusal`;
- publishes ``robot/joint_states`` every ``1 / rate`` of its own clock (stamp =
  sample * Ts, integer ns) and ``sim/status`` (``buffer_end``, health, refusals) after
  every chunk, while running, and every 0.5 s while it waits;
- declares ``@alive/sim`` (the robot role's token) once it subscribes;
- lockstep: its clock runs exactly as far as the buffer; realtime: its clock starts with
  the first chunk and follows the wall clock; an underrun holds the last setpoint.

Run it: ``vision-rc adapter serve --launch-file services/cell.toml --entry tcp/...:7447``
(or ``python -m vision_rc.adapters.kinematic``), then ``vision-rc adapter check``.
"""

from __future__ import annotations

import argparse
import logging
import threading
import time
from collections import Counter, deque
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from vision_rc.adapters.contract import ROBOT_TOKEN, STATUS_HEARTBEAT_S, Refusal
from vision_rc.config.launch import LaunchFile
from vision_rc.errors import DecodeError
from vision_rc.kinematics import RobotModel
from vision_rc.services.base import add_secret_arguments, base_parser, run_secret, serve
from vision_rc.wire import messages as msg
from vision_rc.wire.auth import AUTH_DETAIL, ChunkVerifier, RunSecret
from vision_rc.wire.status import Health, Mode
from vision_rc.wire.transport import Transport

__all__ = ["RESUME_TOLERANCE_RAD", "KinematicAdapter", "KinematicRobot", "main", "run"]

log = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]

#: after an underrun, how far the first setpoint of a resuming chunk may be from the held one
RESUME_TOLERANCE_RAD = 1e-9
#: lockstep: samples run between two looks at the network
BATCH = 100
#: realtime: a status this often while the clock runs (s)
STATUS_PERIOD_S = 0.1


class KinematicRobot:
    """The setpoint buffer and the robot; no network in here (a test drives it directly).

    The state "at sample k" is the state at time ``k Ts`` after the setpoint of sample
    ``k - 1`` was applied; :attr:`sample` is the current sample.
    """

    def __init__(self, model: RobotModel, Ts_ns: int, home: FloatArray) -> None:
        self.model = model
        self.Ts_ns = Ts_ns
        self.q = np.array(home, dtype=float)  # where the robot is
        self.v = np.zeros_like(self.q)
        self.held = self.q.copy()  # the last setpoint applied
        self.sample = 0
        self.buffer_end = 0
        #: the setpoints of samples [buffer_end - len(_rows), buffer_end)
        self._rows: deque[FloatArray] = deque()
        self.holding = False
        self.underruns = 0
        self.refused: Counter[str] = Counter()

    #: checks each chunk's tag, run id and sequence number (v2); None: ``--insecure``
    verifier: ChunkVerifier | None = None

    @property
    def next_sample(self) -> int:
        """The sample the next chunk must start at (or overlap)."""
        return max(self.buffer_end, self.sample)

    @property
    def health(self) -> Health:
        return Health.UNDERRUN if self.holding else Health.OK

    def accept(self, payload: bytes) -> Refusal | None:
        """Buffer one chunk, or refuse it whole: the reason, counted."""
        try:
            chunk = msg.SetpointChunk.decode(payload)
        except DecodeError as exc:
            return self._refuse(Refusal.DECODE, str(exc))
        if self.verifier is not None:
            failure = self.verifier.check(payload, chunk)
            if failure is not None:
                return self._refuse(Refusal(failure), f"chunk at sample {chunk.start_sample}, "
                                    f"seq {chunk.seq}: {AUTH_DETAIL[failure]}")
        q = chunk.positions
        if q.shape[1] != self.model.nq:
            return self._refuse(Refusal.DECODE, f"{q.shape[1]} joints; the robot has "
                                f"{self.model.nq}")
        if chunk.sample_period_ns != self.Ts_ns:
            return self._refuse(Refusal.SAMPLE_PERIOD, f"sample period "
                                f"{chunk.sample_period_ns} ns; the robot runs at {self.Ts_ns} ns")
        start, expected = chunk.start_sample, self.next_sample
        if start + len(q) <= expected:  # a resend, or late: dropped without a warning
            self.refused[Refusal.REPEATED_OR_LATE] += 1
            return Refusal.REPEATED_OR_LATE
        if start > expected:
            return self._refuse(Refusal.DISCONTINUOUS, f"starts at {start}; expected {expected}")
        q = q[expected - start:]  # an overlapping chunk continues from the sample needed
        lim = self.model.limits
        outside = np.argwhere((q < lim.lower) | (q > lim.upper))
        if len(outside):
            i, j = outside[0]
            return self._refuse(Refusal.LIMITS, f"joint {self.model.joint_names[j]} at sample "
                                f"{expected + i} is {q[i, j]:.6g} rad, outside "
                                f"[{lim.lower[j]:.6g}, {lim.upper[j]:.6g}]")
        previous = self._rows[-1] if self._rows else self.held
        if self.holding and np.max(np.abs(q[0] - previous)) > RESUME_TOLERANCE_RAD:
            return self._refuse(Refusal.LIMITS, "after the underrun a chunk must start at the "
                                f"held setpoint {previous.tolist()}")
        speed = np.abs(np.diff(np.vstack([previous, q]), axis=0)) / (self.Ts_ns * 1e-9)
        fast = np.argwhere(speed > lim.velocity * (1 + 1e-9))
        if len(fast):
            i, j = fast[0]
            return self._refuse(Refusal.LIMITS, f"joint {self.model.joint_names[j]} at sample "
                                f"{expected + i} moves at {speed[i, j]:.6g} rad/s, beyond "
                                f"{lim.velocity[j]:.6g} rad/s")
        self._rows.extend(q)
        self.buffer_end = expected + len(q)
        if self.holding:
            log.info("setpoints again after %d held samples", self.underruns)
        self.holding = False
        return None

    def _refuse(self, reason: Refusal, detail: str) -> Refusal:
        self.refused[reason] += 1
        log.warning("setpoint chunk refused (%s): %s", reason, detail)
        return reason

    def step(self) -> None:
        """Run one sample: apply its setpoint, or hold the last one (an underrun)."""
        if self._rows:
            self.held = self._rows.popleft()
            self.apply(self.held)
        else:
            if not self.holding:
                log.warning("setpoint underrun at sample %d: holding the last setpoint",
                            self.sample)
            self.holding = True
            self.underruns += 1
            self.hold()
        self.sample += 1

    # -- the robot: a team's driver replaces these by calls to its controller

    def apply(self, setpoint: FloatArray) -> None:
        """Command one setpoint; this robot is there at the next sample."""
        self.v = (setpoint - self.q) / (self.Ts_ns * 1e-9)
        self.q = setpoint.copy()

    def hold(self) -> None:
        """An underrun: stay at the last setpoint."""
        self.v = np.zeros_like(self.q)

    def measured(self) -> tuple[FloatArray, FloatArray]:
        """Joint positions (rad) and velocities (rad/s) as the encoders say."""
        return self.q.copy(), self.v.copy()

    def stamp_ns(self) -> int:
        """The robot's clock: the cell's, integer ns, ``sample * Ts``."""
        return self.sample * self.Ts_ns


class KinematicAdapter:
    """The wire side: one :meth:`step` reads the setpoints, runs the clock, publishes."""

    def __init__(self, robot: KinematicRobot, transport: Transport, mode: Mode,
                 rate_hz: float, knot_samples: int) -> None:
        self.robot = robot
        self.mode = mode
        self.knot_samples = knot_samples  # N = T / Ts: ``sim/status.knot`` is sample // N
        self.setpoints = transport.subscribe(msg.ROBOT_SETPOINTS)
        self.pub = {name: transport.publisher(name)
                    for name in (msg.ROBOT_JOINT_STATES, msg.SIM_STATUS)}
        Ts = robot.Ts_ns * 1e-9
        self.publish_every = max(1, round(1.0 / (rate_hz * Ts)))
        self._anchor: tuple[float, int] | None = None  # realtime: (monotonic s, sample)
        self._last_status = -1.0

    def publish_joint_states(self) -> None:
        q, v = self.robot.measured()
        self.pub[msg.ROBOT_JOINT_STATES].put(msg.JointStates(
            self.robot.stamp_ns(), tuple(self.robot.model.joint_names), q, v).encode())

    def publish_status(self, message: str = "") -> None:
        r = self.robot
        self.pub[msg.SIM_STATUS].put(msg.SimStatus(
            r.stamp_ns(), r.sample, r.sample // self.knot_samples, r.health, r.underruns,
            dict(r.refused), message, r.buffer_end).encode())
        self._last_status = time.monotonic()

    def _advance(self) -> None:
        self.robot.step()
        if self.robot.sample % self.publish_every == 0:
            self.publish_joint_states()

    def step(self, timeout: float = 0.01) -> None:
        """Take the chunks that are in (waiting up to ``timeout`` unless a lockstep buffer
        is to be run), run the clock, publish."""
        r = self.robot
        busy = self.mode == Mode.LOCKSTEP and r.buffer_end > r.sample
        payload = self.setpoints.try_recv() if busy else self.setpoints.recv(timeout)
        answered = False
        while payload is not None:
            r.accept(payload)
            answered = True
            payload = self.setpoints.try_recv()
        if self.mode == Mode.LOCKSTEP:
            for _ in range(min(BATCH, r.buffer_end - r.sample)):
                self._advance()
            answered = answered or busy  # a status after every batch run
        else:
            if self._anchor is None and r.buffer_end > r.sample:
                self._anchor = (time.monotonic(), r.sample)  # the clock starts
            if self._anchor is not None:
                t0, s0 = self._anchor
                target = s0 + int((time.monotonic() - t0) / (r.Ts_ns * 1e-9))
                while r.sample < target:
                    self._advance()
                answered = answered or time.monotonic() - self._last_status > STATUS_PERIOD_S
        if answered:
            self.publish_status()
        elif time.monotonic() - self._last_status > STATUS_HEARTBEAT_S:
            self.publish_status(msg.SIM_WAITING)


def run(launch: LaunchFile, transport: Transport, stop: threading.Event, *,
        rate_hz: float = 50.0, token: str = ROBOT_TOKEN,
        robot_type: type[KinematicRobot] = KinematicRobot,
        secret: RunSecret | None = None) -> int:
    """The adapter loop; with ``secret`` only chunks signed under it are executed."""
    cfg = launch.cell_config
    model = RobotModel(cfg.urdf, cfg.flange_link)
    home = model.check_q(cfg.home if cfg.home is not None else np.zeros(model.nq), "home")
    robot = robot_type(model, round(cfg.Ts * 1e9), home)
    robot.verifier = ChunkVerifier(secret) if secret is not None else None
    adapter = KinematicAdapter(robot, transport, Mode(cfg.mode), rate_hz, cfg.N)
    transport.declare_alive(token)  # after the subscriber: nothing sent to it is lost
    log.info("kinematic adapter ready: %s, Ts = %d ns, joint states every %d samples, "
             "token %s", cfg.mode, robot.Ts_ns, adapter.publish_every, token)
    while not stop.is_set():
        adapter.step()
    adapter.publish_status("stopped")
    return 0


def parser() -> argparse.ArgumentParser:
    p = base_parser("adapter", __doc__.splitlines()[0])
    p.prog = "vision-rc adapter serve"
    add_secret_arguments(p)
    p.add_argument("--rate", type=float, default=50.0, dest="rate_hz",
                   help="joint states per second of the robot's clock (default 50)")
    p.add_argument("--token", default=ROBOT_TOKEN,
                   help=f"liveliness token to declare (default {ROBOT_TOKEN!r}: the robot role)")
    return p


def _options(args: argparse.Namespace) -> dict[str, Any]:
    return {"rate_hz": args.rate_hz, "token": args.token,
            "secret": run_secret(args, "adapter")}


def main(argv: Sequence[str] | None = None,
         robot_type: type[KinematicRobot] = KinematicRobot) -> int:
    """``vision-rc adapter serve``; ``robot_type`` swaps the robot (tests: broken ones)."""
    return serve("adapter", argv, parser(), run,
                 lambda args: {**_options(args), "robot_type": robot_type})


if __name__ == "__main__":
    raise SystemExit(main())
