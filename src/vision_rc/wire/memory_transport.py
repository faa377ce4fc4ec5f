"""The in-memory twin of :class:`~vision_rc.wire.interface.Transport`: one process, one
:class:`MemoryBus`, synchronous in-order delivery (dora's ``MockNode`` idea), so a
service's ``run(config, transport, stop)`` runs unchanged in a unit test."""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any

from vision_rc.wire.interface import AliveSet, Closeable, Deadline, Mailbox, Publisher, Subscription
from vision_rc.wire.keys import DEFAULT_CELL_NAME, TOPICS, key

__all__ = ["MemoryBus", "MemoryTransport"]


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
        deadline = Deadline(timeout)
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
