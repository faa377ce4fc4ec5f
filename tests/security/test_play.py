"""``vision-rc play`` cannot move a robot by mistake: it leaves the command keys out
unless ``--commands``, publishes nothing into a cell whose rc is alive unless
``--into-live-cell``, and a recorded chunk played with ``--commands`` into a sim that
holds this run's secret is refused (it was signed for another run)."""

from __future__ import annotations

import threading

import numpy as np
import pytest
from security_procs import ROOT, cli

from vision_rc.config.launch import DEFAULT_LAUNCH_FILE, load_launch_file
from vision_rc.services.recorder import McapRecorder
from vision_rc.wire import messages as m
from vision_rc.wire.auth import ChunkSigner, RunSecret
from vision_rc.wire.transport import TransportConfig, ZenohTransport

pytestmark = [pytest.mark.integration]

WAIT_S = 120.0
CHUNKS = 5


@pytest.fixture
def recorded(tmp_path):
    """A log of an earlier run: its rc's signed chunks from home and the sim's statuses."""
    cfg = load_launch_file(ROOT / DEFAULT_LAUNCH_FILE).cell_config
    Ts_ns, home = round(cfg.Ts * 1e9), np.asarray(cfg.home, dtype=float)
    signer = ChunkSigner(RunSecret.new())
    path = tmp_path / "earlier.mcap"
    with open(path, "wb") as f:
        rec = McapRecorder(f)
        for k in range(CHUNKS):
            t = (k + 1) * 50 * Ts_ns
            rec.write(m.ROBOT_SETPOINTS, signer.sign(
                m.SetpointChunk(50 * k, Ts_ns, np.tile(home, (50, 1)))), t)
            rec.write(m.SIM_STATUS, m.SimStatus(t, 50 * k, 0).encode(), t)
        rec.finish()
    return path


class Inbox:
    """What arrives on some channels, counted."""

    def __init__(self, transport: ZenohTransport, *names: str) -> None:
        self.cond = threading.Condition()
        self.got: dict[str, list[bytes]] = {name: [] for name in names}
        for name in names:
            transport.subscribe(name, callback=self._into(name))

    def _into(self, name: str):
        def deliver(payload: bytes) -> None:
            with self.cond:
                self.got[name].append(payload)
                self.cond.notify_all()
        return deliver

    def wait_for(self, name: str, count: int) -> bool:
        with self.cond:
            return self.cond.wait_for(lambda: len(self.got[name]) >= count, WAIT_S)


def test_play_leaves_the_command_keys_out_by_default(recorded, entry):
    with ZenohTransport(TransportConfig(entry=entry)) as transport:
        inbox = Inbox(transport, m.ROBOT_SETPOINTS, m.SIM_STATUS)
        transport.declare_alive("probe")
        play = cli("play", str(recorded), "--rate", "0", "--entry", entry, "--wait-for", "probe")
        out, _ = play.communicate(timeout=WAIT_S)
        assert play.returncode == 0, out
        assert inbox.wait_for(m.SIM_STATUS, CHUNKS), out
    assert inbox.got[m.ROBOT_SETPOINTS] == []
    assert f"published {CHUNKS} messages" in out and "command keys left out" in out


def test_play_refuses_a_command_topic_asked_for_without_commands(recorded, entry):
    play = cli("play", str(recorded), "--topics", "robot/setpoints", "--entry", entry)
    out, _ = play.communicate(timeout=WAIT_S)
    assert play.returncode == 2
    assert "robot/setpoints moves the robot" in out and "--commands" in out


def test_play_publishes_nothing_into_a_cell_whose_rc_is_alive(recorded, entry):
    with ZenohTransport(TransportConfig(entry=entry)) as transport:
        inbox = Inbox(transport, m.ROBOT_SETPOINTS, m.SIM_STATUS)
        transport.declare_alive("rc")
        play = cli("play", str(recorded), "--rate", "0", "--commands", "--entry", entry)
        out, _ = play.communicate(timeout=WAIT_S)
    assert play.returncode == 2, out
    assert "@alive/rc" in out and "--into-live-cell" in out
    assert inbox.got == {m.ROBOT_SETPOINTS: [], m.SIM_STATUS: []}


def test_play_into_a_live_cell_when_told_so(recorded, entry):
    with ZenohTransport(TransportConfig(entry=entry)) as transport:
        inbox = Inbox(transport, m.SIM_STATUS)
        transport.declare_alive("rc")
        play = cli("play", str(recorded), "--rate", "0", "--entry", entry, "--into-live-cell",
                   "--wait-for", "rc")
        out, _ = play.communicate(timeout=WAIT_S)
        assert play.returncode == 0, out
        assert inbox.wait_for(m.SIM_STATUS, CHUNKS)


def test_recorded_chunks_played_with_commands_into_a_sim_of_another_run_move_nothing(
        recorded, entry, secret_file, processes):
    with ZenohTransport(TransportConfig(entry=entry)) as transport:
        statuses = Inbox(transport, m.SIM_STATUS)
        sim = cli("service", "sim", "--alone", "--camera-rate", "0", "--entry", entry,
                  "--secret-file", str(secret_file))
        processes.append(sim)
        assert not transport.watch_alive().wait_for({"sim"}, WAIT_S)
        play = cli("play", str(recorded), "--rate", "0", "--entry", entry, "--commands",
                   "--topics", "robot/setpoints", "--wait-for", "sim")
        out, _ = play.communicate(timeout=WAIT_S)
        assert play.returncode == 0, out

        def refused() -> m.SimStatus | None:
            for payload in reversed(statuses.got[m.SIM_STATUS]):
                status = m.SimStatus.decode(payload)
                if status.refused.get("other_run") == CHUNKS:
                    return status
            return None

        with statuses.cond:
            assert statuses.cond.wait_for(lambda: refused() is not None, WAIT_S)
            status = refused()
    assert status is not None and (status.sample, status.buffer_end) == (0, 0)
