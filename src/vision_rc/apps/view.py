"""``vision-rc view [--port 8765]``: the cell live in Foxglove, over a Foxglove WebSocket.

A Foxglove WebSocket server (the official ``foxglove-sdk``) that joins a running cell
through its entry endpoint, like ``vision-rc play``, and relays every channel of
:data:`vision_rc.wire.messages.TOPICS` live. Topics (``/<name>``), schema names, schema
data (:func:`~vision_rc.wire.messages.schema_data`, a protobuf ``FileDescriptorSet``)
and channel metadata are the ones the recorder writes into ``run.mcap``, and the
payloads are the bytes that came over zenoh, never decoded or re-encoded -- so a
Foxglove layout made for a log works live. Every channel is advertised from the start,
before its first message, as every channel is registered in the MCAP. Log times are
wall-clock nanoseconds at arrival, as the recorder's.

Open it in Foxglove with "Open connection" -> "Foxglove WebSocket" ->
``ws://127.0.0.1:8765``.

A slow viewer never slows the cell; memory stays bounded by two drops:

1. Between zenoh and the server a ring per channel (:class:`Rings`): the zenoh callback
   only appends to it (O(1), never waits), so the cell's publishers -- which block on
   congestion -- never wait for the viewer. Images (``camera/rgb``, ``camera/depth``)
   keep only the newest frame (a ring of one, as a latest-only
   :class:`~vision_rc.wire.transport.Mailbox`); every other channel keeps the newest
   :data:`RING_DEPTH` messages. A relay thread hands them to the server in arrival
   order.
2. In the server, each client has its own outgoing queue of ``backlog`` messages
   (``message_backlog_size`` of ``foxglove.start_server``); when it is full the SDK
   drops the client's *oldest* data message (a lossy ``try_send``, it never waits), so a
   stalled viewer costs at most ``backlog`` messages and the other viewers are served as
   if it were not there. The default :data:`DEFAULT_BACKLOG` (64) holds about a second
   of 30 Hz RGB-D frames, some 80 MB at worst per stalled viewer, where the SDK's own
   default (1024) would hold over a gigabyte.

The view declares the liveliness token ``vrc/<cell>/@alive/view`` after its subscriber
(docs/architecture.md §5), so ``vision-rc play --wait-for view`` loses nothing to it.
"""

from __future__ import annotations

import argparse
import logging
import signal
import sys
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from types import TracebackType
from typing import Any

import foxglove
from foxglove.websocket import ChannelView, Client, ServerListener

from vision_rc.apps.cli import describe
from vision_rc.errors import ConfigError
from vision_rc.wire import messages as msg
from vision_rc.wire.transport import (
    DEFAULT_ENTRY,
    Closeable,
    Transport,
    TransportConfig,
    ZenohTransport,
)

__all__ = [
    "DEFAULT_BACKLOG",
    "DEFAULT_PORT",
    "IMAGE_CHANNELS",
    "RING_DEPTH",
    "LiveView",
    "Rings",
    "main",
    "start_view",
]

log = logging.getLogger(__name__)

#: the Foxglove WebSocket's customary port
DEFAULT_PORT = 8765
#: messages queued per viewer in the server before its oldest is dropped
DEFAULT_BACKLOG = 64
#: channels that keep only their newest message between zenoh and the server
IMAGE_CHANNELS: frozenset[str] = frozenset({msg.CAMERA_RGB, msg.CAMERA_DEPTH})
#: how many messages every other channel keeps between zenoh and the server
RING_DEPTH = 64
#: how long closing waits for the server to close its viewers' connections (s)
STOP_TIMEOUT_S = 2.0
#: the liveliness token's service name
SERVICE = "view"
#: the encoding of every channel's messages and schemas (the MCAP's)
ENCODING = "protobuf"


