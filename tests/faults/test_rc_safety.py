"""Safety limits in the rc (issue 7): the workspace rc's real service loop, stepped
in-process on an in-memory bus, on the short cell of ``tests/data/record.toml``
(12 via-points, T = 0.1 s)."""

from __future__ import annotations

import dataclasses
import threading
from pathlib import Path

import numpy as np
import pytest

from vision_rc.config.launch import ServiceSpec, load_launch_file
from vision_rc.config.learned import load_learned, save_learned
from vision_rc.errors import ConfigError
from vision_rc.services.rc import RcLoop, WorkspaceRC
from vision_rc.wire import messages as m
from vision_rc.wire.status import Health
from vision_rc.wire.transport import MemoryBus

pytestmark = pytest.mark.faults

ROOT = Path(__file__).resolve().parents[2]
RECORD = ROOT / "tests" / "data" / "record.toml"


def _launch(tmp_path, rc_fields="", scenario_fields="", name="cell.toml"):
    text = RECORD.read_text().replace('config = "../../calib/cell.toml"',
                                      f'config = "{ROOT / "calib" / "cell.toml"}"')
    text = text.replace("[rc]\n", f"[rc]\n{rc_fields}\n")
    for line in scenario_fields.splitlines():
        key = line.split("=")[0].strip()
        text = "\n".join(ln for ln in text.splitlines() if not ln.startswith(f"{key} "))
    text = text.replace("[scenario]\n", f"[scenario]\n{scenario_fields}\n")
    path = tmp_path / name
    path.write_text(text)
    return load_launch_file(path)


def _error(rc, cycle, via, value):
    sched = rc.schedule
    return m.PoseError(sched.via_sample(cycle, via) * sched.Ts_ns, cycle, via,
                       np.asarray(value, dtype=float), 0.9, True, "").encode()


class Bench:
    """The rc's real service loop (:class:`RcLoop`) alone on an in-memory bus.

    The test plays the sim (one status: it is far ahead, so the lockstep loop never
    waits for it) and the tracker (each via-point's error goes out once its control point
    has, as the tracker's would); what the rc publishes is collected.
    """

    def __init__(self, launch):
        launch = dataclasses.replace(launch, services=(ServiceSpec("rc"),))
        self.bus = MemoryBus()
        probe = self.bus.transport()
        self.chunks: list[tuple[int, np.ndarray]] = []
        self.texts: list[str] = []
        probe.subscribe(m.ROBOT_SETPOINTS, callback=self._on_chunk)
        probe.subscribe(m.RC_STATUS, callback=lambda p: self.texts.append(
            m.RcStatus.decode(p).message))
        self.errors = probe.publisher(m.TRACKER_ERROR)
        self.loop = RcLoop(launch, self.bus.transport(), threading.Event())
        self.rc = self.loop.rc
        probe.publisher(m.SIM_STATUS).put(m.SimStatus(0, 0, 10**6).encode())
        assert self.loop.open()
        self.loop.begin()
        self.measured = 0  # the errors of stream knots before this one went out

    def _on_chunk(self, payload):
        chunk = m.SetpointChunk.decode(payload)
        self.chunks.append((chunk.knot, chunk.positions))

    def run(self, error_of, until, history=None):
        """Step the loop until ``until(rc)``; ``error_of(cycle, via)`` is the error the
        tracker sends for each via-point handed out. ``history`` collects every control
        point sent."""
        rc = self.rc
        while not until(rc):
            for s in range(self.measured, rc.j):  # handed out, not yet measured
                cycle, via = divmod(s, rc.n)
                self.errors.put(_error(rc, cycle, via, error_of(cycle, via)))
            self.measured = rc.j
            assert self.loop.step()
            if history is not None:
                history.update(rc.sent)

    def text(self):
        return " ".join(self.texts)


def _cycles_done(cycles):
    return lambda rc: rc.completed >= cycles - 1


def _setpoints(chunks):
    return np.vstack([q for _, q in chunks])


