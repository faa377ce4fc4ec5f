"""``vision-rc service NAME [ARGS...]``: run one service of the cell in this process.

A service that launch started (its own process, its parent's pid in
:data:`~vision_rc.services.base.PARENT_PID_ENV`) ends with ``os._exit`` once its ``main``
has returned and its log and output are flushed: the service has closed its zenoh
session and its files by then, and skipping the interpreter's teardown (every module's
objects, the pybullet, OpenCV and zenoh runtimes) lets launch stop the next service of
its stop order that much sooner.
"""

from __future__ import annotations

import contextlib
import importlib
import logging
import os
import sys
from collections.abc import Sequence

from vision_rc.services import SERVICES

__all__ = ["main"]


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
    code: int = importlib.import_module(SERVICES[name]).main(rest)
    from vision_rc.services.base import PARENT_PID_ENV  # imported by every service

    if os.environ.get(PARENT_PID_ENV) == str(os.getppid()):  # launch's own child process
        _exit_now(code)
    return code


def _exit_now(code: int) -> None:
    """Flush the log and the standard streams, then end the process without teardown."""
    logging.shutdown()
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(OSError, ValueError):
            stream.flush()
    os._exit(code)


if __name__ == "__main__":
    raise SystemExit(main())
