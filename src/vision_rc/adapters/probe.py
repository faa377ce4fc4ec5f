"""What the conformance check of a robot adapter sees and says: checks, verdicts, rows,
and the probe that listens to the adapter (docs/robot-adapter.md).
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable
from dataclasses import dataclass
from enum import StrEnum
from typing import Any

import numpy as np
from numpy.typing import NDArray

from vision_rc.errors import DecodeError
from vision_rc.wire import messages as msg
from vision_rc.wire.transport import ZenohTransport

__all__ = ["Check", "NotReady", "Outcome", "Probe", "Row"]

FloatArray = NDArray[np.float64]

#: the test move: this far (rad) on one joint and back, over this long (s)
MOVE_RAD, MOVE_S = 0.05, 1.0
#: every chunk starts with this much hold (s): a realtime adapter whose clock has run on
#: since its last status takes the chunk from the sample it needs (the overlap rule)
PREFIX_S, TAIL_S = 0.5, 0.3
#: how long (s of the checker's clock) the hold on an underrun and a refusal are watched
WATCH_S = 1.0
DEGREES_PER_RAD = 180.0 / math.pi


class Outcome(StrEnum):
    PASS = "pass"
    FAIL = "fail"
    SKIP = "skip"


class Check(StrEnum):
    """The checks, in the order they run."""

    LIVELINESS = "liveliness"
    SUBSCRIBER = "setpoint subscriber"
    STATUS = "status heartbeat"
    HOLD = "hold chunk accepted"
    NAMES = "joint names"
    STAMPS = "stamps monotonic"
    RATE = "joint-state rate"
    TRACKING = "tracking"
    UNDERRUN = "hold on underrun"
    LIMITS = "limit chunk refused"
    SAMPLE_PERIOD = "sample period refused"
    GAP = "gap refused"
    FORGED = "a forged chunk is refused"
    RESUME = "resume after underrun"
    KNOT = "status knot"
    LIVELINESS_END = "liveliness at end"


@dataclass(frozen=True)
class Row:
    check: str
    verdict: Outcome
    measured: str
    expected: str


class Probe:
    """The checker's side of the wire: every joint state and status as it comes."""

    def __init__(self, transport: ZenohTransport) -> None:
        self.cond = threading.Condition()
        self.states: list[msg.JointStates] = []
        self.statuses: list[msg.SimStatus] = []
        self.undecodable = 0
        transport.subscribe(msg.ROBOT_JOINT_STATES, callback=self._on(msg.JointStates.decode,
                                                                    self.states))
        transport.subscribe(msg.SIM_STATUS, callback=self._on(msg.SimStatus.decode,
                                                            self.statuses))
        self.setpoints = transport.publisher(msg.ROBOT_SETPOINTS)
        self.alive = transport.watch_alive()

    def _on(self, decode: Callable[[bytes], Any], into: list[Any]) -> Callable[[bytes], None]:
        def deliver(payload: bytes) -> None:
            try:
                item = decode(payload)
            except DecodeError:
                with self.cond:
                    self.undecodable += 1
                return
            with self.cond:
                into.append(item)
                self.cond.notify_all()
        return deliver

    def wait(self, predicate: Callable[[], bool], timeout: float) -> bool:
        """Wait (bounded) until ``predicate`` holds; it runs under the probe's lock."""
        with self.cond:
            return self.cond.wait_for(predicate, timeout)

    def latest(self) -> msg.SimStatus | None:
        with self.cond:
            return self.statuses[-1] if self.statuses else None


class NotReady(Exception):
    """A check failed that the following ones need."""


@dataclass
class _Sent:
    start: int
    rows: FloatArray


