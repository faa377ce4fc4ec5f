"""The four services in one process on the in-memory transport: the same run() the
processes execute, with garbage injected on the rc's input."""

from __future__ import annotations

import threading
import time
from pathlib import Path

import numpy as np
import pytest

from vision_rc.config.launch import load_launch_file
from vision_rc.services import rc, recorder, sim, tracker
from vision_rc.wire import messages as m
from vision_rc.wire.transport import MemoryBus

DATA = Path(__file__).resolve().parents[1] / "data"

pytestmark = pytest.mark.slow


def test_in_memory_cell_learns_and_refuses_garbage(tmp_path):
    launch = load_launch_file(DATA / "record.toml")
    n = launch.cell_config.n
    bus = MemoryBus()
    stop = threading.Event()
    truth: dict[tuple[int, int], m.TruthError] = {}
    statuses: list[m.RcStatus] = []
    probe = bus.transport()
    probe.subscribe(m.TRUTH_ERROR, callback=lambda p: truth.setdefault(
        (m.TruthError.decode(p).cycle, m.TruthError.decode(p).via_index), m.TruthError.decode(p)))
    probe.subscribe(m.RC_STATUS, callback=lambda p: statuses.append(m.RcStatus.decode(p)))
    garbage = probe.publisher(m.TRACKER_ERROR)
    results: dict[str, int] = {}

    def service(name, fn, **kw):
        results[name] = fn(launch, bus.transport(), stop, **kw)

    threads = [threading.Thread(target=service, args=args, kwargs=kw, daemon=True) for args, kw
               in ((("recorder", recorder.run), {"out": tmp_path / "run.mcap"}),
                   (("sim", sim.run), {}), (("tracker", tracker.run), {}), (("rc", rc.run), {}))]
    for t in threads:
        t.start()
    deadline = time.monotonic() + 300
    injected = False
    while sum(1 for c, _ in truth if c == 1) < n and time.monotonic() < deadline:
        if not injected and truth:
            garbage.put(b"\x08\x96\x01 not a pose error")
            injected = True
        time.sleep(0.05)
    stop.set()
    for t in threads:
        t.join(60)
    assert results == {"recorder": 0, "sim": 0, "tracker": 0, "rc": 0}
    rms = [np.sqrt(np.mean([np.sum(truth[(c, i)].error[:3] ** 2) for i in range(n)]))
           for c in (0, 1)]
    assert rms[1] < rms[0] / 3
    assert statuses[-1].refused == {"decode": 1}
