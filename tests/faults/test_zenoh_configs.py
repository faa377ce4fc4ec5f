"""The zenoh configurations of services/zenoh/ (issue 7: several hosts, TLS, access control).

Every file parses; the loopback file is the transport's default; the peer file links
peers on two "hosts" (127.0.0.1 and 127.0.0.2) directly through gossip; the TLS router
and its client carry a put over real mutual TLS with certificates made here by the
openssl CLI, and refuse a client whose certificate another CA signed; the ACL router
delivers what each remote may send and drops the rest (setpoints, parameters, a forged
liveliness token). Each test substitutes only addresses, ports and certificate paths in
the shipped files. Waits are on conditions (matching status, liveliness, delivery),
always time-bounded; ports are free ones, never 7447.
"""

from __future__ import annotations

import json
import shutil
import signal
import socket
import subprocess
import sys
import threading
from collections.abc import Iterator
from contextlib import ExitStack
from pathlib import Path
from typing import Any

import pytest

zenoh = pytest.importorskip("zenoh")

from vision_rc.wire.messages import (  # noqa: E402 -- after the importorskip
    CAMERA_RGB,
    ROBOT_SETPOINTS,
    TRACKER_ERROR,
    alive_key,
    key,
    liveliness_prefix,
)
from vision_rc.wire.transport import TransportConfig, zenoh_config  # noqa: E402

pytestmark = pytest.mark.faults

ZENOH_DIR = Path(__file__).resolve().parents[2] / "services" / "zenoh"
CONFIGS = sorted(ZENOH_DIR.glob("*.json5"))
CELL = "cell0"
CELL_HOST, TRACKER_HOST = "10.77.0.1", "10.77.0.2"  # as written in the files
CERT_DIR = "/etc/vision_rc/tls/"
PARAM_KEY = f"vrc/{CELL}/rc/params/kp"
#: how long a wait for an event (a match, a message, an exit) may take before it fails: the
#: waits end as soon as it happens, and a loaded machine (the suite runs in parallel) only
#: makes it later
TIMEOUT_S = 60.0


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def as_dict(config: Any) -> dict[str, Any]:
    return json.loads(str(config))


def shipped(name: str, replacements: dict[str, str]) -> Any:
    """A shipped config with addresses/ports/paths replaced (each must occur)."""
    text = (ZENOH_DIR / name).read_text()
    for old, new in replacements.items():
        assert old in text, f"{old!r} not in {name}"
        text = text.replace(old, new)
    return zenoh.Config.from_json5(text)


def wait_matched(publisher: Any, timeout: float = TIMEOUT_S) -> bool:
    matched = threading.Event()
    listener = publisher.declare_matching_listener(
        lambda status: status.matching and matched.set())
    try:
        if publisher.matching_status.matching:
            return True
        return matched.wait(timeout)
    finally:
        listener.undeclare()


class Inbox:
    """Samples received on a subscription, with a wait for one key."""

    def __init__(self) -> None:
        self.keys: list[str] = []
        self._cond = threading.Condition()

    def __call__(self, sample: Any) -> None:
        with self._cond:
            self.keys.append(str(sample.key_expr))
            self._cond.notify_all()

    def wait_for(self, key_expr: str, timeout: float = TIMEOUT_S) -> bool:
        with self._cond:
            return self._cond.wait_for(lambda: key_expr in self.keys, timeout)


# ------------------------------------------------------------------ every file


def test_the_documented_files_are_all_here() -> None:
    names = {p.name for p in CONFIGS}
    assert {"loopback.json5", "multihost-peer.json5", "multihost-tls.json5", "acl.json5",
            "tracker-tls.json5"} <= names


@pytest.mark.parametrize("path", CONFIGS, ids=[p.name for p in CONFIGS])
def test_every_config_file_parses(path: Path) -> None:
    config = zenoh.Config.from_file(str(path))
    data = as_dict(config)
    assert data["scouting"]["multicast"]["enabled"] is False  # nothing found by multicast
    assert data["transport"]["link"]["tx"]["lease"] == 1000  # a lost peer seen within ~1 s
    listen = data["listen"]["endpoints"]
    listen = listen if isinstance(listen, list) else []
    assert not any("0.0.0.0" in e or "[::]" in e for e in listen), "binds every interface"
    assert all(e.startswith("tls/") or "/127.0.0.1:" in e or e.startswith("tcp/10.77.")
               for e in listen)


def test_the_loopback_file_is_the_transport_default() -> None:
    default = zenoh_config(TransportConfig())
    written = zenoh.Config.from_file(str(ZENOH_DIR / "loopback.json5"))
    for path in ("mode", "listen/endpoints", "listen/exit_on_failure", "connect/endpoints",
                 "connect/exit_on_failure", "connect/timeout_ms", "scouting/multicast/enabled",
                 "scouting/gossip/enabled", "transport/link/tx/lease",
                 "transport/link/tx/keep_alive"):
        assert json.loads(written.get_json(path)) == json.loads(default.get_json(path)), path


