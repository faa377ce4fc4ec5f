"""The zenoh transport on loopback (scouting off, its own port) and its in-memory twin
behave alike: pub/sub in order, latest-only mailboxes, liveliness with history."""

from __future__ import annotations

import json
import threading

import pytest

from vision_rc.apps.entry import free_port
from vision_rc.errors import ConfigError
from vision_rc.wire import messages as m
from vision_rc.wire.transport import (
    MemoryBus,
    TransportConfig,
    ZenohTransport,
    zenoh_config,
)

#: not 7447 (a running demo), nor any other test's (the tests run in parallel)
PORT = free_port()


@pytest.fixture(params=["memory", "zenoh"])
def pair(request):
    if request.param == "memory":
        bus = MemoryBus()
        a, b = bus.transport(), bus.transport()
        yield a, b
        a.close()
        b.close()
    else:
        cfg = TransportConfig(entry=f"tcp/127.0.0.1:{PORT}")
        with ZenohTransport(cfg) as a, ZenohTransport(cfg) as b:
            yield a, b


def test_config_is_loopback_peer_without_multicast():
    cfg = zenoh_config(TransportConfig(entry=f"tcp/127.0.0.1:{PORT}"))
    def get(path):
        return json.loads(cfg.get_json(path))

    assert get("mode") == "peer"
    assert get("scouting/multicast/enabled") is False
    assert get("scouting/gossip/enabled") is True
    assert get("transport/link/tx/lease") == 1000
    assert get("connect/endpoints") == [f"tcp/127.0.0.1:{PORT}"]


def test_bad_entry_and_missing_file_are_config_errors(tmp_path):
    with pytest.raises(ConfigError, match="expected <proto>/<host>:<port>"):
        TransportConfig(entry="127.0.0.1:7447")
    with pytest.raises(ConfigError, match="does not exist"):
        zenoh_config(TransportConfig(zenoh_config=tmp_path / "nope.json5"))


def test_config_file_replaces_defaults(tmp_path):
    path = tmp_path / "multi.json5"
    path.write_text('{mode: "peer", connect: {endpoints: ["tcp/10.0.0.2:7447"]}, '
                    'scouting: {multicast: {enabled: false}}}')
    cfg = zenoh_config(TransportConfig(zenoh_config=path))
    assert json.loads(cfg.get_json("connect/endpoints")) == ["tcp/10.0.0.2:7447"]


def test_pubsub_in_order_after_liveliness(pair):
    a, b = pair
    got: list[bytes] = []
    done = threading.Event()

    def on(payload: bytes) -> None:
        got.append(payload)
        if len(got) == 50:
            done.set()

    b.subscribe(m.TRACKER_ERROR, callback=on)
    b.declare_alive("tracker")  # subscribers first, token last
    alive = a.watch_alive()
    assert alive.wait_for({"tracker"}, timeout=10) == set()
    pub = a.publisher(m.TRACKER_ERROR)
    assert pub.wait_matched(10)
    for i in range(50):
        pub.put(bytes([i]))
    assert done.wait(10)
    assert got == [bytes([i]) for i in range(50)]


def test_latest_only_keeps_the_last(pair):
    a, b = pair
    sub = b.subscribe(m.CAMERA_RGB, latest_only=True)
    b.declare_alive("tracker")
    assert a.watch_alive().wait_for({"tracker"}, timeout=10) == set()
    pub = a.publisher(m.CAMERA_RGB)
    assert pub.wait_matched(10)
    for i in range(20):
        pub.put(bytes([i]))
    received = []
    while not received or received[-1] != bytes([19]):
        item = sub.recv(timeout=10)
        assert item is not None, received
        received.append(item)
    # in order, ending with the newest; whatever was not taken in time was dropped
    assert received == sorted(received)
    assert len(received) + sub.mailbox.dropped == 20
    assert sub.try_recv() is None
    if isinstance(a, ZenohTransport):
        return
    assert received == [bytes([19])]  # in memory delivery is synchronous: only the last


def test_fifo_recv_times_out(pair):
    _, b = pair
    sub = b.subscribe(m.RC_STATUS)
    assert sub.recv(timeout=0.05) is None


def test_liveliness_history_and_loss(pair):
    a, b = pair
    token = b.declare_alive("sim")
    alive = a.watch_alive()  # declared after the token: history reports it
    assert alive.wait_for({"sim"}, timeout=10) == set()
    token.close()
    for _ in range(100):
        if "sim" not in alive.alive():
            break
        alive.wait_change(0.1)
    assert "sim" not in alive.alive()
    assert alive.lost() == {"sim"}


def test_subscribe_cell_sees_every_channel_with_its_name(pair):
    a, b = pair
    seen: list[tuple[str, bytes]] = []
    done = threading.Event()

    def on(name: str, payload: bytes) -> None:
        seen.append((name, payload))
        if len(seen) == 2:
            done.set()

    b.subscribe_cell(on)
    b.declare_alive("recorder")
    assert a.watch_alive().wait_for({"recorder"}, timeout=10) == set()
    a.publisher(m.TF).put(b"1")
    a.publisher(m.TRUTH_ERROR).put(b"2")
    assert done.wait(10)
    assert seen == [(m.TF, b"1"), (m.TRUTH_ERROR, b"2")]


def test_shipped_multihost_config_loads():
    from pathlib import Path

    path = Path(__file__).resolve().parents[2] / "services" / "zenoh-multihost.json5"
    cfg = zenoh_config(TransportConfig(zenoh_config=path))
    assert json.loads(cfg.get_json("scouting/multicast/enabled")) is False
    assert json.loads(cfg.get_json("transport/link/tx/lease")) == 1000