class Rings:
    """A bounded ring per channel, filled by callbacks and drained by one thread.

    :meth:`put` never waits: a full ring drops its oldest message (counted in
    :attr:`dropped`). :meth:`take` returns everything queued, oldest first across all
    channels.
    """

    def __init__(self, depths: Mapping[str, int]) -> None:
        for name, depth in depths.items():
            if depth < 1:
                raise ConfigError(f"ring depth of {name}: must be >= 1, got {depth}")
        self._rings: dict[str, deque[tuple[int, bytes, int]]] = {
            name: deque(maxlen=depth) for name, depth in depths.items()}
        self._cond = threading.Condition()
        self._seq = 0
        self._queued = 0
        self._closed = False
        self.dropped: dict[str, int] = dict.fromkeys(depths, 0)

    def put(self, name: str, payload: bytes, log_time_ns: int) -> None:
        with self._cond:
            ring = self._rings[name]
            if len(ring) == ring.maxlen:
                self.dropped[name] += 1
            else:
                self._queued += 1
            self._seq += 1
            ring.append((self._seq, payload, log_time_ns))
            self._cond.notify()

    def take(self, timeout: float | None = None) -> list[tuple[str, bytes, int]]:
        """Every queued ``(name, payload, log_time_ns)``, oldest first; [] after ``timeout``."""
        with self._cond:
            if not self._cond.wait_for(lambda: self._queued > 0 or self._closed, timeout):
                return []
            items = [(seq, name, payload, t) for name, ring in self._rings.items()
                     for seq, payload, t in ring]
            for ring in self._rings.values():
                ring.clear()
            self._queued = 0
        items.sort(key=lambda item: item[0])
        return [(name, payload, t) for _, name, payload, t in items]

    def __len__(self) -> int:
        with self._cond:
            return self._queued

    def close(self) -> None:
        with self._cond:
            self._closed = True
            self._cond.notify_all()


class _Subscribers(ServerListener):
    """The server's listener: how many viewers subscribe to each topic."""

    def __init__(self) -> None:
        self._count: dict[str, int] = {}
        self._cond = threading.Condition()

    def on_subscribe(self, client: Client, channel: ChannelView) -> None:
        with self._cond:
            self._count[channel.topic] = self._count.get(channel.topic, 0) + 1
            self._cond.notify_all()
        log.info("viewer %s subscribed to %s", client.id, channel.topic)

    def on_unsubscribe(self, client: Client, channel: ChannelView) -> None:
        with self._cond:
            self._count[channel.topic] = max(0, self._count.get(channel.topic, 0) - 1)
            self._cond.notify_all()
        log.info("viewer %s unsubscribed from %s", client.id, channel.topic)

    def count(self, topic: str) -> int:
        with self._cond:
            return self._count.get(topic, 0)

    def wait(self, topics: Iterable[str], viewers: int, timeout: float) -> set[str]:
        wanted = set(topics)

        def missing() -> set[str]:
            return {t for t in wanted if self._count.get(t, 0) < viewers}

        with self._cond:
            self._cond.wait_for(lambda: not missing(), timeout)
            return missing()


class LiveView:
    """A Foxglove WebSocket server relaying the channels of ``transport``'s cell.

    ``port=0`` takes a free port (:attr:`port` tells which). The view owns neither the
    transport nor its session: :meth:`close` stops the server and undeclares what the
    view declared. Use :func:`start_view` for a view with a zenoh session of its own.
    """

    def __init__(self, transport: Transport, *, port: int = DEFAULT_PORT,
                 host: str = "127.0.0.1", backlog: int = DEFAULT_BACKLOG,
                 on_close: Callable[[], None] | None = None) -> None:
        if backlog < 1:
            raise ConfigError(f"view backlog must be >= 1 message, got {backlog}")
        if not 0 <= port < 65536:
            raise ConfigError(f"view port must be in 0..65535 (0: any free port), got {port}")
        self.cell = transport.cell
        self._closed = False
        self._on_close = on_close
        self._context = foxglove.Context()
        self._channels: dict[str, Any] = {}
        for name, topic in msg.TOPICS.items():
            schema = foxglove.Schema(name=topic.schema_name, encoding=ENCODING,
                                     data=msg.schema_data(name))
            self._channels[name] = foxglove.Channel(
                topic.mcap_topic, schema=schema, message_encoding=ENCODING,
                context=self._context, metadata={"zenoh_key": name})
        self.subscribers = _Subscribers()
        try:
            self._server = foxglove.start_server(
                name=f"vision-rc {self.cell}", host=host, port=port, context=self._context,
                server_listener=self.subscribers, message_backlog_size=backlog)
        except Exception as exc:  # the SDK raises its own error for a port in use
            raise ConfigError(f"view: cannot serve on {host}:{port} ({exc}); choose another "
                              "--port, or 0 for any free one") from None
        self.host = host
        self.port: int = self._server.port
        self.rings = Rings({name: 1 if name in IMAGE_CHANNELS else RING_DEPTH
                            for name in msg.TOPICS})
        self.relayed: dict[str, int] = dict.fromkeys(msg.TOPICS, 0)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._relay, name="view-relay", daemon=True)
        self._thread.start()
        self._entities: list[Closeable] = []
        try:
            self._entities.append(transport.subscribe_cell(self._on_message))
            self._entities.append(transport.declare_alive(SERVICE))
        except BaseException:
            self.close()
            raise
        log.info("live view of vrc/%s/** on ws://%s:%d", self.cell, host, self.port)

    @property
    def url(self) -> str:
        return f"ws://{self.host}:{self.port}"

    def _on_message(self, name: str, payload: bytes) -> None:
        self.rings.put(name, payload, time.time_ns())

    def _relay(self) -> None:
        while not self._stop.is_set():
            for name, payload, log_time_ns in self.rings.take(timeout=0.5):
                self._channels[name].log(payload, log_time=log_time_ns)
                self.relayed[name] += 1

    def wait_subscribed(self, topics: Iterable[str], timeout: float, viewers: int = 1) -> set[str]:
        """Wait until ``viewers`` viewers subscribe to each MCAP topic; returns those short."""
        return self.subscribers.wait(topics, viewers, timeout)

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        for entity in reversed(self._entities):
            entity.close()
        self._entities.clear()
        self._stop.set()
        self.rings.close()
        if self._thread.is_alive() and self._thread is not threading.current_thread():
            self._thread.join()
        self._stop_server()
        for channel in self._channels.values():
            channel.close()
        if self._on_close is not None:
            on_close, self._on_close = self._on_close, None
            on_close()

    def _stop_server(self) -> None:
        """Stop the server, waiting at most :data:`STOP_TIMEOUT_S` for it.

        The SDK's ``stop()`` waits for every viewer's connection to close, and the close
        frame queues behind what a stalled viewer has not read: the view must not hang on
        such a viewer, so it stops the server from a helper thread and leaves that thread
        (a daemon) if the stop does not finish in time.
        """
        stopper = threading.Thread(target=self._server.stop, name="view-stop", daemon=True)
        stopper.start()
        stopper.join(STOP_TIMEOUT_S)
        if stopper.is_alive():
            log.warning("a viewer that does not read kept the server from closing for %.0f s;"
                        " leaving its connection", STOP_TIMEOUT_S)

    def __enter__(self) -> LiveView:
        return self

    def __exit__(self, _type: type[BaseException] | None, _exc: BaseException | None,
                 _tb: TracebackType | None) -> None:
        self.close()


