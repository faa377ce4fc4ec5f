"""The services' transport: zenoh peers on loopback (DESIGN §5), and an in-memory twin.

Both implement :class:`Transport`, the only thing a service's ``run(config, transport,
stop)`` sees, so a service runs unchanged in a unit test (:class:`MemoryBus`, dora's
``MockNode`` idea) and in the cell (:class:`ZenohTransport`).

Zenoh defaults (:func:`zenoh_config`): peer mode; every session listens on the cell's
entry endpoint (``tcp/127.0.0.1:7447``, configurable -- whoever starts first holds it,
the others' bind fails quietly) and on an ephemeral loopback port, and connects to the
entry endpoint; multicast scouting off; gossip on, so the peers find each other's
ephemeral ports through the entry and connect directly (peers do not relay); lease 1 s
so a hung or killed peer is dropped within about a second. ``--zenoh-config FILE``
replaces all of it with a zenoh config file (routers, several hosts, TLS, ACL); the
only address in the code is :data:`DEFAULT_ENTRY`.

Synchronisation is on conditions, never on sleeps. A service declares its subscribers
first and its liveliness token ``vrc/<cell>/@alive/<service>`` last; declarations travel
in order over a session's links, so once a peer's token is seen its subscribers are
known too, and a publisher that waits for the token of the service it feeds
(:meth:`AliveSet.wait_for`) loses nothing to a subscriber that did not exist yet.
:meth:`Publisher.wait_matched` additionally waits on zenoh's matching status.

Subscriptions deliver to a callback or to a :class:`Mailbox` fed by one: FIFO, or
``latest_only`` -- a ring of one, the newest payload replacing the unread one (counted
in ``dropped``). It plays the part of ``zenoh.handlers.RingChannel(1)`` with what that
handler lacks here: ``recv(timeout)``, so a service loop can also watch its stop event,
and the same behaviour on the in-memory twin.
"""

from __future__ import annotations

import json
import logging
import threading
from collections import deque
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Generic, Protocol, TypeVar

from vision_rc.errors import ConfigError
from vision_rc.wire.messages import (
    DEFAULT_CELL_NAME,
    KEY_ROOT,
    TOPICS,
    alive_key,
    key,
    liveliness_prefix,
    name_from_key,
)

__all__ = [
    "DEFAULT_ENTRY",
    "AliveSet",
    "Mailbox",
    "MemoryBus",
    "MemoryTransport",
    "Publisher",
    "Subscription",
    "Transport",
    "TransportConfig",
    "ZenohTransport",
    "open_transport",
    "zenoh_config",
]

log = logging.getLogger(__name__)

T = TypeVar("T")

#: the cell's entry endpoint (zenoh's default port, loopback): the one address in code
DEFAULT_ENTRY = "tcp/127.0.0.1:7447"
#: DESIGN §5: a hung service is seen within about a second
DEFAULT_LEASE_MS = 1000


@dataclass(frozen=True)
class TransportConfig:
    """Where a service joins the cell.

    ``entry``: the endpoint every session listens on (if free) and connects to.
    ``zenoh_config``: a zenoh JSON5 config file that replaces the loopback defaults
    (several hosts); ``entry`` is then ignored.
    """

    cell: str = DEFAULT_CELL_NAME
    entry: str = DEFAULT_ENTRY
    zenoh_config: Path | None = None
    lease_ms: int = DEFAULT_LEASE_MS

    def __post_init__(self) -> None:
        key(self.cell, "tf")  # validates the cell name
        if self.zenoh_config is None:
            _split_endpoint(self.entry)
        if self.lease_ms < 100:
            raise ConfigError(f"lease_ms must be >= 100 ms, got {self.lease_ms}")