def test_no_control_point_leaves_its_deviation_bound(tmp_path):
    bench = Bench(_launch(tmp_path, "max_deviation_m = 0.01\nmax_deviation_deg = 1.0"))
    rc = bench.rc
    big = np.r_[0.03, -0.02, 0.02, 0.03, 0.0, -0.03]  # 40 mm and 2.4 deg each via-point
    bench.run(lambda c, v: big, until=lambda rc: rc.j >= 2 * rc.n)
    nominal = rc.rc.nominal_control_points
    sent = np.array([rc.sent[s] for s in range(rc.n, 2 * rc.n)])  # cycle 1
    delta = sent - nominal
    assert np.linalg.norm(delta[:, :3], axis=1).max() <= 0.01 + 1e-12
    assert np.linalg.norm(delta[:, 3:], axis=1).max() <= np.radians(1.0) + 1e-12
    assert np.linalg.norm(delta[:, :3], axis=1).max() > 0.0099  # it did push to the bound
    # no wind-up: what the learning law holds is the bounded point, not beyond it
    held = rc.rc.control_points - nominal
    assert np.linalg.norm(held[:, :3], axis=1).max() <= 0.01 + 1e-12
    assert rc.stats[1].bounded > 0
    assert "bounded to 10 mm / 1 deg from nominal" in bench.text()
    assert rc.health is Health.OK


def test_default_bound_is_50_mm_and_5_deg():
    launch = load_launch_file(ROOT / "services" / "cell.toml")
    assert launch.safety.max_deviation_m == 0.05
    assert launch.safety.max_deviation_rad == pytest.approx(np.radians(5.0))


def _limits_ok(rc, q, before):
    return rc.limits.violation(q, before, 0) is None


def _two_cycles_and_a_bit(rc):
    return rc.j >= 3 * rc.n - rc.r


def test_a_chunk_beyond_the_acceleration_limit_is_not_sent_and_the_robot_brakes(tmp_path):
    probe = WorkspaceRC(_launch(tmp_path, name="probe.toml"))
    q0 = _setpoints(probe.start() + [probe.next_chunk() for _ in range(2 * probe.n)])
    acc = np.abs(np.diff(q0, n=2, axis=0)).max(axis=0) / probe.Ts**2
    limit = 1.2 * acc  # the nominal path keeps it; a 30 mm correction at one via does not
    # the outlier gate would hold a lone 30 mm jump back; open it, it is not tested here
    bench = Bench(_launch(tmp_path, "outlier_gate_m = 1.0\njoint_acceleration_limit = [" +
                          ", ".join(f"{a:.6g}" for a in limit) + "]"))
    rc = bench.rc
    kick = np.r_[0.0, 0.0, 0.03, 0.0, 0.0, 0.0]
    bench.run(lambda c, v: kick if (c, v) == (0, 5) else np.zeros(6), _two_cycles_and_a_bit)
    assert rc.health is Health.FAULT_JOINT_LIMITS
    q = _setpoints(bench.chunks)
    # everything sent keeps every limit, the stop included
    assert _limits_ok(rc, q[2:], q[:2])
    # ... and the robot ends at rest (the last safe reference, held)
    tail = q[-rc.N:]
    np.testing.assert_array_equal(tail, np.tile(tail[-1], (rc.N, 1)))
    assert not rc.learning
    text = bench.text()
    assert "joint_limits: setpoint chunk refused" in text and "acceleration limit" in text
    assert '"fault":"fault:joint_limits"' in text


def test_an_unreachable_pose_holds_the_last_safe_reference_and_faults(tmp_path):
    # bounds wide open so the learning can ask for a pose the arm cannot reach
    bench = Bench(_launch(tmp_path, "max_deviation_m = 5.0\nmax_deviation_deg = 90.0"))
    rc = bench.rc
    away = np.r_[1.5, 1.5, 1.5, 0.0, 0.0, 0.0]  # 2.6 m off: out of reach
    bench.run(lambda c, v: away, _two_cycles_and_a_bit)
    assert rc.health is Health.FAULT_UNREACHABLE
    q = _setpoints(bench.chunks)
    assert _limits_ok(rc, q[2:], q[:2])
    assert np.all(np.isfinite(q))
    np.testing.assert_array_equal(q[-1], q[-rc.N])  # held
    assert "unreachable: IK" in bench.text()


