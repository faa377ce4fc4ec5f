"""``vision-rc adapter``: the robot-adapter contract v2 (docs/robot-adapter.md).

``vision-rc adapter check --entry ENDPOINT --cell NAME [--launch-file F] [--json]`` runs
a conformance check against a live adapter (our sim, the reference adapter, a team's
driver) and prints one row per check: verdict, what was measured, what was expected.
Every wait is bounded (``--timeout`` each, ``--startup-timeout`` for the token) and a
failed wait says what it waited for. The robot is moved by one joint, a small amount,
along a smooth profile far inside its limits, and brought back to where it started.
The check signs its chunks with the run secret it is given (``--secret-file``, or
``VISION_RC_SECRET_FILE``), the one the adapter was started with, and puts one chunk
signed with another key, which must be refused as ``auth``; without a secret it sends
unsigned chunks (for an adapter started ``--insecure``) and skips that line.
Exit code 0 when every check passes, 1 when one fails, 2 for bad arguments.

``vision-rc adapter serve [ARGS]`` runs the reference adapter
(:mod:`vision_rc.adapters.kinematic`).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from dataclasses import asdict
from pathlib import Path

from vision_rc.adapters.check import Conformance
from vision_rc.adapters.contract import (
    CONTRACT_VERSION,
    ROBOT_TOKEN,
)
from vision_rc.adapters.probe import Check, Outcome, Probe, Row
from vision_rc.config.launch import DEFAULT_LAUNCH_FILE, load_launch_file
from vision_rc.errors import ConfigError
from vision_rc.kinematics import RobotModel
from vision_rc.wire.auth import SECRET_ENV, RunSecret, secret_path
from vision_rc.wire.status import Mode
from vision_rc.wire.transport import TransportConfig, ZenohTransport

__all__ = ["Check", "Conformance", "Outcome", "Probe", "Row", "main"]


# ---------------------------------------------------------------------- the command

def table(rows: Sequence[Row]) -> str:
    head = ("check", "verdict", "measured", "expected")
    cells = [head] + [(r.check, r.verdict.upper(), r.measured, r.expected) for r in rows]
    widths = [max(len(c[i]) for c in cells) for i in range(3)]
    lines = ["  ".join(c[i].ljust(widths[i]) for i in range(3)) + "  " + c[3] for c in cells]
    lines.insert(1, "-" * len(lines[0]))
    return "\n".join(lines)


def _check_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="vision-rc adapter check",
                                description="conformance check of a live robot adapter "
                                            f"(contract v{CONTRACT_VERSION})")
    p.add_argument("--entry", help="the cell's entry endpoint, e.g. tcp/127.0.0.1:7447 "
                                   "(default: the launch file's)")
    p.add_argument("--cell", help="cell name (default: the launch file's)")
    p.add_argument("--launch-file", type=Path, default=DEFAULT_LAUNCH_FILE,
                   help="the robot (URDF, limits, home, Ts, mode) comes from its cell config "
                        "(default services/cell.toml)")
    p.add_argument("--zenoh-config", type=Path, help="zenoh config file (several hosts)")
    p.add_argument("--mode", choices=[m.value for m in Mode],
                   help="the adapter's mode (default: the cell config's)")
    p.add_argument("--token", default=ROBOT_TOKEN,
                   help=f"the adapter's liveliness token (default {ROBOT_TOKEN!r})")
    p.add_argument("--joint", type=int, help="index of the joint to move (default: the one "
                                             "with the widest range)")
    p.add_argument("--tolerance", type=float, default=0.03,
                   help="tracking and hold tolerance, rad (default 0.03)")
    p.add_argument("--timeout", type=float, default=10.0, help="bound of each wait, s")
    p.add_argument("--startup-timeout", type=float, default=60.0,
                   help="how long to wait for the liveliness token, s")
    p.add_argument("--secret-file", type=Path, metavar="PATH",
                   help="the run secret the adapter was started with: the check signs its "
                        f"chunks with it (default ${SECRET_ENV}; without one the chunks go "
                        "unsigned, for an adapter started --insecure)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    return p


def check(argv: Sequence[str]) -> int:
    args = _check_parser().parse_args(list(argv))
    try:
        launch = load_launch_file(args.launch_file)
        cfg = launch.cell_config
        model = RobotModel(cfg.urdf, cfg.flange_link)
        home = (model.check_q(cfg.home, "home") if cfg.home is not None else None)
        transport_config = TransportConfig(cell=args.cell or launch.cell,
                                           entry=args.entry or launch.entry,
                                           zenoh_config=args.zenoh_config)
        if args.joint is not None and not 0 <= args.joint < model.nq:
            raise ConfigError(f"--joint {args.joint}: expected 0 .. {model.nq - 1}")
        path = secret_path(args.secret_file)
        secret = RunSecret.load(path) if path is not None else None
    except ConfigError as exc:
        print(f"vision-rc adapter check: {exc}", file=sys.stderr)
        return 2
    mode = Mode(args.mode or cfg.mode)
    with ZenohTransport(transport_config) as transport:
        conformance = Conformance(Probe(transport), model, round(cfg.Ts * 1e9), cfg.N, home,
                                  mode, tolerance=args.tolerance, timeout=args.timeout,
                                  startup_timeout=args.startup_timeout, token=args.token,
                                  joint=args.joint, secret=secret)
        rows = conformance.run()
    passed = all(r.verdict != Outcome.FAIL for r in rows)
    if args.json:
        print(json.dumps({"contract": CONTRACT_VERSION, "cell": transport_config.cell,
                          "entry": transport_config.entry, "mode": mode.value,
                          "passed": passed, "checks": [asdict(r) for r in rows]}))
    else:
        print(f"robot-adapter contract v{CONTRACT_VERSION}: {transport_config.cell} at "
              f"{transport_config.entry}, {mode.value}")
        print(table(rows))
        failed = [r.check for r in rows if r.verdict == Outcome.FAIL]
        print("all checks passed" if passed else f"FAILED: {', '.join(failed)}")
    return 0 if passed else 1


def main(argv: Sequence[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    usage = ("usage: vision-rc adapter {check,serve} [ARGS...]\n\n"
             "  check  conformance check of a live robot adapter\n"
             "  serve  run the reference (kinematic) adapter")
    if not args or args[0] in {"-h", "--help"}:
        print(usage)
        return 0 if args else 2
    if args[0] == "check":
        return check(args[1:])
    if args[0] == "serve":
        from vision_rc.adapters import kinematic

        return kinematic.main(args[1:])
    print(f"vision-rc adapter: unknown subcommand {args[0]!r}\n{usage}", file=sys.stderr)
    return 2


if __name__ == "__main__":
    raise SystemExit(main())
