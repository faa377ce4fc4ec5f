"""The zenoh twin of :class:`~vision_rc.wire.interface.Transport`: a zenoh session per
service, keys ``vrc/<cell>/<name>`` (docs/architecture.md §5)."""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from typing import Any

from vision_rc.wire.interface import AliveSet, Closeable, Deadline, Mailbox, Publisher, Subscription
from vision_rc.wire.keys import KEY_ROOT, alive_key, key, liveliness_prefix, name_from_key
from vision_rc.wire.session_config import TransportConfig, zenoh_config

__all__ = ["ZenohTransport", "open_transport"]

log = logging.getLogger(__name__)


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
        deadline = Deadline(timeout)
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
