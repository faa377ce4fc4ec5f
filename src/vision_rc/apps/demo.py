"""``vision-rc demo``: the project's main job.

The multi-process workspace demo (paper Scenario B): ``vision-rc launch
services/cell.toml`` starts sim, tracker, rc and recorder as separate processes on
loopback zenoh, in lockstep, prints the measured and the true via-point errors of every
cycle and leaves ``runs/<name>/`` with ``run.mcap``, ``summary.json``, ``report.png``
and the services' logs. Options not listed here are passed on to ``vision-rc launch``
(``--paper``, ``--cycles``, ``--seed``, ``--T`` ...).

``--core`` runs the core's convergence demo on a lagged plant instead (no robot, no
camera, a few seconds).
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Sequence
from pathlib import Path

from vision_rc.apps.cli import describe
from vision_rc.config.paths import CHECKOUT_LAUNCH_FILE

__all__ = ["main"]



def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="vision-rc demo",
                                description=describe(__doc__, paragraphs=None),
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--core", action="store_true",
                   help="run the core's lagged-plant demo instead of the workspace cell")
    p.add_argument("--launch-file", type=Path, default=None,
                   help="launch file (default services/cell.toml of this checkout)")
    p.add_argument("--out", type=Path, default=None,
                   help="run folder (default runs/<demo>-<UTC time>)")
    return p


def _stamp() -> str:
    return time.strftime("%Y%m%dT%H%M%SZ", time.gmtime())


def _run_core(args: argparse.Namespace, rest: list[str]) -> int:
    from vision_rc.apps.lagdemo import LagDemoConfig, run_lag_demo, write_summary

    extra = argparse.ArgumentParser(prog="vision-rc demo --core")
    extra.add_argument("--cycles", type=int, default=8, help="learning cycles (default 8)")
    extra.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    opts = extra.parse_args(rest)
    summary = run_lag_demo(LagDemoConfig(cycles=opts.cycles, seed=opts.seed))
    out = args.out or Path("runs") / f"core-{_stamp()}"
    write_summary(summary, out / "summary.json")
    print(f"run folder: {out}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    args, rest = _parser().parse_known_args(argv)
    if args.core:
        return _run_core(args, rest)
    launch_file = args.launch_file
    if launch_file is None:
        launch_file = Path("services/cell.toml")
        if not launch_file.is_file():
            launch_file = CHECKOUT_LAUNCH_FILE
    if not launch_file.is_file():
        print(f"vision-rc demo: no launch file at {launch_file}; run from the repository root "
              "or pass --launch-file services/cell.toml")
        return 2
    out = args.out or Path("runs") / f"workspace-{_stamp()}"
    from vision_rc.apps import launch

    return launch.main([str(launch_file), "--out", str(out), *rest])
