"""What the workspace rc holds: the model, the learning law, the stream and its counts.

:class:`RcState` is the bottom layer of :class:`~vision_rc.services.rc.workspace.WorkspaceRC`;
the layers above it add one concept each (safety, the setpoint stream, re-entry, error
intake). Per-cycle counts are one :class:`CycleStats` per cycle; what the next
``rc/status`` reports is a :class:`StatusReport`.
"""

from __future__ import annotations

import json
import logging
from collections import Counter, defaultdict, deque
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from vision_rc.config.launch import LaunchFile, RcSafety
from vision_rc.core import BSplineGenerator, BSplineRC, DeviationLimit, DivergenceGuard, StepEvent
from vision_rc.core.bspline import fir_coefficients
from vision_rc.core.gain import gain_schedule
from vision_rc.services.rc.gate import OutlierGate
from vision_rc.services.rc.limits import SetpointLimits
from vision_rc.transforms import invert
from vision_rc.wire import messages as msg
from vision_rc.wire.status import Health, ReportList

if TYPE_CHECKING:
    from vision_rc.kinematics import StreamingIK

__all__ = ["CycleStats", "RcState", "SentChunk", "StatusReport"]

log = logging.getLogger("vision_rc.services.rc")

FloatArray = NDArray[np.float64]

#: the end of a window of samples measured off the path that is still open
OPEN = 2**62


class SentChunk(NamedTuple):
    """A setpoint chunk the rc handed to the sim."""

    start: int  #: its first sample
    q: FloatArray  #: (k, nq) rad
    chunk: msg.SetpointChunk  #: unsigned: each put (a resend too) is signed anew
    sent: float  #: time.monotonic() when it went out


@dataclass
class CycleStats:
    """What became of the errors of one cycle, and its bounded control points."""

    used: int = 0  #: went into the update
    rejected: int = 0  #: refused by the tracker (``accepted = False``)
    rejected_reasons: Counter[str] = field(default_factory=Counter)
    missing: int = 0  #: never came (given up on)
    held: int = 0  #: held back by the outlier gate
    ignored: int = 0  #: came while learning was off, or measured off the path ...
    off_path: int = 0  #: ... of those: measured off the path (re-entry)
    filled: int = 0  #: predicted from the trusted ones
    released: int = 0  #: held back, then learned: a confirmed step's own run (in ``used``)
    bounded: int = 0  #: control points bounded to the deviation limit


class StatusReport:
    """What the next ``rc/status`` says went where since the previous one."""

    def __init__(self) -> None:
        self.lists: dict[ReportList, list[Any]] = {k: [] for k in ReportList}

    def add(self, kind: ReportList, item: Any) -> None:
        self.lists[kind].append(item)

    def event(self, text: str) -> None:
        self.lists[ReportList.EVENTS].append(text)

    def texts(self, head: dict[str, Any]) -> list[str]:
        """The lists as JSON texts after ``head`` (then cleared).

        One text normally; more when the lists would not fit the 2000 characters of the
        status message (nothing is dropped: each goes out in its own ``rc/status``).
        """
        report: dict[str, list[Any]] = {str(k): v for k, v in self.lists.items() if v}
        for k in self.lists:
            self.lists[k] = []
        out: list[str] = []
        events = [e[:400] for e in report.pop(ReportList.EVENTS, [])]
        while events or report or not out:
            part = dict(head)
            if events:
                part[ReportList.EVENTS] = events[:2]
                events = events[2:]
            for name in list(report):
                size = (8 if name in (ReportList.FILLED, ReportList.RELEASED,
                                      ReportList.REVISED)
                        else 40)  # [c, v, 6 values] or [c, v]
                part[name], report[name] = report[name][:size], report[name][size:]
                if not report[name]:
                    del report[name]
            out.append(json.dumps(part, separators=(",", ":")))
        return out


class RcState:
    """The rc's model and state; the layers above add the behaviour."""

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
        self.ik: StreamingIK | None = None
        self.q_last = self.home.copy()
        self.j = 0  # next cyclic control point (stream index)
        self.resolved: set[int] = set()
        self.stats: defaultdict[int, CycleStats] = defaultdict(CycleStats)
        self.refused: Counter[str] = Counter()
        self.health = Health.OK
        #: False while the tracker is lost (liveliness): no errors are coming
        self.tracker_present = True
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
        #: the per-via-point learning gain (``[rc] gain_schedule``): each error is scaled
        #: by it before the learning law, a diagonal per-via-point ``Kp``
        self.gain = gain_schedule(safety.gain_schedule, self.n, 6, self.gate.scale)
        #: latched (a fault's health): the robot holds q_safe from then on
        self.fault: Health | None = None
        self.q_sent: FloatArray | None = None  # the last setpoints sent (>= 2 samples)
        self.sent: dict[int, FloatArray] = {}  # stream index -> control point handed out
        self.taps = fir_coefficients(cfg.degree)[1:]  # via i = sum taps[k] p[i + h - k]
        self.unfilled: list[int] = []  # stream knots with nothing to predict them from yet
        #: the errors held back since the last trusted one: (stream knot, error, the term
        #: filled in for it or None); a confirmed step releases them
        self.held_run: list[tuple[int, FloatArray, FloatArray | None]] = []
        self.steps: list[StepEvent] = []
        self.frozen_reason = ""
        self.cycle_errors: defaultdict[int, list[float]] = defaultdict(list)
        self.report = StatusReport()
        #: chunks handed out: (start sample, setpoints, the chunk, monotonic time sent)
        self.history: deque[SentChunk] = deque(maxlen=2 * self.n + 8)
        self.sent_end = 0  # the first sample after every chunk handed out
        self.untrusted: list[tuple[int, int]] = []  # [from, to) samples off the path
        #: where the re-entry sent last starts moving (sample); None: none pending
        self.reentry_from: int | None = None
        self.learned_from: str | None = None

    @property
    def learning(self) -> bool:
        """Whether an accepted, trusted error may go into the update now: the launch
        file's ``learning``, the tracker present, the guard not frozen, no fault."""
        return (self.tracker_present and self.safety.learning and not self.guard.frozen
                and self.fault is None)

    @property
    def cycle(self) -> int:
        """The cycle of the last control point handed out."""
        return max(0, self.j - 1) // self.n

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

    def measured_off_path(self, cycle: int, via_index: int) -> bool:
        """Whether ``(cycle, via_index)`` was measured while the robot held or returned to
        the path after an underrun."""
        sample = self.schedule.via_sample(cycle, via_index)
        return any(lo <= sample < hi for lo, hi in self.untrusted)
