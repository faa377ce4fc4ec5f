"""``vision-rc play RUN.mcap [--rate X] [--topics ...]``: republish a run log on zenoh.

Messages go out in log-time order with their recorded spacing (``--rate 2`` twice as
fast, ``--rate 0`` as fast as possible), on ``vrc/<cell>/<name>`` where ``/<name>`` is
the MCAP topic, byte for byte as recorded. ``play`` joins a running cell through its
entry endpoint; ``--wait-for tracker`` holds the first message until that service's
liveliness token is seen, so a consumer started alongside misses nothing.

A log must not move a robot by mistake, so ``play`` is safe by default:

- the command keys (:data:`COMMAND_TOPICS`: ``robot/setpoints``) are left out unless
  ``--commands`` is given (and a robot that checks the run secret refuses a recorded
  chunk anyway: it was signed for another run, docs/robot-adapter.md "Authentication");
- it publishes nothing into a cell whose rc is alive (the liveliness token
  ``@alive/rc``, looked for during :data:`LIVE_CHECK_S`) unless ``--into-live-cell``
  is given: recorded frames or errors in a running cell would be learned from.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any, Final

from vision_rc.apps.cli import describe
from vision_rc.apps.logtools import CHUNK_ERRORS, damage_error, segment_messages
from vision_rc.errors import ConfigError, DecodeError
from vision_rc.wire import messages as msg
from vision_rc.wire.transport import DEFAULT_ENTRY, TransportConfig, ZenohTransport

__all__ = ["COMMAND_TOPICS", "LIVE_CHECK_S", "live_rc", "main", "play"]

#: the channels whose messages move the robot: never played without ``--commands``
COMMAND_TOPICS: Final = frozenset({msg.ROBOT_SETPOINTS})
#: how long ``play`` looks for the rc's liveliness token before it publishes (s)
LIVE_CHECK_S: Final = 2.0


def play(path: Path, transport: Any, *, rate: float = 1.0, topics: Sequence[str] | None = None,
         stop: threading.Event | None = None, commands: bool = False) -> int:
    """Publish the log's messages (those of :data:`COMMAND_TOPICS` only with
    ``commands``), every segment of it (a restarted recorder's ``run-1.mcap``, ...:
    :func:`vision_rc.apps.logtools.segment_messages`); returns how many went out."""
    wanted = None if not topics else {t.lstrip("/") for t in topics}
    left_out = set() if commands else set(COMMAND_TOPICS)
    stop = stop or threading.Event()
    publishers: dict[str, Any] = {}
    sent = 0
    first_log: int | None = None
    t0 = time.monotonic()
    for _schema, channel, message in segment_messages(path):  # run.mcap, run-1.mcap, ...
        if stop.is_set():
            break
        name = channel.topic.lstrip("/")
        if (name not in msg.TOPICS or name in left_out
                or (wanted is not None and name not in wanted)):
            continue
        if first_log is None:
            first_log = message.log_time
        if rate > 0:
            due = t0 + (message.log_time - first_log) / 1e9 / rate
            delay = due - time.monotonic()
            if delay > 0 and stop.wait(delay):
                break
        if name not in publishers:
            publishers[name] = transport.publisher(name)
        publishers[name].put(message.data)
        sent += 1
    return sent


def live_rc(transport: Any, stop: threading.Event, timeout: float = LIVE_CHECK_S) -> bool:
    """Whether the cell's rc is alive: its token seen within ``timeout``."""
    return not transport.watch_alive().wait_for({"rc"}, timeout, stop)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="vision-rc play", description=describe(__doc__))
    parser.add_argument("mcap", type=Path, help="the run log (runs/<name>/run.mcap)")
    parser.add_argument("--rate", type=float, default=1.0,
                        help="playback speed (1 = recorded timing, 0 = as fast as possible)")
    parser.add_argument("--topics", nargs="+", help="only these channels (e.g. camera/rgb)")
    parser.add_argument("--cell", default=msg.DEFAULT_CELL_NAME,
                        help=f"cell name (prefix vrc/<cell>/, default {msg.DEFAULT_CELL_NAME})")
    parser.add_argument("--entry", default=DEFAULT_ENTRY,
                        help=f"entry endpoint to publish on (default {DEFAULT_ENTRY})")
    parser.add_argument("--zenoh-config", type=Path,
                        help="zenoh config file (several hosts); replaces the loopback defaults")
    parser.add_argument("--wait-for", nargs="+", default=[],
                        help="services whose liveliness token must be seen first")
    parser.add_argument("--timeout", type=float, default=60.0,
                        help="how long to wait for --wait-for services (s)")
    parser.add_argument("--commands", action="store_true",
                        help=f"also publish the command keys ({', '.join(sorted(COMMAND_TOPICS))}"
                             "), which move the robot; left out by default")
    parser.add_argument("--into-live-cell", action="store_true",
                        help="publish even though the cell's rc is alive (a running cell "
                             "would learn from, or move on, what the log says); refused by "
                             "default")
    args = parser.parse_args(list(argv) if argv is not None else None)
    if args.rate < 0:
        print("vision-rc play: --rate must be >= 0", file=sys.stderr)
        return 2
    if args.topics:
        unknown = [t for t in args.topics if t.lstrip("/") not in msg.TOPICS]
        if unknown:
            print(f"vision-rc play: unknown topics {unknown}; known: {', '.join(msg.TOPICS)}",
                  file=sys.stderr)
            return 2
        commanded = sorted(t.lstrip("/") for t in args.topics
                           if t.lstrip("/") in COMMAND_TOPICS)
        if commanded and not args.commands:
            print(f"vision-rc play: {', '.join(commanded)} moves the robot: not published "
                  "without --commands", file=sys.stderr)
            return 2
    if not args.mcap.is_file():
        print(f"vision-rc play: {args.mcap} does not exist", file=sys.stderr)
        return 2
    stop = threading.Event()
    previous = {sig: signal.signal(sig, lambda *_: stop.set())
                for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        config = TransportConfig(cell=args.cell, entry=args.entry,
                                 zenoh_config=args.zenoh_config)
        with ZenohTransport(config) as transport:
            if not args.into_live_cell and live_rc(transport, stop):
                print(f"vision-rc play: the rc of cell {args.cell!r} at {args.entry} is alive "
                      "(@alive/rc): a running cell would take the log's messages as its own. "
                      "Stop the cell, pick another --cell or --entry, or give "
                      "--into-live-cell", file=sys.stderr)
                return 2
            if args.wait_for:
                missing = transport.watch_alive().wait_for(args.wait_for, args.timeout, stop)
                if missing and not stop.is_set():
                    print(f"vision-rc play: {', '.join(sorted(missing))} not alive after "
                          f"{args.timeout:.0f} s", file=sys.stderr)
                    return 1
            try:
                sent = play(args.mcap, transport, rate=args.rate, topics=args.topics, stop=stop,
                            commands=args.commands)
            except CHUNK_ERRORS as exc:
                raise damage_error(args.mcap, exc) from None
    except (ConfigError, DecodeError) as exc:
        print(f"vision-rc play: {exc}", file=sys.stderr)
        return 2
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    print(f"published {sent} messages from {args.mcap}" + (
        "" if args.commands else
        f" (command keys left out: {', '.join(sorted(COMMAND_TOPICS))}; --commands)"))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
