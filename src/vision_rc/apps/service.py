"""``vision-rc service NAME [ARGS...]``: run one service of the cell in this process.

Started by launch while it runs the cell check
(:data:`~vision_rc.services.base.START_GATE_ENV` set), the process imports the service's
modules -- most of its start-up -- and then waits for launch's "go" on its stdin before
it parses its arguments, opens zenoh or reads any file; anything else (the check failed,
launch ended: end of file) and it exits 2 without having started the service.

A service that launch started (its own process, its parent's pid in
:data:`~vision_rc.services.base.PARENT_PID_ENV`) ends with ``os._exit`` once its ``main``
has returned and its log and output are flushed: the service has closed its zenoh
session and its files by then, and skipping the interpreter's teardown (every module's
objects, the pybullet, OpenCV and zenoh runtimes) lets launch stop the next service of
its stop order that much sooner.
"""

from __future__ import annotations

import importlib
import os
import sys
from collections.abc import Sequence

from vision_rc.apps.cli import exit_now
from vision_rc.services import SERVICES

__all__ = ["GATE_WAITING", "main"]

#: what a gated service process says once its modules are imported
GATE_WAITING = "modules imported; waiting for launch to release the start (the cell check)"


def main(argv: Sequence[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    if not args or args[0] in {"-h", "--help"}:
        print("usage: vision-rc service NAME [ARGS...]\n\nservices: " + ", ".join(SERVICES)
              + "\n\nvision-rc service NAME --help shows the options of one service.")
        return 0 if args else 2
    name, rest = args[0], args[1:]
    if name not in SERVICES:
        print(f"vision-rc service: unknown service {name!r}; expected one of "
              f"{', '.join(SERVICES)}", file=sys.stderr)
        return 2
    module = importlib.import_module(SERVICES[name])
    from vision_rc.services.base import PARENT_PID_ENV, START_GATE_ENV  # every service's

    if os.environ.get(START_GATE_ENV):
        print(f"vision-rc service {name}: {GATE_WAITING}", file=sys.stderr, flush=True)
        if not _released():
            print(f"vision-rc service {name}: launch did not release the start (the cell "
                  "check failed, or launch ended); not started", file=sys.stderr, flush=True)
            return 2
    code: int = module.main(rest)
    if os.environ.get(PARENT_PID_ENV) == str(os.getppid()):  # launch's own child process
        exit_now(code)
    return code


def _released() -> bool:
    """Wait for launch's word on stdin: True for "go"."""
    try:
        line = sys.stdin.buffer.readline()
    except (OSError, ValueError):  # no stdin at all
        return False
    return line.strip() == b"go"


if __name__ == "__main__":
    raise SystemExit(main())
