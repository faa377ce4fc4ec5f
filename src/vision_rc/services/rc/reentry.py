"""Re-entry after a realtime underrun: what the sim holds, and the way back to the path.

The sim says in ``sim/status`` that it holds (``health = "underrun"``); from then on
nothing measured is trusted (:meth:`Reentry.hold_seen`). Once the sim's clock has passed
all that was sent, :meth:`Reentry.reenter` plans a hold, a quintic back onto the path and
the path from there on; the via-points measured off the path are left out.
"""

from __future__ import annotations

import logging
import time

import numpy as np
from numpy.typing import NDArray

from vision_rc.services.rc.state import OPEN, SentChunk
from vision_rc.services.rc.stream import LEAD_IN_SPEED, SetpointStream, quintic
from vision_rc.wire import messages as msg
from vision_rc.wire.status import Fault

__all__ = ["Reentry"]

log = logging.getLogger("vision_rc.services.rc")

FloatArray = NDArray[np.float64]


class Reentry(SetpointStream):
    """The chunks handed out (to resend and to hold), the windows off the path, re-entry."""

    def remember(self, start_sample: int, q: FloatArray, chunk: msg.SetpointChunk) -> None:
        """Keep a chunk handed to the sim: what it holds after an underrun, what to resend."""
        self.history.append(SentChunk(start_sample, q, chunk, time.monotonic()))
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

        One loop over the candidate knots, each tried and refused for a reason
        (too soon, too fast, a joint limit): kept together so the rule reads in one place.
        With no feasible return within two cycles, or an unknown held setpoint, the rc
        faults and the robot keeps holding.
        """
        N = self.N
        self.reentry_from = None
        hold_from = status.buffer_end
        q_hold = self._setpoint_at(hold_from - 1)
        if q_hold is None:
            self.raise_fault(Fault.REENTRY, f"the sim holds the setpoint of sample {hold_from - 1}"
                              ", which this rc no longer knows")
            return []
        first = max(hold_from, status.sample)  # the sim takes it from where its clock is
        move_from = max(move_from, first)
        rest = np.vstack([q_hold, q_hold])
        for _ in range(2 * self.n):
            knot, q = self.path_chunk()
            total = knot * N - move_from
            if total < N or self.fault is not None:
                continue
            ramp = quintic(q_hold, total, q, self.Ts)
            chunk = np.vstack([np.tile(q_hold, (move_from - first, 1)), ramp])
            fast = np.abs(np.diff(np.vstack([chunk, q[:1]]), axis=0)) / self.Ts
            if np.any(fast > LEAD_IN_SPEED * self.limits.velocity):
                continue
            if self.limits.violation(np.vstack([chunk, q]), rest, first) is not None:
                continue
            self.q_sent = chunk[-2:].copy()
            q = self.safe(q, knot * N)
            self.untrusted = [w for w in self.untrusted if not w[0] <= hold_from < w[1]]
            self.untrusted.append((hold_from, (knot + 1) * N))
            self.reentry_from = move_from
            text = (f"sim underrun: the robot holds from sample {hold_from}; re-entry from the "
                    f"held setpoint at sample {move_from}, back on the path at knot {knot} "
                    f"(sample {knot * N}); errors of the via-points in samples "
                    f"[{hold_from}, {(knot + 1) * N}) are left out")
            log.warning("%s", text)
            self.report.event(text)
            return [(first, chunk), (knot * N, q)]
        if self.fault is None:
            self.raise_fault(Fault.REENTRY, f"no return to the path within {2 * self.n} knots "
                              "keeps the joint limits")
        return []

    def hold_seen(self, hold_from: int) -> None:
        """The sim says it holds from ``hold_from``: nothing measured from there on is
        trusted until a re-entry says when the robot is back on the path."""
        if not any(lo <= hold_from < hi for lo, hi in self.untrusted):
            self.untrusted.append((hold_from, OPEN))

    def hold_ended(self, sample: int) -> None:
        """The sim follows setpoints again at ``sample`` without a re-entry of this rc (it
        took a chunk that started at its held setpoint): trusted again a knot later. Past
        the start of a re-entry's motion, that re-entry is done."""
        self.untrusted = [(lo, hi if hi != OPEN else sample + self.N)
                          for lo, hi in self.untrusted]
        if self.reentry_from is not None and sample >= self.reentry_from:
            self.reentry_from = None
