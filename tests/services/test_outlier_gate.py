"""The rc's outlier gate: one jump held back, a lasting step accepted as the new level."""

from __future__ import annotations

import numpy as np

from vision_rc.services.rc import OutlierGate
from vision_rc.wire.status import Verdict

COMMANDED = np.zeros(6)


def _gate() -> OutlierGate:
    gate = OutlierGate(0.005, np.radians(0.5), persist=3)
    for via in range(6):  # a trusted error for every via-point
        verdict, _ = gate.check(0, via, np.full(6, 1e-4), COMMANDED, via)
        assert verdict is Verdict.USED
    return gate


def test_a_single_jump_is_held_back_and_the_next_good_error_is_used():
    gate = _gate()
    jump = np.r_[0.03, 0.0, 0.0, 0.0, 0.0, 0.0]
    assert gate.check(1, 0, np.full(6, 1e-4) + jump, COMMANDED, 6) == (Verdict.HELD, None)
    assert gate.check(1, 1, np.full(6, 1e-4), COMMANDED, 7) == (Verdict.USED, None)


def test_persist_aligned_jumps_are_a_lasting_step_reported_once():
    gate = _gate()
    step = np.r_[0.0, 0.02, 0.0, 0.0, 0.0, 0.0]
    verdicts, events = [], []
    for via in range(5):
        verdict, event = gate.check(1, via, np.full(6, 1e-4) + step, COMMANDED, 6 + via)
        verdicts.append(verdict)
        if event is not None:
            events.append(event)
    assert verdicts == [Verdict.HELD, Verdict.HELD, Verdict.USED, Verdict.USED, Verdict.USED]
    assert len(events) == 1 and (events[0].cycle, events[0].via_index) == (1, 0)
    np.testing.assert_allclose(events[0].step, step)


def test_jumps_in_other_directions_do_not_add_up_to_a_step():
    gate = _gate()
    for via, direction in enumerate((1.0, -1.0, 1.0, -1.0)):
        error = np.full(6, 1e-4) + np.r_[0.03 * direction, 0.0, 0.0, 0.0, 0.0, 0.0]
        assert gate.check(1, via, error, COMMANDED, 6 + via) == (Verdict.HELD, None)