def test_the_acl_router_is_the_tls_router_plus_access_control() -> None:
    tls = as_dict(zenoh.Config.from_file(str(ZENOH_DIR / "multihost-tls.json5")))
    acl = as_dict(zenoh.Config.from_file(str(ZENOH_DIR / "acl.json5")))
    assert acl["access_control"]["enabled"] and acl["access_control"]["default_permission"] \
        == "deny"
    assert not tls["access_control"]["enabled"]
    tls.pop("access_control")
    acl.pop("access_control")
    assert acl == tls


# ------------------------------------------------------------------ peers on two hosts


def test_multihost_peers_on_two_addresses_link_directly(request) -> None:
    """A tracker peer on "the other host" (127.0.0.2) reaches a service that does not hold
    the entry: only a direct link made through gossip can carry it (peers do not relay)."""
    port = free_port()
    replacements = {f"{CELL_HOST}:7447": f"127.0.0.1:{port}", f"{CELL_HOST}:0": "127.0.0.1:0",
                    f"{TRACKER_HOST}:0": "127.0.0.2:0"}
    with ExitStack() as stack:
        entry_holder = stack.enter_context(zenoh.open(shipped("multihost-peer.json5",
                                                              replacements)))
        service = stack.enter_context(zenoh.open(shipped("multihost-peer.json5", replacements)))
        inbox = Inbox()
        stack.callback(service.declare_subscriber(key(CELL, TRACKER_ERROR), inbox).undeclare)
        tracker = stack.enter_context(zenoh.open(shipped("multihost-peer.json5", replacements)))
        pub = tracker.declare_publisher(key(CELL, TRACKER_ERROR))
        assert wait_matched(pub), "the tracker peer never saw the service's subscriber"
        pub.put(b"error")
        assert inbox.wait_for(key(CELL, TRACKER_ERROR))
        assert entry_holder.zid() != service.zid()


# ------------------------------------------------------------------ TLS certificates


def _openssl(*args: str) -> None:
    subprocess.run(["openssl", *args], check=True, capture_output=True, timeout=60)


def _make_ca(directory: Path, name: str) -> None:
    _openssl("req", "-x509", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1",
             "-nodes", "-keyout", str(directory / f"{name}.key"), "-out",
             str(directory / f"{name}.pem"), "-days", "2", "-subj", f"/CN={name}")


def _make_cert(directory: Path, name: str, common_name: str, ca: str) -> None:
    key_path, csr = directory / f"{name}.key", directory / f"{name}.csr"
    _openssl("req", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes",
             "-keyout", str(key_path), "-out", str(csr), "-subj", f"/CN={common_name}")
    ext = directory / f"{name}.ext"
    ext.write_text("subjectAltName=IP:127.0.0.1,DNS:localhost\nbasicConstraints=CA:FALSE\n"
                   "keyUsage=digitalSignature\nextendedKeyUsage=serverAuth,clientAuth\n")
    _openssl("x509", "-req", "-in", str(csr), "-CA", str(directory / f"{ca}.pem"), "-CAkey",
             str(directory / f"{ca}.key"), "-CAcreateserial", "-out",
             str(directory / f"{name}.pem"), "-days", "2", "-extfile", str(ext))


@pytest.fixture(scope="module")
def certs(tmp_path_factory) -> Path:
    """A throwaway cell CA with router, tracker and operator certificates, and a rogue CA
    that signed a certificate claiming to be the tracker."""
    if shutil.which("openssl") is None:
        pytest.skip("the openssl CLI is not installed (and the cryptography package is not a "
                    "dependency): cannot make throwaway TLS certificates")
    directory = tmp_path_factory.mktemp("tls")
    _make_ca(directory, "ca")
    _make_ca(directory, "rogue-ca")
    _make_cert(directory, "router", "router.cell0", "ca")
    _make_cert(directory, "tracker", "tracker.cell0", "ca")
    _make_cert(directory, "operator", "operator.cell0", "ca")
    _make_cert(directory, "rogue", "tracker.cell0", "rogue-ca")
    return directory


