"""``vision-rc``: one console script, one subcommand per tool.

Each subcommand lives in its own module with a ``main(argv) -> int``; it is imported
only when it is called, so ``vision-rc detect`` never pays for pybullet and
``vision-rc bench servo`` never pays for OpenCV.

``vision-rc demo`` and ``vision-rc launch`` run as the console script end with
:func:`exit_now` once their ``main`` has returned (everything written, every service
stopped, the entry lock released): the interpreter's teardown of zenoh, matplotlib,
pinocchio and the rest is skipped (0.4 s).
"""

from __future__ import annotations

import contextlib
import importlib
import logging
import os
import re
import sys
from collections.abc import Sequence

__all__ = ["COMMANDS", "EXIT_AT_ONCE", "describe", "exit_now", "main"]

#: subcommand -> (module with ``main(argv) -> int``, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "demo": ("vision_rc.apps.demo", "the main job: the multi-process workspace demo (or --core)"),
    "run": ("vision_rc.apps.run", "one in-process RC run on the simulated cell (--space joint)"),
    "detect": ("vision_rc.apps.detect", "detect ArUco markers in images, print JSON"),
    "bench": ("vision_rc.apps.bench", "benchmarks (servo: the paper's section III-C)"),
    "launch": ("vision_rc.apps.launch", "start a process set from a launch file"),
    "service": ("vision_rc.apps.service", "run one service (sim, tracker, rc, recorder)"),
    "play": ("vision_rc.apps.play", "republish an MCAP log on zenoh"),
    "view": ("vision_rc.apps.view", "the live cell in Foxglove (a Foxglove WebSocket server)"),
    "report": ("vision_rc.apps.report", "MCAP log -> summary.json and report.png"),
    "log": ("vision_rc.apps.logtools", "MCAP log tools (recover)"),
    "cell": ("vision_rc.apps.cell", "set up and check a cell (init, check)"),
    "adapter": ("vision_rc.apps.adapter",
                "robot-adapter contract: check a live adapter, serve the reference one"),
}


#: the subcommands that end with :func:`exit_now` when run as the console script
EXIT_AT_ONCE = frozenset({"demo", "launch"})


def exit_now(code: int) -> None:
    """Flush the log and the standard streams, then end the process without the
    interpreter's teardown (for a process whose work is all done and closed)."""
    logging.shutdown()
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(OSError, ValueError):
            stream.flush()
    os._exit(code)


#: reST roles with an explicit title (``:func:`title <target>```) and without one
_ROLE_TITLED = re.compile(r":[a-z:]+:`([^`<]*?)\s*<[^`>]*>`")
_ROLE = re.compile(r":[a-z:]+:`(~?)([^`]*)`")
_LITERAL = re.compile(r"``([^`]*)``")


def describe(doc: str | None, paragraphs: int | None = 1) -> str:
    """A command's ``--help`` description from its module docstring: its first
    ``paragraphs`` paragraphs (None: all) as plain text, reST literals and roles reduced
    to their text (a ``~`` target to its last name, as Sphinx shows it)."""
    if not doc:
        return ""
    text = "\n\n".join(doc.strip().split("\n\n")[:paragraphs])
    text = _ROLE_TITLED.sub(lambda m: m.group(1), text)
    text = _ROLE.sub(lambda m: m.group(2).rsplit(".", 1)[-1] if m.group(1) else m.group(2),
                     text)
    return _LITERAL.sub(lambda m: m.group(1), text)


def _usage() -> str:
    width = max(len(name) for name in COMMANDS)
    lines = ["usage: vision-rc [--version] [-h] COMMAND [ARGS...]", "", "commands:"]
    lines += [f"  {name:<{width}}  {text}" for name, (_, text) in COMMANDS.items()]
    lines += ["", "options:", f"  {'--version':<{width}}  print the version and exit",
              f"  {'-h, --help':<{width}}  show this message and exit",
              "", "vision-rc COMMAND --help shows the options of one command."]
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    if not args:  # a bare vision-rc: a usage error
        print(_usage(), file=sys.stderr)
        return 2
    if args[0] in {"-h", "--help"}:
        print(_usage())
        return 0
    if args[0] == "--version":
        from vision_rc import __version__

        print(__version__)
        return 0
    name, rest = args[0], args[1:]
    if name not in COMMANDS:
        print(f"vision-rc: unknown command {name!r}; expected one of {', '.join(COMMANDS)}",
              file=sys.stderr)
        return 2
    module_name, _ = COMMANDS[name]
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as exc:
        if exc.name and module_name.startswith(exc.name):
            print(f"vision-rc: command {name!r} is not available in this build "
                  f"({module_name} is missing)", file=sys.stderr)
            return 2
        raise
    result: int = module.main(rest)
    if argv is None and name in EXIT_AT_ONCE:
        exit_now(result)
    return result


if __name__ == "__main__":
    raise SystemExit(main())