def _split_endpoint(endpoint: str) -> tuple[str, str, int]:
    try:
        proto, rest = endpoint.split("/", 1)
        host, port_text = rest.rsplit(":", 1)
        port = int(port_text)
    except ValueError:
        raise ConfigError(f"entry endpoint {endpoint!r}: expected <proto>/<host>:<port>, "
                          f"e.g. {DEFAULT_ENTRY}") from None
    if proto not in {"tcp", "udp", "tls", "quic"} or not 0 < port < 65536:
        raise ConfigError(f"entry endpoint {endpoint!r}: expected tcp|udp|tls|quic and a port "
                          "in 1..65535")
    return proto, host, port


def zenoh_config(config: TransportConfig) -> Any:
    """The ``zenoh.Config`` of DESIGN §5 (or the file's, when one is given)."""
    import zenoh

    if config.zenoh_config is not None:
        path = Path(config.zenoh_config)
        if not path.is_file():
            raise ConfigError(f"zenoh config file {path} does not exist")
        try:
            return zenoh.Config.from_file(str(path))
        except Exception as exc:  # zenoh raises its own ZError for a bad file
            raise ConfigError(f"zenoh config file {path}: {exc}") from None
    proto, host, _ = _split_endpoint(config.entry)
    cfg = zenoh.Config()
    settings: dict[str, Any] = {
        "mode": "peer",
        "listen/endpoints": [config.entry, f"{proto}/{host}:0"],
        "listen/exit_on_failure": False,
        "connect/endpoints": [config.entry],
        "connect/exit_on_failure": False,
        "connect/timeout_ms": 0,
        "scouting/multicast/enabled": False,
        "scouting/gossip/enabled": True,
        "transport/link/tx/lease": config.lease_ms,
        "transport/link/tx/keep_alive": 4,
    }
    for path_key, value in settings.items():
        cfg.insert_json5(path_key, json.dumps(value))
    return cfg


# ------------------------------------------------------------------------ interface

class Mailbox(Generic[T]):
    """A thread-safe queue of items; ``maxlen=1`` keeps only the latest (a ring of 1)."""

    def __init__(self, maxlen: int | None = None) -> None:
        self._items: deque[T] = deque(maxlen=maxlen)
        self._cond = threading.Condition()
        self._closed = False
        self.dropped = 0

    def put(self, item: T) -> None:
        with self._cond:
            if self._items.maxlen is not None and len(self._items) == self._items.maxlen:
                self.dropped += 1
            self._items.append(item)
            self._cond.notify_all()

    def recv(self, timeout: float | None = None) -> T | None:
        """The next item, or None after ``timeout`` seconds (or once closed)."""
        with self._cond:
            if not self._cond.wait_for(lambda: self._items or self._closed, timeout):
                return None
            return self._items.popleft() if self._items else None

    def try_recv(self) -> T | None:
        with self._cond:
            return self._items.popleft() if self._items else None

    def close(self) -> None:
        with self._cond:
            self._closed = True
            self._cond.notify_all()

    def __len__(self) -> int:
        with self._cond:
            return len(self._items)


class Subscription:
    """A subscription to one channel: a mailbox (FIFO, or latest-only) or a callback."""

    def __init__(self, name: str, mailbox: Mailbox[bytes] | None,
                 closer: Callable[[], None]) -> None:
        self.name = name
        self.mailbox = mailbox
        self._closer = closer

    def recv(self, timeout: float | None = None) -> bytes | None:
        if self.mailbox is None:
            raise RuntimeError(f"subscription to {self.name} delivers to a callback")
        return self.mailbox.recv(timeout)

    def try_recv(self) -> bytes | None:
        if self.mailbox is None:
            raise RuntimeError(f"subscription to {self.name} delivers to a callback")
        return self.mailbox.try_recv()

    def close(self) -> None:
        if self.mailbox is not None:
            self.mailbox.close()
        self._closer()

    def __enter__(self) -> Subscription:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()


