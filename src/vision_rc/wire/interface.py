"""What a service sees of the transport: the :class:`Transport` protocol, its
:class:`Publisher`, :class:`Subscription` (with its :class:`Mailbox`) and the
:class:`AliveSet` of the services whose liveliness token is up.

Subscriptions deliver to a callback or to a :class:`Mailbox` fed by one: FIFO, or
``latest_only`` -- a ring of one, the newest payload replacing the unread one (counted in
``dropped``). The twins: :mod:`~vision_rc.wire.zenoh_transport` and
:mod:`~vision_rc.wire.memory_transport`.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable, Iterable
from typing import Generic, Protocol, TypeVar

__all__ = ["AliveSet", "Closeable", "Deadline", "Mailbox", "Publisher", "Subscription",
           "Transport"]

T = TypeVar("T")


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
        deadline = Deadline(timeout)
        with self._cond:
            while not wanted <= self._alive:
                if (stop is not None and stop.is_set()) or deadline.expired():
                    break
                self._cond.wait(min(0.1, deadline.left()))
            return wanted - self._alive

    def wait_change(self, timeout: float) -> None:
        with self._cond:
            self._cond.wait(timeout)


class Deadline:
    """A monotonic deadline ``timeout`` seconds from now."""

    def __init__(self, timeout: float) -> None:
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
