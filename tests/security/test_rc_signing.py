"""The rc signs every chunk it puts, resends included, on the in-memory bus: a robot
holding the run secret takes the whole stream, in order, and no resend is a replay."""

from __future__ import annotations

import dataclasses
import threading

import pytest
from security_procs import DATA

from vision_rc.config.launch import ServiceSpec, load_launch_file
from vision_rc.services.rc import RcLoop
from vision_rc.wire import messages as m
from vision_rc.wire.auth import ChunkVerifier, RunSecret
from vision_rc.wire.transport import MemoryBus


@pytest.fixture(scope="module")
def launch():
    launch = load_launch_file(DATA / "record.toml")
    return dataclasses.replace(launch, services=(ServiceSpec("rc"),))


def test_every_chunk_put_and_every_resend_verifies_in_order(launch):
    secret = RunSecret.new()
    bus = MemoryBus()
    probe = bus.transport()
    payloads: list[bytes] = []
    probe.subscribe(m.ROBOT_SETPOINTS, callback=payloads.append)
    status = probe.publisher(m.SIM_STATUS)
    loop = RcLoop(launch, bus.transport(), threading.Event(), secret=secret)
    status.put(m.SimStatus(0, 0, 10**6).encode())  # the sim is far ahead: the rc may run
    assert loop.open()
    loop.begin()
    assert loop.step()
    sent = len(payloads)
    # the sim says it waits at sample 0: everything sent (over a second ago) went missing
    rc = loop.rc
    for i, c in enumerate(rc.history):
        rc.history[i] = c._replace(sent=c.sent - 2.0)
    status.put(m.SimStatus(0, 0, 0, message=m.SIM_WAITING, buffer_end=0).encode())
    loop.poll_sim()
    assert len(payloads) == sent + len(rc.history)  # all of it resent
    verifier = ChunkVerifier(secret)
    chunks = [m.SetpointChunk.decode(p) for p in payloads]
    assert [verifier.check(p, c) for p, c in zip(payloads, chunks, strict=True)] == [
        None] * len(payloads)
    assert [c.seq for c in chunks] == list(range(1, len(payloads) + 1))
    resent, originals = chunks[sent:], chunks[sent - len(rc.history):sent]
    assert [c.start_sample for c in resent] == [c.start_sample for c in originals]


def test_without_a_secret_the_rc_puts_unsigned_chunks(launch):
    bus = MemoryBus()
    probe = bus.transport()
    payloads: list[bytes] = []
    probe.subscribe(m.ROBOT_SETPOINTS, callback=payloads.append)
    status = probe.publisher(m.SIM_STATUS)
    loop = RcLoop(launch, bus.transport(), threading.Event())
    status.put(m.SimStatus(0, 0, 10**6).encode())
    assert loop.open()
    loop.begin()
    assert payloads and all(m.SetpointChunk.decode(p).tag == b"" for p in payloads)