class Publisher(Protocol):
    name: str

    def put(self, payload: bytes) -> None: ...

    def matching(self) -> bool: ...

    def wait_matched(self, timeout: float, stop: threading.Event | None = None) -> bool: ...

    def close(self) -> None: ...


class Closeable(Protocol):
    def close(self) -> None: ...


class AliveSet:
    """The set of services whose liveliness token is present, kept by a watcher."""

    def __init__(self) -> None:
        self._alive: set[str] = set()
        self._ever: set[str] = set()
        self._cond = threading.Condition()
        self.listeners: list[Callable[[str, bool], None]] = []

    def update(self, service: str, alive: bool) -> None:
        with self._cond:
            if alive:
                self._alive.add(service)
                self._ever.add(service)
            else:
                self._alive.discard(service)
            self._cond.notify_all()
        for listener in list(self.listeners):
            listener(service, alive)

    def alive(self) -> set[str]:
        with self._cond:
            return set(self._alive)

    def lost(self) -> set[str]:
        """Services that were alive once and are not any more."""
        with self._cond:
            return self._ever - self._alive

    def wait_for(self, services: Iterable[str], timeout: float,
                 stop: threading.Event | None = None) -> set[str]:
        """Wait until every service is alive; returns the ones still missing."""
        wanted = set(services)
        deadline = _Deadline(timeout)
        with self._cond:
            while not wanted <= self._alive:
                if (stop is not None and stop.is_set()) or deadline.expired():
                    break
                self._cond.wait(min(0.1, deadline.left()))
            return wanted - self._alive

    def wait_change(self, timeout: float) -> None:
        with self._cond:
            self._cond.wait(timeout)


class _Deadline:
    def __init__(self, timeout: float) -> None:
        import time

        self._time = time.monotonic
        self._end = time.monotonic() + timeout

    def left(self) -> float:
        return max(0.0, self._end - self._time())

    def expired(self) -> bool:
        return self._time() >= self._end


class Transport(Protocol):
    """What a service sees of the network (names are channel names of vision_rc.wire.messages)."""

    cell: str

    def publisher(self, name: str) -> Publisher: ...

    def subscribe(self, name: str, *, latest_only: bool = False,
                  callback: Callable[[bytes], None] | None = None) -> Subscription: ...

    def subscribe_cell(self, callback: Callable[[str, bytes], None]) -> Closeable: ...

    def declare_alive(self, service: str) -> Closeable: ...

    def watch_alive(self) -> AliveSet: ...

    def close(self) -> None: ...


# ----------------------------------------------------------------------------- zenoh

class _ZenohPublisher:
    def __init__(self, session: Any, name: str, full_key: str) -> None:
        import zenoh

        self.name = name
        self._pub = session.declare_publisher(
            full_key, congestion_control=zenoh.CongestionControl.BLOCK,
            reliability=zenoh.Reliability.RELIABLE)
        self._matched = threading.Event()
        if self._pub.matching_status:
            self._matched.set()
        self._listener = self._pub.declare_matching_listener(self._on_matching)

    def _on_matching(self, status: Any) -> None:
        if status.matching:
            self._matched.set()
        else:
            self._matched.clear()

    def put(self, payload: bytes) -> None:
        self._pub.put(payload)

    def matching(self) -> bool:
        return bool(self._pub.matching_status)

    def wait_matched(self, timeout: float, stop: threading.Event | None = None) -> bool:
        deadline = _Deadline(timeout)
        while not self._matched.is_set():
            if (stop is not None and stop.is_set()) or deadline.expired():
                return False
            self._matched.wait(min(0.1, deadline.left()))
        return True

    def close(self) -> None:
        try:
            self._listener.undeclare()
            self._pub.undeclare()
        except Exception:  # already undeclared with a closed session
            log.debug("publisher %s already undeclared", self.name)


class _ZenohHandle:
    def __init__(self, obj: Any) -> None:
        self._obj = obj

    def close(self) -> None:
        try:
            self._obj.undeclare()
        except Exception:
            log.debug("zenoh entity already undeclared")


