"""A free-running camera slower than the adapter contract's joint-state rate: the sim renders
only the frames that are due (every via-point instant and every ``1 / camera_rate_hz``) and
still publishes joint states and tf at least every 100 ms of sim time (MIN_JOINT_STATE_RATE_HZ).
Driven as the sim service runs (SimService over the in-memory transport)."""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest

from vision_rc.adapters.contract import MIN_JOINT_STATE_RATE_HZ
from vision_rc.config.launch import load_launch_file
from vision_rc.services.sim import SimService
from vision_rc.wire import messages as m
from vision_rc.wire.transport import MemoryBus

DATA = Path(__file__).resolve().parents[1] / "data"
SAMPLES = 2600


def _stamps(camera_rate_hz: float) -> tuple[dict[str, list[int]], SimService]:
    from vision_rc.sim.cell import Cell

    launch = load_launch_file(DATA / "record.toml", {"sim.camera_rate_hz": camera_rate_hz})
    bus = MemoryBus()
    stamps: dict[str, list[int]] = defaultdict(list)

    def keep(name: str, payload: bytes) -> None:
        if name in (m.CAMERA_RGB, m.ROBOT_JOINT_STATES):
            stamps[name].append(int(m.decode(name, payload).stamp_ns))

    bus.transport().subscribe_cell(keep)
    cfg = launch.cell_config
    with Cell(cfg, np.random.default_rng(launch.seed), mode=cfg.mode) as cell:
        sim = SimService(launch, bus.transport(), cell)
        hold = np.tile(cell.home, (SAMPLES, 1))
        assert sim.accept(m.SetpointChunk(0, cell.Ts_ns, hold).encode())
        sim.advance(SAMPLES)
    return stamps, sim


@pytest.fixture(scope="module")
def at_2_hz() -> tuple[dict[str, list[int]], SimService]:
    return _stamps(2.0)


def test_only_the_frames_that_are_due_are_rendered(at_2_hz) -> None:
    stamps, sim = at_2_hz
    Ts_ns = sim.cell.Ts_ns
    for stamp in stamps[m.CAMERA_RGB]:
        k = stamp // Ts_ns
        assert k % 500 == 0 or sim.schedule.via_at(k) is not None, f"a frame at sample {k}"
    assert {0, 500, 1000, 1500, 2000, 2500} <= {s // Ts_ns for s in stamps[m.CAMERA_RGB]}


def test_joint_states_come_at_the_contracts_rate_between_the_frames(at_2_hz) -> None:
    stamps, _ = at_2_hz
    gaps = np.diff(stamps[m.ROBOT_JOINT_STATES]) * 1e-9
    assert len(stamps[m.ROBOT_JOINT_STATES]) > len(stamps[m.CAMERA_RGB])
    assert gaps.max() <= 1.0 / MIN_JOINT_STATE_RATE_HZ + 1e-9
    assert set(stamps[m.CAMERA_RGB]) <= set(stamps[m.ROBOT_JOINT_STATES])


def test_a_camera_at_the_contracts_rate_publishes_joint_states_with_its_frames_only() -> None:
    stamps, _ = _stamps(MIN_JOINT_STATE_RATE_HZ)
    assert stamps[m.ROBOT_JOINT_STATES] == stamps[m.CAMERA_RGB]