def test_divergence_guard_freezes_learning_and_restores_the_best_cycle(tmp_path):
    bench = Bench(_launch(tmp_path))
    rc = bench.rc
    size = {0: 0.002, 1: 0.003, 2: 0.0045}  # grows twice running, then 1 mm

    def error(cycle, via):
        return np.r_[size.get(cycle, 0.001), 0.0, 0.0, 0.0, 0.0, 0.0]

    sent = {}
    bench.run(error, _cycles_done(5), sent)
    assert rc.guard.frozen and rc.guard.best_cycle == 0
    assert "grew 2 cycles running" in rc.frozen_reason
    cycle0 = np.array([sent[i] for i in range(rc.n)])  # what ran in cycle 0
    np.testing.assert_array_equal(rc.guard.best_control_points, cycle0)
    # after the freeze every control point handed out is cycle 0's again
    later = range(rc.j - rc.n, rc.j)
    np.testing.assert_allclose(np.array([sent[s] for s in later]),
                               cycle0[[s % rc.n for s in later]], atol=1e-12)
    # errors after the freeze are not used
    assert rc.stats[4].ignored > 0 and rc.stats[4].used == 0
    text = bench.text()
    assert "divergence guard" in text and '"frozen"' in text


def test_noise_at_the_error_floor_does_not_trip_the_guard(tmp_path):
    bench = Bench(_launch(tmp_path))
    size = [0.0002, 0.0003, 0.0005, 0.0008]  # grows, but below 1 mm
    bench.run(lambda c, v: np.r_[0.0, size[min(c, 3)], 0.0, 0.0, 0.0, 0.0], _cycles_done(4))
    rc = bench.rc
    assert not rc.guard.frozen and rc.stats[3].used == rc.n


def test_learned_control_points_save_load_and_apply_without_adaptation(tmp_path):
    train = Bench(_launch(tmp_path, name="train.toml"))
    train.run(lambda c, v: np.r_[0.004, -0.002, 0.001, 0.0, 0.01, 0.0], _cycles_done(2))
    trained = train.rc
    path = tmp_path / "learned.json"
    save_learned(path, trained.learned())
    learned = load_learned(path)
    assert learned.cycles_trained >= 2
    moved = learned.control_points - trained.rc.nominal_control_points
    assert np.abs(moved).max() > 1e-3

    bench = Bench(_launch(tmp_path, f'learned = "{path}"\nlearning = false',
                          name="replay.toml"))
    bench.run(lambda c, v: np.r_[0.004, 0.0, 0.0, 0.0, 0.0, 0.0], _cycles_done(2))
    replay = bench.rc
    sent = np.array([replay.sent[s] for s in range(replay.j - replay.n, replay.j)])
    order = [s % replay.n for s in range(replay.j - replay.n, replay.j)]
    np.testing.assert_allclose(sent, learned.control_points[order], atol=1e-12)
    assert sum(st.used for st in replay.stats.values()) == 0
    assert sum(st.ignored for st in replay.stats.values()) > 0
    assert "learned control points applied as they are" in bench.text()


def test_learned_file_for_another_path_is_refused_naming_the_field(tmp_path):
    trained = WorkspaceRC(_launch(tmp_path, name="train.toml"))
    trained.start()
    path = tmp_path / "learned.json"
    save_learned(path, trained.learned())
    other = _launch(tmp_path, f'learned = "{path}"', scenario_fields="n = 16", name="n16.toml")
    with pytest.raises(ConfigError, match=r"learned.json: via_points: learned for shape"):
        WorkspaceRC(other)
    with pytest.raises(ConfigError, match="no such file"):
        WorkspaceRC(_launch(tmp_path, f'learned = "{tmp_path / "none.json"}"',
                            name="none.toml"))
