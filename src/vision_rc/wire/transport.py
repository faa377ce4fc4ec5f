"""The services' transport: zenoh peers on loopback (docs/architecture.md §5), and an
in-memory twin.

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

The pieces: :mod:`~vision_rc.wire.session_config` (where a service joins),
:mod:`~vision_rc.wire.interface` (the protocol), :mod:`~vision_rc.wire.zenoh_transport`
and :mod:`~vision_rc.wire.memory_transport` (the twins).
"""

from __future__ import annotations

from vision_rc.wire.interface import (
    AliveSet,
    Closeable,
    Mailbox,
    Publisher,
    Subscription,
    Transport,
)
from vision_rc.wire.memory_transport import MemoryBus, MemoryTransport
from vision_rc.wire.session_config import (
    DEFAULT_ENTRY,
    DEFAULT_LEASE_MS,
    TransportConfig,
    zenoh_config,
)
from vision_rc.wire.zenoh_transport import ZenohTransport, open_transport

__all__ = [
    "DEFAULT_ENTRY",
    "DEFAULT_LEASE_MS",
    "AliveSet",
    "Closeable",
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