class Cell:
    """A router from a shipped file on free loopback ports, and its clients."""

    def __init__(self, stack: ExitStack, certs: Path, router_file: str) -> None:
        self.stack, self.certs = stack, certs
        self.tls_port, self.tcp_port = free_port(), free_port()
        self.router = stack.enter_context(zenoh.open(shipped(router_file, {
            CERT_DIR: f"{certs}/", "tcp/127.0.0.1:7447": f"tcp/127.0.0.1:{self.tcp_port}",
            f"tls/{CELL_HOST}:7447": f"tls/127.0.0.1:{self.tls_port}"})))

    def local_service(self) -> Any:
        """A service of the cell host with its default transport (loopback entry)."""
        config = zenoh_config(TransportConfig(entry=f"tcp/127.0.0.1:{self.tcp_port}"))
        return self.stack.enter_context(zenoh.open(config))

    def remote(self, who: str = "tracker", ca: str = "ca") -> Any:
        """A client on "another host" over mutual TLS (tracker-tls.json5), as ``who``."""
        replacements = {f"tls/{CELL_HOST}:7447": f"tls/127.0.0.1:{self.tls_port}",
                        f"{CERT_DIR}ca.pem": f"{self.certs}/{ca}.pem",
                        f"{CERT_DIR}tracker.key": f"{self.certs}/{who}.key",
                        f"{CERT_DIR}tracker.pem": f"{self.certs}/{who}.pem"}
        return self.stack.enter_context(zenoh.open(shipped("tracker-tls.json5", replacements)))


@pytest.fixture
def stack() -> Iterator[ExitStack]:
    with ExitStack() as s:
        yield s


def test_a_put_crosses_mutual_tls(certs: Path, stack: ExitStack) -> None:
    """Without access control the TLS router carries whatever a trusted client sends --
    setpoints included, which is why acl.json5 exists."""
    cell = Cell(stack, certs, "multihost-tls.json5")
    sim = cell.local_service()
    inbox = Inbox()
    stack.callback(sim.declare_subscriber(key(CELL, ROBOT_SETPOINTS), inbox).undeclare)
    tracker = cell.remote()
    assert [str(z) for z in tracker.info.routers_zid()] == [str(cell.router.zid())]
    pub = tracker.declare_publisher(key(CELL, ROBOT_SETPOINTS))
    assert wait_matched(pub)
    pub.put(b"setpoints over tls")
    assert inbox.wait_for(key(CELL, ROBOT_SETPOINTS))


@pytest.mark.parametrize(("who", "ca"), [("rogue", "ca"), ("tracker", "rogue-ca")],
                         ids=["client cert from another CA", "router cert not trusted"])
def test_mutual_tls_refuses_an_untrusted_peer(certs: Path, stack: ExitStack, who: str,
                                              ca: str) -> None:
    cell = Cell(stack, certs, "multihost-tls.json5")
    with pytest.raises(zenoh.ZError):
        cell.remote(who, ca)


def test_mutual_tls_refuses_a_client_without_a_certificate(certs: Path, stack: ExitStack) -> None:
    cell = Cell(stack, certs, "multihost-tls.json5")
    text = (ZENOH_DIR / "tracker-tls.json5").read_text()
    config = zenoh.Config.from_json5(
        text.replace(f"tls/{CELL_HOST}:7447", f"tls/127.0.0.1:{cell.tls_port}")
            .replace(f"{CERT_DIR}ca.pem", f"{certs}/ca.pem"))
    for path in ("transport/link/tls/connect_private_key",
                 "transport/link/tls/connect_certificate"):
        config.insert_json5(path, "null")
    with pytest.raises(zenoh.ZError):
        stack.enter_context(zenoh.open(config))


# ------------------------------------------------------------------ access control


