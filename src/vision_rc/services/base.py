"""What every service shares: arguments, logging, signals, the transport, readiness.

A service module has ``main(argv) -> int`` (parses arguments, loads the launch file) and
``run(launch, transport, stop, **options) -> int`` (the logic, driven by any
:class:`~vision_rc.wire.transport.Transport`). :func:`serve` connects the two: it installs
SIGINT/SIGTERM handlers that set ``stop``, opens the zenoh session as a context manager
and returns the exit code (0 on a clean stop, 2 for bad configuration, 1 for a fault).

The services that command or move the robot (the rc, the sim, a robot adapter) take the
run secret (:mod:`vision_rc.wire.auth`) with :func:`add_secret_arguments`: without
``--secret-file`` or ``VISION_RC_SECRET_FILE`` they refuse to start (exit 2) unless
``--insecure`` says to send or take unsigned chunks.
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
import os
import signal
import sys
import threading
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from vision_rc.apps.cli import describe
from vision_rc.config.launch import (
    CONSUMERS,
    DEFAULT_LAUNCH_FILE,
    LaunchFile,
    ServiceSpec,
    load_launch_file,
    with_cli_overrides,
)
from vision_rc.errors import ConfigError, FaultError
from vision_rc.wire.auth import SECRET_ENV, SECRET_FILE_NAME, RunSecret, secret_path
from vision_rc.wire.status import Mode
from vision_rc.wire.transport import AliveSet, Publisher, Transport, ZenohTransport

__all__ = ["PARENT_PID_ENV", "START_GATE_ENV", "ServiceContext", "add_secret_arguments",
           "base_parser", "configure_logging", "run_secret", "serve", "wait_for_consumers"]

log = logging.getLogger(__name__)

RunFn = Callable[..., int]


def configure_logging(level: str = "INFO", name: str = "vision_rc") -> None:
    logging.basicConfig(
        level=getattr(logging, level.upper(), logging.INFO), stream=sys.stderr,
        format=f"%(asctime)s {name} %(levelname)s %(name)s: %(message)s", force=True)


def base_parser(service: str, description: str) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog=f"vision-rc service {service}",
                                     description=describe(description))
    parser.add_argument("--launch-file", type=Path, default=DEFAULT_LAUNCH_FILE,
                        help="launch file naming the cell and its config "
                             "(default: services/cell.toml)")
    parser.add_argument("--cell", help="cell name (zenoh prefix vrc/<cell>/), overrides the file")
    parser.add_argument("--entry", help="entry endpoint, e.g. tcp/127.0.0.1:7447")
    parser.add_argument("--zenoh-config", type=Path,
                        help="zenoh config file (several hosts); replaces the loopback defaults")
    parser.add_argument("--seed", type=int, help="random seed, overrides the file")
    parser.add_argument("--n", type=int, help="via-points per cycle, overrides the file")
    parser.add_argument("--T", type=float, help="knot span (s), overrides the file")
    parser.add_argument("--degree", type=int, help="spline degree (3 or 5)")
    parser.add_argument("--kp", type=float, help="learning gain, Kp = kp * I6")
    parser.add_argument("--mode", choices=tuple(Mode),
                        help="how the run keeps time (lockstep or realtime), overrides the file")
    parser.add_argument("--camera-rate", type=float, dest="camera_rate_hz",
                        help="free-running camera rate (Hz, 0 = via-point frames only)")
    parser.add_argument("--via-window", type=float, dest="via_window_ms", metavar="MS",
                        help="fuse every frame within MS of a via-point instant into its "
                             "measurement ([tracker] via_window_ms; the sim renders them at "
                             "30 Hz)")
    parser.add_argument("--lead-in", type=float, dest="lead_in_s",
                        help="home -> path lead-in (s)")
    parser.add_argument("--warm-up", type=float, dest="warm_up_s",
                        help="time on the path before cycle 0 (s)")
    parser.add_argument("--alone", action="store_true",
                        help="run as the only service of the set: publish without waiting for "
                             "consumers (replays, tests)")
    parser.add_argument("--log-level", default="INFO",
                        help="logging level (DEBUG, INFO, WARNING, ERROR; default INFO)")
    return parser


def add_secret_arguments(parser: argparse.ArgumentParser) -> None:
    """``--secret-file`` and ``--insecure`` (the rc and the robot's side)."""
    parser.add_argument("--secret-file", type=Path, metavar="PATH",
                        help=f"the run secret that signs robot/setpoints (launch writes "
                             f"{SECRET_FILE_NAME}, mode 0600, in the run folder; default: "
                             f"${SECRET_ENV})")
    parser.add_argument("--insecure", action="store_true",
                        help="no run secret: send, or take, unsigned setpoint chunks from "
                             "anybody on the cell's zenoh (tests, replays; never a real robot)")


def run_secret(args: argparse.Namespace, service: str) -> RunSecret | None:
    """The run secret ``args`` name, or None with ``--insecure``; ConfigError if neither."""
    path = secret_path(args.secret_file)
    if path is not None:
        return RunSecret.load(path)
    if args.insecure:
        log.warning("%s: --insecure: setpoint chunks are not authenticated; any process on "
                    "the cell's zenoh can move the robot", service)
        return None
    raise ConfigError(f"{service}: no run secret; give --secret-file PATH (launch writes "
                      f"{SECRET_FILE_NAME} in the run folder) or set {SECRET_ENV}, or "
                      "--insecure to use unsigned setpoint chunks")


def load_from_args(args: argparse.Namespace) -> LaunchFile:
    return with_cli_overrides(load_launch_file(args.launch_file), args)


class ServiceContext:
    """Signals -> ``stop``; restores the previous handlers on exit."""

    def __init__(self) -> None:
        self.stop = threading.Event()
        self._previous: dict[int, Any] = {}

    def __enter__(self) -> ServiceContext:
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._previous[sig] = signal.signal(sig, self._on_signal)
        return self

    def _on_signal(self, signum: int, _frame: Any) -> None:
        log.info("received %s, stopping", signal.Signals(signum).name)
        self.stop.set()

    def __exit__(self, *_exc: object) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)


