"""Statuses and verdicts that cross process boundaries, as enums.

Every one is a :class:`enum.StrEnum`: a member *is* its string, so what goes on the wire,
into the logs and into ``summary.json`` stays the same bytes, while the code that
produces or compares a status names a member instead of repeating a literal
(docs/architecture.md §5 for the keys that carry them, §7 for the summary).

- :class:`Mode`: how the sim and the rc keep time (``[sim] mode`` of the cell config);
- :class:`Health`: ``health`` of ``sim/status`` and ``rc/status``;
- :class:`Fault`: what latched an rc fault (its health is ``"fault:<kind>"``);
- :class:`Verdict`: what the rc's outlier gate made of one accepted error;
- :class:`ReportList`: the lists of an ``rc/status`` message (JSON keys).
"""

from __future__ import annotations

from enum import StrEnum

__all__ = ["Fault", "Health", "Mode", "ReportList", "Verdict"]


class Mode(StrEnum):
    """How a run keeps time."""

    #: the sim runs as far as its setpoints go, the rc waits for the errors: deterministic
    LOCKSTEP = "lockstep"
    #: the sim is paced by the wall clock; the rc keeps ahead of it
    REALTIME = "realtime"


class Health(StrEnum):
    """The ``health`` field of ``sim/status`` and ``rc/status``."""

    OK = "ok"
    #: the sim ran out of setpoints (realtime) and holds the last one
    UNDERRUN = "underrun"
    FAULT_JOINT_LIMITS = "fault:joint_limits"
    FAULT_UNREACHABLE = "fault:unreachable"
    FAULT_REENTRY = "fault:reentry"
    FAULT_SIM_LOST = "fault:sim_lost"

    @property
    def is_fault(self) -> bool:
        return self.value.startswith("fault:")


class Fault(StrEnum):
    """What latched an rc fault; :attr:`health` is the health it reports."""

    #: a setpoint chunk broke a joint position, velocity or acceleration limit
    JOINT_LIMITS = "joint_limits"
    #: the IK could not reach a pose
    UNREACHABLE = "unreachable"
    #: no return to the path after an underrun
    REENTRY = "reentry"
    #: the sim's liveliness token is gone (said in the status, not latched)
    SIM_LOST = "sim_lost"

    @property
    def health(self) -> Health:
        return Health(f"fault:{self.value}")


class Verdict(StrEnum):
    """The outlier gate's word on one accepted error."""

    USED = "used"  #: it goes into the update
    HELD = "held"  #: held back, never used


class ReportList(StrEnum):
    """The lists of an ``rc/status`` message: which ``(cycle, via)`` errors went where."""

    USED = "used"
    HELD = "held"
    IGNORED = "ignored"  #: came while learning was off, or measured off the path
    FILLED = "filled"  #: ``[cycle, via, 6 values]`` predicted from the trusted ones
    #: ``[cycle, via, 6 values]``: a held-back error a confirmed step released, the change
    #: to the term filled in for it (:meth:`vision_rc.core.BSplineRC.revise`)
    RELEASED = "released"
    #: ``[cycle, via, 6 values]``: a used error before a confirmed step, revised by the
    #: step (:meth:`vision_rc.services.rc.intake.ErrorIntake._release`)
    REVISED = "revised"
    EVENTS = "events"  #: texts: a bound hit, a step, a fault, the guard