def test_the_acl_delivers_what_each_remote_may_send_and_drops_the_rest(
        certs: Path, stack: ExitStack) -> None:
    cell = Cell(stack, certs, "acl.json5")
    cell_host = cell.local_service()  # sim + rc + recorder of the cell host, as one session
    inbox = Inbox()
    for key_expr in (key(CELL, ROBOT_SETPOINTS), key(CELL, TRACKER_ERROR), PARAM_KEY):
        stack.callback(cell_host.declare_subscriber(key_expr, inbox).undeclare)
    alive = Inbox()
    stack.callback(cell_host.liveliness().declare_subscriber(
        liveliness_prefix(CELL) + "/*", alive).undeclare)
    stack.callback(cell_host.liveliness().declare_token(alive_key(CELL, "rc")).undeclare)

    # the tracker host: sees the cell's liveliness and camera, may publish its own keys
    tracker = cell.remote("tracker")
    seen = Inbox()
    stack.callback(tracker.liveliness().declare_subscriber(
        liveliness_prefix(CELL) + "/*", seen, history=True).undeclare)
    assert seen.wait_for(alive_key(CELL, "rc")), "the tracker cannot see the cell's services"
    frames = Inbox()
    stack.callback(tracker.declare_subscriber(key(CELL, CAMERA_RGB), frames).undeclare)
    camera = cell_host.declare_publisher(key(CELL, CAMERA_RGB))
    assert wait_matched(camera)
    camera.put(b"frame")
    assert frames.wait_for(key(CELL, CAMERA_RGB))

    error_pub = tracker.declare_publisher(key(CELL, TRACKER_ERROR))
    assert wait_matched(error_pub), "the tracker does not see the rc's subscriber"
    # forged and forbidden first, allowed last: one link delivers in order, so once the
    # allowed ones are in, the others were dropped, not late
    stack.callback(tracker.liveliness().declare_token(alive_key(CELL, "sim")).undeclare)
    tracker.put(key(CELL, ROBOT_SETPOINTS), b"tracker setpoints")
    tracker.put(PARAM_KEY, b"tracker kp")
    stack.callback(tracker.liveliness().declare_token(alive_key(CELL, "tracker")).undeclare)
    error_pub.put(b"error")
    assert inbox.wait_for(key(CELL, TRACKER_ERROR))
    assert alive.wait_for(alive_key(CELL, "tracker"))
    assert inbox.keys == [key(CELL, TRACKER_ERROR)]
    assert alive_key(CELL, "sim") not in alive.keys

    # the operator may change parameters, and never send setpoints either
    operator = cell.remote("operator")
    setpoints = operator.declare_publisher(key(CELL, ROBOT_SETPOINTS))
    params = operator.declare_publisher(PARAM_KEY)
    assert wait_matched(setpoints) and wait_matched(params)  # it sees the sim subscribed
    setpoints.put(b"operator setpoints")
    params.put(b"operator kp")
    assert inbox.wait_for(PARAM_KEY)
    assert inbox.keys == [key(CELL, TRACKER_ERROR), PARAM_KEY]

    # and a peer the cell's CA never signed does not get in at all
    with pytest.raises(zenoh.ZError):
        cell.remote("rogue")


# ------------------------------------------------------------------ the router entry point


def test_the_router_entry_point_serves_the_cell_and_stops_on_sigint(certs: Path,
                                                                   tmp_path: Path) -> None:
    tls_port, tcp_port = free_port(), free_port()
    text = (ZENOH_DIR / "acl.json5").read_text()
    config = tmp_path / "router.json5"
    config.write_text(text.replace(CERT_DIR, f"{certs}/")
                      .replace("tcp/127.0.0.1:7447", f"tcp/127.0.0.1:{tcp_port}")
                      .replace(f"tls/{CELL_HOST}:7447", f"tls/127.0.0.1:{tls_port}"))
    proc = subprocess.Popen([sys.executable, str(ZENOH_DIR / "router.py"), str(config)],
                            stderr=subprocess.PIPE, text=True)
    lines: list[str] = []
    ready = threading.Event()

    def read() -> None:
        assert proc.stderr is not None
        for line in proc.stderr:
            lines.append(line)
            if " ready, listening on " in line:
                ready.set()

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    try:
        assert ready.wait(30), "".join(lines)
        assert f"tls/127.0.0.1:{tls_port}" in "".join(lines)
        client = zenoh.Config.from_json5(json.dumps({
            "mode": "client", "connect": {"endpoints": [f"tcp/127.0.0.1:{tcp_port}"]},
            "scouting": {"multicast": {"enabled": False}}}))
        with zenoh.open(client) as session:  # a client opens once it reached its router
            assert len(list(session.info.routers_zid())) == 1
        proc.send_signal(signal.SIGINT)
        assert proc.wait(TIMEOUT_S) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(TIMEOUT_S)
        reader.join(TIMEOUT_S)
        assert proc.stderr is not None
        proc.stderr.close()


def test_the_router_entry_point_refuses_a_peer_config() -> None:
    result = subprocess.run([sys.executable, str(ZENOH_DIR / "router.py"),
                             str(ZENOH_DIR / "loopback.json5")],
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 2
    assert "mode is 'peer'" in result.stderr


def test_the_router_entry_point_will_not_start_without_its_entry(certs: Path,
                                                                tmp_path: Path) -> None:
    """Another process holds the loopback entry: the router exits 2 instead of running
    without it (the cell's services would then meet someone else there)."""
    with socket.socket() as holder:
        holder.bind(("127.0.0.1", 0))
        holder.listen()
        tcp_port = int(holder.getsockname()[1])
        config = tmp_path / "router.json5"
        config.write_text((ZENOH_DIR / "acl.json5").read_text()
                          .replace(CERT_DIR, f"{certs}/")
                          .replace("tcp/127.0.0.1:7447", f"tcp/127.0.0.1:{tcp_port}")
                          .replace(f"tls/{CELL_HOST}:7447", f"tls/127.0.0.1:{free_port()}"))
        result = subprocess.run([sys.executable, str(ZENOH_DIR / "router.py"), str(config)],
                                capture_output=True, text=True, timeout=60)
    assert result.returncode == 2, result.stderr
    assert "did not start" in result.stderr