class ZenohTransport:
    """:class:`Transport` over a zenoh session (a context manager)."""

    def __init__(self, config: TransportConfig) -> None:
        import zenoh

        self.cell = config.cell
        self.config = config
        zenoh.try_init_log_from_env()  # type: ignore[no-untyped-call]  # RUST_LOG=zenoh=warn
        self._session = zenoh.open(zenoh_config(config))
        self._alive: AliveSet | None = None
        self._entities: list[Closeable] = []

    @property
    def session(self) -> Any:
        return self._session

    def publisher(self, name: str) -> Publisher:
        pub = _ZenohPublisher(self._session, name, key(self.cell, name))
        self._entities.append(pub)
        return pub

    def subscribe(self, name: str, *, latest_only: bool = False,
                  callback: Callable[[bytes], None] | None = None) -> Subscription:
        mailbox: Mailbox[bytes] | None = (
            None if callback is not None else Mailbox(1 if latest_only else None))
        deliver = callback if callback is not None else mailbox.put  # type: ignore[union-attr]

        def on_sample(sample: Any) -> None:
            deliver(sample.payload.to_bytes())

        sub = self._session.declare_subscriber(key(self.cell, name), on_sample)
        handle = _ZenohHandle(sub)
        self._entities.append(handle)
        return Subscription(name, mailbox, handle.close)

    def subscribe_cell(self, callback: Callable[[str, bytes], None]) -> Closeable:
        """Every known channel of the cell (the recorder): ``callback(name, payload)``."""
        cell = self.cell

        def on_sample(sample: Any) -> None:
            name = name_from_key(cell, str(sample.key_expr))
            if name is not None:
                callback(name, sample.payload.to_bytes())

        sub = self._session.declare_subscriber(f"{KEY_ROOT}/{cell}/**", on_sample)
        handle = _ZenohHandle(sub)
        self._entities.append(handle)
        return handle

    def declare_alive(self, service: str) -> Closeable:
        token = self._session.liveliness().declare_token(alive_key(self.cell, service))
        handle = _ZenohHandle(token)
        self._entities.append(handle)
        log.info("declared liveliness %s", alive_key(self.cell, service))
        return handle

    def watch_alive(self) -> AliveSet:
        if self._alive is None:
            import zenoh

            alive = AliveSet()
            prefix = liveliness_prefix(self.cell) + "/"

            def on_token(sample: Any) -> None:
                name = str(sample.key_expr)
                if name.startswith(prefix):
                    alive.update(name[len(prefix):], sample.kind == zenoh.SampleKind.PUT)

            sub = self._session.liveliness().declare_subscriber(prefix + "*", on_token,
                                                                history=True)
            self._entities.append(_ZenohHandle(sub))
            self._alive = alive
        return self._alive

    def close(self) -> None:
        for entity in reversed(self._entities):
            entity.close()
        self._entities.clear()
        self._session.close()  # type: ignore[no-untyped-call]

    def __enter__(self) -> ZenohTransport:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()


def open_transport(config: TransportConfig) -> ZenohTransport:
    return ZenohTransport(config)


# ---------------------------------------------------------------------------- memory