def start_view(config: TransportConfig, port: int = DEFAULT_PORT, *, host: str = "127.0.0.1",
               backlog: int = DEFAULT_BACKLOG) -> LiveView:
    """A live view with its own zenoh session joining the cell of ``config``.

    ``close()`` the result to stop the server and close the session (``launch --view``).
    """
    transport = ZenohTransport(config)
    try:
        return LiveView(transport, port=port, host=host, backlog=backlog,
                        on_close=transport.close)
    except BaseException:
        transport.close()
        raise


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="vision-rc view", description=describe(__doc__))
    parser.add_argument("--port", type=int, default=DEFAULT_PORT,
                        help=f"WebSocket port (default {DEFAULT_PORT}; 0 = any free port)")
    parser.add_argument("--host", default="127.0.0.1",
                        help="address to serve on (default loopback; 0.0.0.0 for every host)")
    parser.add_argument("--cell", default=msg.DEFAULT_CELL_NAME,
                        help=f"cell name (prefix vrc/<cell>/, default {msg.DEFAULT_CELL_NAME})")
    parser.add_argument("--entry", default=DEFAULT_ENTRY,
                        help=f"the cell's entry endpoint (default {DEFAULT_ENTRY})")
    parser.add_argument("--zenoh-config", type=Path,
                        help="zenoh config file (several hosts); replaces the loopback defaults")
    parser.add_argument("--backlog", type=int, default=DEFAULT_BACKLOG,
                        help="messages queued per viewer before its oldest is dropped "
                             f"(default {DEFAULT_BACKLOG})")
    parser.add_argument("--log-level", default="WARNING",
                        help="logging level (DEBUG, INFO, WARNING, ERROR; default WARNING)")
    args = parser.parse_args(list(argv) if argv is not None else None)
    logging.basicConfig(level=getattr(logging, args.log_level.upper(), logging.WARNING),
                        stream=sys.stderr, format="%(asctime)s view %(levelname)s: %(message)s")
    stop = threading.Event()
    previous = {sig: signal.signal(sig, lambda *_: stop.set())
                for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        config = TransportConfig(cell=args.cell, entry=args.entry,
                                 zenoh_config=args.zenoh_config)
        with start_view(config, args.port, host=args.host, backlog=args.backlog) as view:
            print(f"vision-rc view: vrc/{args.cell}/** on {view.url} (Foxglove: Open "
                  "connection -> Foxglove WebSocket)", flush=True)
            stop.wait()
            dropped = sum(view.rings.dropped.values())
            print(f"vision-rc view: relayed {sum(view.relayed.values())} messages "
                  f"({dropped} dropped before the server)", flush=True)
    except ConfigError as exc:
        print(f"vision-rc view: {exc}", file=sys.stderr)
        return 2
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
