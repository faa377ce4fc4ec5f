"""Where a service joins the cell: :class:`TransportConfig` and the zenoh configuration
it stands for (:func:`zenoh_config`, docs/architecture.md §5).

Zenoh defaults: peer mode; every session listens on the cell's entry endpoint
(``tcp/127.0.0.1:7447``, configurable -- whoever starts first holds it, the others' bind
fails quietly) and on an ephemeral loopback port, and connects to the entry endpoint;
multicast scouting off; gossip on, so the peers find each other's ephemeral ports through
the entry and connect directly (peers do not relay); lease 1 s so a hung or killed peer is
dropped within about a second. ``--zenoh-config FILE`` replaces all of it with a zenoh
config file (routers, several hosts, TLS, ACL); the only address in the code is
:data:`DEFAULT_ENTRY`.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from vision_rc.errors import ConfigError
from vision_rc.wire.keys import DEFAULT_CELL_NAME, key

__all__ = ["DEFAULT_ENTRY", "DEFAULT_LEASE_MS", "TransportConfig", "zenoh_config"]

#: the cell's entry endpoint (zenoh's default port, loopback): the one address in code
DEFAULT_ENTRY = "tcp/127.0.0.1:7447"
#: docs/architecture.md §5: a hung service is seen within about a second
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
    """The ``zenoh.Config`` of docs/architecture.md §5 (or the file's, when one is given)."""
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
