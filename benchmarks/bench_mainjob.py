"""The main job's wall time (``vision-rc launch services/cell.toml``) at several settings.

    .venv/bin/python benchmarks/bench_mainjob.py                 # old and new settings, 2 each
    .venv/bin/python benchmarks/bench_mainjob.py --repeat 3
    .venv/bin/python benchmarks/bench_mainjob.py --old-src /tmp/old/src   # against old code

Each run is the whole process set (recorder, sim, tracker, rc on loopback zenoh, lockstep,
the launch file's 5 cycles of 60 via-points), started as a user starts it; its wall time is
from the launcher's start to its exit. The settings are run interleaved (A B A B ...), so a
machine shared with other jobs loads both sides alike: compare the ratios. Settings:

* ``old``: the free-running camera at 10 Hz (``--camera-rate 10``, the former default);
* ``new``: the launch file's rate (2 Hz);
* ``old-code`` (with ``--old-src DIR``): the code under ``DIR`` (e.g. a ``git worktree`` of an
  older commit, its ``src``; put first on ``PYTHONPATH``) at its own launch file's settings.

Printed per run: wall time, the sim's own timing line (physics, render, encode+publish,
truth), the tracker's, the rc's and the recorder's, and whether its summary.json equals the
first run's of the same setting (a digest: the table's numbers themselves are in each run
folder's summary.json). Then a table of the medians.
"""

from __future__ import annotations

import argparse
import hashlib
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _launch(out: Path, launch_file: Path, extra: list[str], env: dict[str, str],
            entry: str) -> tuple[float, int]:
    cmd = [sys.executable, "-m", "vision_rc.apps.cli", "launch", str(launch_file),
           "--out", str(out), "--quiet", "--entry", entry, *extra]
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                          text=True, check=False)
    wall = time.perf_counter() - t0
    (out / "launch.out").write_text(proc.stdout)
    return wall, proc.returncode


def _timings(out: Path) -> dict[str, str]:
    lines = {}
    for service in ("sim", "tracker", "rc", "recorder"):
        log = out / "logs" / f"{service}.log"
        text = log.read_text() if log.exists() else ""
        found = re.findall(r"timing: (.*)", text)
        lines[service] = found[-1] if found else "(no timing line)"
    return lines


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()[:12] if path.exists() else "missing"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=2, help="runs per setting (default 2)")
    parser.add_argument("--launch-file", type=Path, default=ROOT / "services" / "cell.toml",
                        help="the launch file (default services/cell.toml)")
    parser.add_argument("--old-src", type=Path,
                        help="also run the code under this src folder (an older checkout)")
    parser.add_argument("--settings", default="old,new",
                        help="comma-separated settings to run: old, new (default old,new)")
    parser.add_argument("--cycles", type=int, help="override the launch file's cycles")
    parser.add_argument("--keep", type=Path, help="keep the run folders under this folder")
    parser.add_argument("--entry", default="tcp/127.0.0.1:17447",
                        help="the cells' entry endpoint (default tcp/127.0.0.1:17447, not "
                             "the launch file's 7447: a demo running beside is another cell)")
    args = parser.parse_args()

    env = dict(os.environ, TQDM_DISABLE="1")
    settings: dict[str, tuple[list[str], dict[str, str], Path]] = {}
    chosen = [s.strip() for s in args.settings.split(",") if s.strip()]
    cycles = ["--cycles", str(args.cycles)] if args.cycles else []
    if "old" in chosen:
        settings["old"] = (["--camera-rate", "10", *cycles], env, args.launch_file)
    if "new" in chosen:
        settings["new"] = (cycles, env, args.launch_file)
    if args.old_src is not None:
        old_env = dict(env, PYTHONPATH=f"{args.old_src.resolve()}{os.pathsep}"
                       f"{env.get('PYTHONPATH', '')}")
        old_launch = args.old_src.resolve().parent / "services" / "cell.toml"
        settings["old-code"] = (cycles, old_env, old_launch)

    base = args.keep if args.keep is not None else Path(tempfile.mkdtemp(prefix="bench_main_"))
    walls: dict[str, list[float]] = {name: [] for name in settings}
    first_digest: dict[str, str] = {}
    for rep in range(args.repeat):
        for name, (extra, run_env, launch_file) in settings.items():
            out = base / f"{name}-{rep}"
            wall, rc = _launch(out, launch_file, extra, run_env, args.entry)
            digest = _digest(out / "summary.json")
            same = first_digest.setdefault(name, digest) == digest
            walls[name].append(wall)
            print(f"{name:9s} run {rep}: {wall:6.1f} s wall, exit {rc}, summary {digest}"
                  f"{'' if same else ' (differs from run 0)'}", flush=True)
            for service, line in _timings(out).items():
                print(f"    {service:8s} {line}", flush=True)
    print("\n| setting | runs | median wall (s) | min | max |")
    print("|---|---|---|---|---|")
    for name, values in walls.items():
        print(f"| {name} | {len(values)} | {statistics.median(values):.1f} | "
              f"{min(values):.1f} | {max(values):.1f} |")
    if "old" in walls and "new" in walls:
        ratio = statistics.median(walls["new"]) / statistics.median(walls["old"])
        print(f"\nnew / old: {ratio:.2f}")
    print(f"run folders: {base}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
