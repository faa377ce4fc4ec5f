"""The reference adapter's contract logic, without a network (its robot and its loop on
the in-memory transport)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from vision_rc.adapters.contract import Refusal
from vision_rc.adapters.kinematic import KinematicAdapter, KinematicRobot
from vision_rc.config.launch import DEFAULT_LAUNCH_FILE, load_launch_file
from vision_rc.kinematics import RobotModel
from vision_rc.wire import messages as msg
from vision_rc.wire.status import Health, Mode
from vision_rc.wire.transport import MemoryBus

ROOT = Path(__file__).resolve().parents[2]
TS_NS = 1_000_000


@pytest.fixture(scope="module")
def model() -> RobotModel:
    cfg = load_launch_file(ROOT / DEFAULT_LAUNCH_FILE).cell_config
    return RobotModel(cfg.urdf, cfg.flange_link)


@pytest.fixture
def robot(model) -> KinematicRobot:
    return KinematicRobot(model, TS_NS, np.full(model.nq, 0.1))


def chunk(start: int, rows, period_ns: int = TS_NS) -> bytes:
    return msg.SetpointChunk(start, period_ns, np.asarray(rows, dtype=float)).encode()


def hold(robot: KinematicRobot, n: int) -> np.ndarray:
    return np.tile(robot.q, (n, 1))


def test_a_chunk_is_followed_exactly_and_the_robot_holds_after_it(robot):
    rows = hold(robot, 5)
    rows[:, 0] += 1e-4 * np.arange(1, 6)
    assert robot.accept(chunk(0, rows)) is None and robot.buffer_end == 5
    for _ in range(7):
        robot.step()
    np.testing.assert_array_equal(robot.q, rows[-1])
    assert robot.holding and robot.health == Health.UNDERRUN and robot.underruns == 2


def test_an_overlapping_chunk_continues_from_the_sample_needed(robot):
    robot.accept(chunk(0, hold(robot, 10)))
    rows = hold(robot, 10)
    assert robot.accept(chunk(5, rows)) is None
    assert robot.buffer_end == 15 and not robot.refused


def test_a_chunk_wholly_behind_is_counted_as_repeated_or_late(robot):
    robot.accept(chunk(0, hold(robot, 10)))
    assert robot.accept(chunk(0, hold(robot, 10))) == Refusal.REPEATED_OR_LATE
    assert robot.refused == {Refusal.REPEATED_OR_LATE: 1} and robot.buffer_end == 10


@pytest.mark.parametrize(("start", "period", "change", "reason"), [
    (3, TS_NS, 0.0, Refusal.DISCONTINUOUS),
    (0, 2 * TS_NS, 0.0, Refusal.SAMPLE_PERIOD),
    (0, TS_NS, 10.0, Refusal.LIMITS),   # beyond the position limit
    (0, TS_NS, 0.5, Refusal.LIMITS),    # 500 rad/s from the last setpoint
])
def test_a_bad_chunk_is_refused_whole_with_its_reason(robot, start, period, change, reason):
    rows = hold(robot, 10)
    rows[-1, 0] += change
    assert robot.accept(chunk(start, rows, period)) == reason
    assert robot.refused == {reason: 1} and robot.buffer_end == 0
    robot.step()
    np.testing.assert_array_equal(robot.q, np.full(robot.model.nq, 0.1))


def test_after_an_underrun_a_chunk_must_start_at_the_held_setpoint(robot):
    robot.accept(chunk(0, hold(robot, 2)))
    for _ in range(4):
        robot.step()
    moved = hold(robot, 3)
    moved[:, 0] += 1e-3
    assert robot.accept(chunk(4, moved)) == Refusal.LIMITS
    assert robot.accept(chunk(4, hold(robot, 3))) is None and not robot.holding


def test_lockstep_runs_exactly_as_far_as_the_buffer_and_says_where_it_ends(robot):
    bus = MemoryBus()
    seen = bus.transport()
    statuses = seen.subscribe(msg.SIM_STATUS)
    states = seen.subscribe(msg.ROBOT_JOINT_STATES)
    adapter = KinematicAdapter(robot, bus.transport(), Mode.LOCKSTEP, rate_hz=100.0,
                               knot_samples=100)
    seen.publisher(msg.ROBOT_SETPOINTS).put(chunk(0, hold(robot, 250)))
    for _ in range(5):
        adapter.step(timeout=0.0)
    assert robot.sample == 250
    status = msg.SimStatus.decode(statuses.recv(timeout=1.0))
    while (payload := statuses.try_recv()) is not None:
        status = msg.SimStatus.decode(payload)
    assert (status.sample, status.knot, status.buffer_end, status.health) == (
        250, 2, 250, Health.OK)
    stamps = []
    while (payload := states.try_recv()) is not None:
        stamps.append(msg.JointStates.decode(payload).stamp_ns)
    assert stamps == [k * 10 * TS_NS for k in range(1, 26)]  # 100 Hz of its own clock


# ---------------------------------------------------------------- authentication (v2)

def signed(signer, start: int, rows) -> bytes:
    return signer.sign(msg.SetpointChunk(start, TS_NS, np.asarray(rows, dtype=float)))


def test_given_the_run_secret_only_the_runs_chunks_are_buffered_each_once(robot):
    from vision_rc.wire.auth import ChunkSigner, ChunkVerifier, RunSecret

    secret = RunSecret.new()
    robot.verifier = ChunkVerifier(secret)
    genuine = ChunkSigner(secret)
    first = signed(genuine, 0, hold(robot, 10))
    assert robot.accept(first) is None and robot.buffer_end == 10
    forged = ChunkSigner(RunSecret(secret.run_id, RunSecret.new().key))
    forged.seq = genuine.seq
    refusals = [robot.accept(signed(forged, 10, hold(robot, 10))),
                robot.accept(first),
                robot.accept(signed(ChunkSigner(RunSecret.new()), 10, hold(robot, 10))),
                robot.accept(chunk(10, hold(robot, 10)))]
    assert refusals == [Refusal.AUTH, Refusal.REPLAYED, Refusal.OTHER_RUN, Refusal.UNSIGNED]
    assert robot.buffer_end == 10  # nothing of them buffered
    assert dict(robot.refused) == {"auth": 1, "replayed": 1, "other_run": 1, "unsigned": 1}
    assert robot.accept(signed(genuine, 10, hold(robot, 10))) is None
    assert robot.buffer_end == 20
