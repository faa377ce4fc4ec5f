"""The sim as a process on loopback zenoh, given the run secret: a well-formed forged
chunk, a replayed chunk and a chunk of another run are refused with nothing executed
(the sim's sample and buffer stay where they were) and counted by reason; the run's own
chunks go on being taken. Without a secret the sim does not start unless --insecure."""

from __future__ import annotations

import threading
from collections.abc import Callable

import numpy as np
import pytest
from security_procs import ROOT, cli

from vision_rc.config.launch import DEFAULT_LAUNCH_FILE, load_launch_file
from vision_rc.wire import messages as m
from vision_rc.wire.auth import ChunkSigner, RunSecret
from vision_rc.wire.transport import TransportConfig, ZenohTransport

pytestmark = [pytest.mark.integration]

#: the bound of each wait for the sim (s); a slow machine takes longer, never fails sooner
WAIT_S = 120.0


class Statuses:
    """Every ``sim/status`` as it comes."""

    def __init__(self, transport: ZenohTransport) -> None:
        self.cond = threading.Condition()
        self.all: list[m.SimStatus] = []
        transport.subscribe(m.SIM_STATUS, callback=self._on)

    def _on(self, payload: bytes) -> None:
        with self.cond:
            self.all.append(m.SimStatus.decode(payload))
            self.cond.notify_all()

    def wait(self, predicate: Callable[[m.SimStatus], bool]) -> m.SimStatus:
        """The first status from now on that satisfies ``predicate``."""
        with self.cond:
            seen = len(self.all)
            assert self.cond.wait_for(lambda: any(predicate(s) for s in self.all[seen:]),
                                      WAIT_S), f"no such sim/status; the last: {self.all[-1:]}"
            return next(s for s in self.all[seen:] if predicate(s))


def test_forged_replayed_and_other_run_chunks_are_refused_and_nothing_moves(
        processes, secret_file, entry):
    cfg = load_launch_file(ROOT / DEFAULT_LAUNCH_FILE).cell_config
    Ts_ns = round(cfg.Ts * 1e9)
    home = np.asarray(cfg.home, dtype=float)
    secret = RunSecret.load(secret_file)
    rc = ChunkSigner(secret)

    def hold(start: int, n: int = 50) -> m.SetpointChunk:
        return m.SetpointChunk(start, Ts_ns, np.tile(home, (n, 1)))

    with ZenohTransport(TransportConfig(entry=entry)) as transport:
        statuses = Statuses(transport)
        setpoints = transport.publisher(m.ROBOT_SETPOINTS)
        sim = cli("service", "sim", "--alone", "--camera-rate", "0", "--entry", entry,
                  "--secret-file", str(secret_file))
        processes.append(sim)
        assert not transport.watch_alive().wait_for({"sim"}, WAIT_S), "the sim is not alive"
        assert setpoints.wait_matched(WAIT_S)

        setpoints.put(rc.sign(hold(0)))
        statuses.wait(lambda s: s.sample == 50)
        captured = rc.sign(hold(100))  # a gap now: refused as discontinuous, seq used
        setpoints.put(captured)
        statuses.wait(lambda s: s.refused.get("discontinuous") == 1)
        setpoints.put(rc.sign(hold(50)))
        statuses.wait(lambda s: s.sample == 100 and s.buffer_end == 100)

        # sample 100 is what the sim needs: each of these would continue the stream
        setpoints.put(captured)
        replayed = statuses.wait(lambda s: s.refused.get("replayed") == 1)
        forger = ChunkSigner(RunSecret(secret.run_id, RunSecret.new().key))
        forger.seq = rc.seq  # the next sequence number, this run's id: only the key is wrong
        setpoints.put(forger.sign(hold(100)))
        forged = statuses.wait(lambda s: s.refused.get("auth") == 1)
        setpoints.put(ChunkSigner(RunSecret.new()).sign(hold(100)))
        other = statuses.wait(lambda s: s.refused.get("other_run") == 1)
        setpoints.put(hold(100).encode())
        unsigned = statuses.wait(lambda s: s.refused.get("unsigned") == 1)
        for status in (replayed, forged, other, unsigned):
            assert (status.sample, status.buffer_end) == (100, 100)

        setpoints.put(rc.sign(hold(100)))  # the run's own rc goes on
        last = statuses.wait(lambda s: s.sample == 150)
        assert last.refused == {"discontinuous": 1, "replayed": 1, "auth": 1,
                                "other_run": 1, "unsigned": 1}
        sim.terminate()
        log, _ = sim.communicate(timeout=WAIT_S)
    assert sim.returncode == 0, log
    for reason in ("replayed", "auth", "other_run", "unsigned"):
        assert f"setpoint chunk refused ({reason})" in log
    assert secret.key.hex() not in log


def test_a_sim_without_a_secret_refuses_to_start_naming_the_options(entry):
    sim = cli("service", "sim", "--alone", "--entry", entry)
    log, _ = sim.communicate(timeout=WAIT_S)
    assert sim.returncode == 2
    assert "--secret-file" in log and "--insecure" in log and "VISION_RC_SECRET_FILE" in log


def test_an_rc_without_a_secret_refuses_to_start(entry):
    rc = cli("service", "rc", "--entry", entry)
    log, _ = rc.communicate(timeout=WAIT_S)
    assert rc.returncode == 2 and "no run secret" in log
