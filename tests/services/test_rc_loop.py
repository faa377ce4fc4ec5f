"""The rc's service loop, one step at a time, alone on an in-memory bus (the test plays
the sim and the tracker)."""

from __future__ import annotations

import dataclasses
import threading
from pathlib import Path

import numpy as np
import pytest

from vision_rc.config.launch import ServiceSpec, load_launch_file
from vision_rc.services.rc import RcLoop
from vision_rc.wire import messages as m
from vision_rc.wire.status import Health, Mode
from vision_rc.wire.transport import MemoryBus

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def launch():
    launch = load_launch_file(ROOT / "tests" / "data" / "record.toml")
    return dataclasses.replace(launch, services=(ServiceSpec("rc"),))


class Cell:
    """The bus, what the rc publishes, and the rc's loop."""

    def __init__(self, launch, sim_knot=10**6):
        self.bus = MemoryBus()
        probe = self.bus.transport()
        self.chunks: list[m.SetpointChunk] = []
        self.statuses: list[m.RcStatus] = []
        probe.subscribe(m.ROBOT_SETPOINTS,
                        callback=lambda p: self.chunks.append(m.SetpointChunk.decode(p)))
        probe.subscribe(m.RC_STATUS, callback=lambda p: self.statuses.append(
            m.RcStatus.decode(p)))
        self.errors = probe.publisher(m.TRACKER_ERROR)
        self.stop = threading.Event()
        self.loop = RcLoop(launch, self.bus.transport(), self.stop)
        if sim_knot is not None:
            probe.publisher(m.SIM_STATUS).put(m.SimStatus(0, 0, sim_knot).encode())
        assert self.loop.open()
        self.loop.begin()

    def measure(self, cycle, via, value=1e-3):
        sched = self.loop.rc.schedule
        self.errors.put(m.PoseError(sched.via_sample(cycle, via) * sched.Ts_ns, cycle, via,
                                    np.full(6, value), 0.9, True, "").encode())


def test_each_step_hands_out_one_control_point_and_says_so(launch):
    cell = Cell(launch)
    rc = cell.loop.rc
    before, statuses = len(cell.chunks), len(cell.statuses)
    assert cell.loop.step()
    assert rc.j == 2 and len(cell.chunks) == before + 1
    chunk = cell.chunks[-1]
    assert chunk.knot == rc.schedule.first_cyclic_knot + 1 and chunk.cycle == 0
    status = cell.statuses[-1]
    assert len(cell.statuses) == statuses + 1
    assert status.mode == Mode.LOCKSTEP and status.health == Health.OK and status.learning


def test_an_error_that_is_in_goes_into_the_update_at_the_next_step(launch):
    cell = Cell(launch)
    rc = cell.loop.rc
    cell.measure(0, 0)
    assert cell.loop.step()
    assert rc.stats[0].used == 1
    assert '"used":[[0,0]]' in cell.statuses[-1].message


def test_a_step_gives_up_on_an_error_that_never_comes(launch):
    cell = Cell(dataclasses.replace(launch, error_timeout_s=0.0))
    rc = cell.loop.rc
    # control point n - r is the first that needs a measured error (stream knot 0's)
    while rc.j < rc.n - rc.r:
        assert cell.loop.step()
    assert rc.stats[0].missing == 0
    assert cell.loop.step()
    assert rc.stats[0].missing == 1 and 0 not in rc.needed()


def test_a_stop_while_the_sim_is_behind_ends_the_loop_and_sends_nothing(launch):
    cell = Cell(launch, sim_knot=None)  # the sim never says where it is
    sent = len(cell.chunks)
    cell.stop.set()
    assert not cell.loop.step()
    assert len(cell.chunks) == sent