#: set by launch to its pid: a service started by launch stops when launch dies
PARENT_PID_ENV = "VISION_RC_PARENT_PID"
#: set by launch while it runs the cell check: the service process imports its modules,
#: then waits for "go" on its stdin before it does anything else (apps.service)
START_GATE_ENV = "VISION_RC_START_GATE"


def stop_with_parent() -> None:
    """Have the kernel send SIGTERM to this process when the launch that started it dies.

    Only where launch said so (:data:`PARENT_PID_ENV`) and on Linux (``prctl``
    ``PR_SET_PDEATHSIG``); SIGTERM stops a service as a Ctrl-C does (the recorder closes
    its file, the robot holds). A launch killed outright then leaves no service running.
    """
    parent = os.environ.get(PARENT_PID_ENV)
    if not parent or not sys.platform.startswith("linux"):
        return
    import ctypes

    PR_SET_PDEATHSIG = 1
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0)
    except (OSError, AttributeError):
        log.warning("cannot ask to be stopped with launch (prctl unavailable)")
        return
    if str(os.getppid()) != parent:  # launch died before the request took effect
        os.kill(os.getpid(), signal.SIGTERM)


def serve(service: str, argv: Sequence[str] | None, parser: argparse.ArgumentParser,
          run: RunFn, options: Callable[[argparse.Namespace], dict[str, Any]] | None = None
          ) -> int:
    """Parse, load, open zenoh, run until stopped; exit code 0 clean, 1 fault, 2 config."""
    args = parser.parse_args(list(argv) if argv is not None else None)
    configure_logging(args.log_level, service)
    stop_with_parent()
    try:
        launch = load_from_args(args)
        if args.alone:
            launch = dataclasses.replace(launch, services=(ServiceSpec(service),))
        extra = options(args) if options is not None else {}
    except ConfigError as exc:
        log.error("configuration refused: %s", exc)
        return 2
    with ServiceContext() as ctx:
        try:
            with ZenohTransport(launch.transport) as transport:
                code = run(launch, transport, ctx.stop, **extra)
        except ConfigError as exc:
            log.error("configuration refused: %s", exc)
            return 2
        except FaultError as exc:
            log.error("fault: %s", exc)
            return 1
    log.info("%s stopped (exit %d)", service, code)
    return code


def wait_for_consumers(service: str, launch: LaunchFile, transport: Transport,
                       stop: threading.Event, publishers: Sequence[Publisher] = ()
                       ) -> AliveSet | None:
    """Wait until the services this one feeds are alive (those in the launch set), then
    until each of ``publishers`` has a matching subscriber (zenoh matching status).

    A consumer declares its subscribers before its liveliness token, so once the token is
    seen nothing published is lost; the matching status is the network's own word on it.
    Returns the liveliness set, or None if ``stop`` was set first. Raises FaultError
    after the launch file's startup timeout.
    """
    present = {s.name for s in launch.services}
    wanted = {c for c in CONSUMERS[service] if c in present}
    alive = transport.watch_alive()
    if not wanted:
        return alive
    log.info("waiting for %s", ", ".join(sorted(wanted)))
    missing = alive.wait_for(wanted, launch.startup_timeout_s, stop)
    if stop.is_set():
        return None
    if missing:
        raise FaultError(f"{service}: {', '.join(sorted(missing))} not alive after "
                         f"{launch.startup_timeout_s:.0f} s")
    for pub in publishers:
        if not pub.wait_matched(launch.startup_timeout_s, stop):
            if stop.is_set():
                return None
            raise FaultError(f"{service}: nobody subscribes to {pub.name} after "
                             f"{launch.startup_timeout_s:.0f} s")
    return alive

