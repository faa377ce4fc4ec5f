"""The workspace rc's bookkeeping: what it uses, leaves out and refuses, and its setpoints."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from vision_rc.config.launch import load_launch_file
from vision_rc.services.rc import WorkspaceRC
from vision_rc.wire import messages as m
from vision_rc.wire.status import Health

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def launch():
    return load_launch_file(ROOT / "tests" / "data" / "record.toml")


@pytest.fixture
def rc(launch):
    rc = WorkspaceRC(launch)
    rc.start()
    for _ in range(14):  # hand out cycle 0 and the start of cycle 1
        rc.next_chunk()
    return rc


def _error(rc, cycle, via, accepted=True, stamp=None, value=1e-3):
    sched = rc.schedule
    stamp = sched.via_sample(cycle, via) * sched.Ts_ns if stamp is None else stamp
    return m.PoseError(stamp, cycle, via, np.full(6, value), 0.9, accepted,
                       "" if accepted else "no_marker").encode()


def test_used_rejected_and_refused_are_counted_apart(rc):
    rc.take(_error(rc, 0, 0))
    rc.take(_error(rc, 0, 1, accepted=False))
    rc.take(_error(rc, 0, 0))  # repeated
    rc.take(_error(rc, 0, 2, stamp=5))  # stamp does not match the via-point instant
    rc.take(_error(rc, 0, 99))  # no such via-point
    rc.take(_error(rc, 5, 0))  # from the future
    rc.take(b"\x00garbage")
    assert rc.stats[0].used == 1 and rc.stats[0].rejected == 1
    assert rc.stats[0].rejected_reasons == {"no_marker": 1}
    assert rc.refused == {"repeated_or_late": 1, "stamp": 1, "via_index": 1, "future": 1,
                          "decode": 1}


def test_a_rejected_measurement_changes_nothing(launch):
    """A refusal is left out of the update, it is not a zero error: the control points
    come out exactly as if the message had never arrived."""
    a, b = WorkspaceRC(launch), WorkspaceRC(launch)
    for rc in (a, b):
        rc.start()
        for _ in range(10):
            rc.next_chunk()
    a.take(_error(a, 0, 3, accepted=False, value=0.0))
    for _ in range(8):
        _, qa = a.next_chunk()
        _, qb = b.next_chunk()
        np.testing.assert_array_equal(qa, qb)


def test_an_error_moves_the_next_cycle(launch):
    a, b = WorkspaceRC(launch), WorkspaceRC(launch)
    for rc in (a, b):
        rc.start()
        for _ in range(10):
            rc.next_chunk()
    a.take(_error(a, 0, 3, value=2e-3))
    moved = False
    for _ in range(14):
        _, qa = a.next_chunk()
        _, qb = b.next_chunk()
        moved |= bool(np.abs(qa - qb).max() > 1e-6)
    assert moved


def test_needed_and_missing(rc):
    # j = 15: control point 15 (cycle 1, via 3) needs stream knots up to 15 - 12 + 4 = 7
    needed = rc.needed()
    assert needed == list(range(0, 8))
    rc.take(_error(rc, 0, 0))
    rc.give_up(rc.needed())
    assert rc.stats[0].missing == 7 and rc.needed() == []
    rc.take(_error(rc, 0, 4))  # arrives after the rc gave up on it
    assert rc.refused["repeated_or_late"] == 1


def test_setpoints_are_continuous_and_within_limits(launch):
    rc = WorkspaceRC(launch)
    chunks = rc.start() + [rc.next_chunk() for _ in range(20)]
    knots = [k for k, _ in chunks]
    assert knots == list(range(len(chunks)))
    q = np.vstack([c for _, c in chunks])
    np.testing.assert_allclose(q[0], rc.home, atol=1e-3)
    speed = np.abs(np.diff(np.vstack([rc.home, q]), axis=0)) / rc.Ts
    assert np.all(speed <= rc.robot.limits.velocity)
    assert np.all((q >= rc.robot.limits.lower) & (q <= rc.robot.limits.upper))
    assert rc.health is Health.OK
