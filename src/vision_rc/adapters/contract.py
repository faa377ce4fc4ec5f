"""The robot-adapter contract, v2, as constants (docs/robot-adapter.md is the prose).

A robot adapter is the process in the robot role of a cell: it consumes
``robot/setpoints`` and publishes ``robot/joint_states`` and ``sim/status``, and it holds
the liveliness token ``@alive/sim``. Our simulator (:mod:`vision_rc.services.sim`) is one,
:mod:`vision_rc.adapters.kinematic` is the reference one a team copies for its robot.

v2 adds authentication (:mod:`vision_rc.wire.auth`): given the run secret, an adapter
executes only chunks signed by the cell's own rc and refuses the rest as
:attr:`Refusal.UNSIGNED`, :attr:`Refusal.OTHER_RUN`, :attr:`Refusal.AUTH` or
:attr:`Refusal.REPLAYED`.
"""

from __future__ import annotations

from enum import StrEnum
from typing import Final

__all__ = [
    "CONTRACT_VERSION",
    "MIN_JOINT_STATE_RATE_HZ",
    "ROBOT_TOKEN",
    "STATUS_HEARTBEAT_S",
    "Refusal",
]

#: the version docs/robot-adapter.md describes
CONTRACT_VERSION: Final = 2
#: the liveliness token of the robot role (``vrc/<cell>/@alive/sim``): the rc waits for it
ROBOT_TOKEN: Final = "sim"
#: while it has no setpoint to run, an adapter repeats its ``sim/status`` at least this often
STATUS_HEARTBEAT_S: Final = 0.5
#: joint states at least this often while the adapter's clock runs (in its own stamps)
MIN_JOINT_STATE_RATE_HZ: Final = 10.0


class Refusal(StrEnum):
    """Why a setpoint chunk was refused: the keys of ``sim/status.refused`` (counters)."""

    #: not a valid SetpointChunk (or, in the reference adapter, the wrong number of joints)
    DECODE = "decode"
    #: ``sample_period_ns`` is not the adapter's controller period
    SAMPLE_PERIOD = "sample_period"
    #: starts after the next sample the adapter needs (a gap)
    DISCONTINUOUS = "discontinuous"
    #: a position or velocity limit, or (after an underrun) not starting at the held setpoint
    LIMITS = "limits"
    #: wholly before the next sample needed: a resend or a late chunk, dropped (not an error)
    REPEATED_OR_LATE = "repeated_or_late"
    # v2, checked first (the values of vision_rc.wire.auth.AuthFailure):
    #: no authentication tag (an adapter given the run secret takes signed chunks only)
    UNSIGNED = "unsigned"
    #: signed for another run: its ``run_id`` is not this run's
    OTHER_RUN = "other_run"
    #: the tag does not match the chunk's bytes under the run's key: forged or altered
    AUTH = "auth"
    #: a sequence number not above the last one taken: a signed chunk sent again
    REPLAYED = "replayed"