class MemoryBus:
    """An in-process cell: every :class:`MemoryTransport` made from it sees the others.

    Delivery is synchronous (the publisher's thread runs the callbacks), in order, and
    reliable, which is what zenoh gives between two peers on one link.
    """

    def __init__(self, cell: str = DEFAULT_CELL_NAME) -> None:
        self.cell = cell
        self._lock = threading.RLock()
        self._subs: dict[str, list[Callable[[bytes], None]]] = {name: [] for name in TOPICS}
        self._cell_subs: list[Callable[[str, bytes], None]] = []
        self._tokens: dict[str, int] = {}
        self._alive_sets: list[AliveSet] = []
        self.published: dict[str, int] = dict.fromkeys(TOPICS, 0)

    def transport(self) -> MemoryTransport:
        return MemoryTransport(self)

    def _deliver(self, name: str, payload: bytes) -> None:
        with self._lock:
            targets = list(self._subs[name])
            cell_targets = list(self._cell_subs)
            self.published[name] += 1
        for cb in targets:
            cb(payload)
        for cell_cb in cell_targets:
            cell_cb(name, payload)

    def _subscribe(self, name: str, cb: Callable[[bytes], None]) -> Callable[[], None]:
        with self._lock:
            self._subs[name].append(cb)
        return lambda: self._remove(self._subs[name], cb)

    def _remove(self, items: list[Any], item: Any) -> None:
        with self._lock:
            if item in items:
                items.remove(item)

    def _token(self, service: str, delta: int) -> None:
        with self._lock:
            before = self._tokens.get(service, 0)
            self._tokens[service] = before + delta
            changed = (before == 0) != (before + delta == 0)
            sets = list(self._alive_sets)
        if changed:
            for alive in sets:
                alive.update(service, delta > 0)


class _MemoryPublisher:
    def __init__(self, bus: MemoryBus, name: str) -> None:
        self.name = name
        self._bus = bus

    def put(self, payload: bytes) -> None:
        self._bus._deliver(self.name, bytes(payload))

    def matching(self) -> bool:
        with self._bus._lock:
            return bool(self._bus._subs[self.name] or self._bus._cell_subs)

    def wait_matched(self, timeout: float, stop: threading.Event | None = None) -> bool:
        deadline = _Deadline(timeout)
        while not self.matching():
            if (stop is not None and stop.is_set()) or deadline.expired():
                return False
            threading.Event().wait(0.01)
        return True

    def close(self) -> None:
        return None


class _Callback:
    def __init__(self, fn: Callable[[], None]) -> None:
        self._fn: Callable[[], None] | None = fn

    def close(self) -> None:
        if self._fn is not None:
            self._fn()
            self._fn = None


class MemoryTransport:
    """:class:`Transport` on a :class:`MemoryBus` (unit tests, offline replay)."""

    def __init__(self, bus: MemoryBus) -> None:
        self.cell = bus.cell
        self.bus = bus
        self._entities: list[Closeable] = []

    def publisher(self, name: str) -> Publisher:
        key(self.cell, name)
        return _MemoryPublisher(self.bus, name)

    def subscribe(self, name: str, *, latest_only: bool = False,
                  callback: Callable[[bytes], None] | None = None) -> Subscription:
        key(self.cell, name)
        mailbox: Mailbox[bytes] | None = (
            None if callback is not None else Mailbox(1 if latest_only else None))
        deliver = callback if callback is not None else mailbox.put  # type: ignore[union-attr]
        closer = _Callback(self.bus._subscribe(name, deliver))
        self._entities.append(closer)
        return Subscription(name, mailbox, closer.close)

    def subscribe_cell(self, callback: Callable[[str, bytes], None]) -> Closeable:
        with self.bus._lock:
            self.bus._cell_subs.append(callback)
        handle = _Callback(lambda: self.bus._remove(self.bus._cell_subs, callback))
        self._entities.append(handle)
        return handle

    def declare_alive(self, service: str) -> Closeable:
        self.bus._token(service, +1)
        handle = _Callback(lambda: self.bus._token(service, -1))
        self._entities.append(handle)
        return handle

    def watch_alive(self) -> AliveSet:
        alive = AliveSet()
        with self.bus._lock:
            self.bus._alive_sets.append(alive)
            present = [s for s, n in self.bus._tokens.items() if n > 0]
        for service in present:
            alive.update(service, True)
        return alive

    def close(self) -> None:
        for entity in reversed(self._entities):
            entity.close()
        self._entities.clear()

    def __enter__(self) -> MemoryTransport:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()
