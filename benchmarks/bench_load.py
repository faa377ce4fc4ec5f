"""The realtime cell with both cores saturated by another process (issue 15, "Under load").

    .venv/bin/python benchmarks/bench_load.py                 # 10 cycles, unloaded then loaded
    .venv/bin/python benchmarks/bench_load.py --cycles 6 --burners 2 --out runs/load

Runs ``vision-rc launch`` twice in one session on the short cell of
``tests/data/record.toml`` (12 via-points, T = 0.1 s, frames at the via-points only) in
``--mode realtime``: once as the machine is, once with ``--burners`` processes spinning
(``stress-ng --cpu N`` if it is installed, else Python loops) for exactly the run's
duration. For each run it reads the MCAP and prints one table row:

- ``underruns``: the sim's underrun count (``sim/status``; samples the robot held its
  last setpoint) and the underrun episodes (ok -> underrun transitions), up to the rc's
  last chunk;
- ``worst lateness``: the worst setpoint lateness, ms -- for each ``robot/setpoints``
  chunk, how far the sim had already gone past the chunk's first sample when the chunk
  arrived (the sim's sample at the chunk's recorder log time, interpolated from the
  ``sim/status`` log times; same host), times Ts; negative: ahead of need (the lead);
  only while the rc streams (launch stops the rc first, and the sim then holds);
- ``refused``: chunks the sim refused, by reason (``repeated_or_late`` is a resend or a
  chunk wholly in the past: dropped, harmless; any other reason would be a limit);
- ``limits``: whether every setpoint and every joint state is within the URDF position
  range and every chunk within the velocity and acceleration limits the rc enforces;
- the cycles completed, the last cycle's true via-point RMS and launch's exit code.

The machine may already be busy with other work: the load average before each run is
printed with it.
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from collections import Counter
from collections.abc import Iterator, Sequence
from contextlib import contextmanager, suppress
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
RECORD = ROOT / "tests" / "data" / "record.toml"

__all__ = ["LoadRun", "analyse", "burners", "main", "run_cell", "short_cell"]


@dataclass
class LoadRun:
    """What one realtime run did (see the module docstring)."""

    label: str
    code: int
    wall_s: float
    load_before: float
    cycles: int
    last_true_rms_mm: float | None
    underruns: int
    underrun_episodes: int
    worst_lateness_ms: float
    median_lead_ms: float
    refused: dict[str, int] = field(default_factory=dict)
    limit_violation: str | None = None
    reentered: bool = False


def short_cell(directory: Path) -> Path:
    """The short cell as a launch file in ``directory`` (absolute paths)."""
    from vision_rc.config.launch import load_launch_file

    return load_launch_file(RECORD, {"scenario.lead_in_s": 3.0}).write(directory / "cell.toml")


@contextmanager
def burners(count: int) -> Iterator[list[int]]:
    """``count`` processes spinning a core each while the block runs (stress-ng if the
    system has it, else Python loops); their pids."""
    if count <= 0:
        yield []
        return
    stress = shutil.which("stress-ng")
    if stress:
        procs = [subprocess.Popen([stress, "--cpu", str(count), "--timeout", "3600s", "--quiet"],
                                  start_new_session=True)]
    else:
        procs = [subprocess.Popen([sys.executable, "-c", "while True: pass"],
                                  start_new_session=True) for _ in range(count)]
    try:
        yield [p.pid for p in procs]
    finally:
        for p in procs:
            with suppress(ProcessLookupError):
                os.killpg(p.pid, signal.SIGTERM)
            p.wait(30)


def run_cell(out: Path, launch_file: Path, *, port: int, cycles: int,
             burn: int = 0, label: str = "") -> LoadRun:
    """One realtime launch (with ``burn`` burners for its whole duration), analysed."""
    load = os.getloadavg()[0]
    t0 = time.monotonic()
    with burners(burn):
        proc = subprocess.run(
            [sys.executable, "-m", "vision_rc.apps.cli", "launch", str(launch_file), "--mode",
             "realtime", "--cycles", str(cycles), "--entry", f"tcp/127.0.0.1:{port}", "--out",
             str(out), "--quiet"], cwd=ROOT, capture_output=True, text=True, check=False)
    wall = time.monotonic() - t0
    (out / "launch.out").write_text(proc.stdout + proc.stderr)
    return analyse(out, label or ("loaded" if burn else "unloaded"), proc.returncode, wall,
                   load)


def analyse(out: Path, label: str, code: int, wall_s: float, load: float) -> LoadRun:
    """Read a realtime run's folder (its MCAP segments, summary and sim log)."""
    from vision_rc.apps.logtools import segment_messages
    from vision_rc.config.launch import load_launch_file
    from vision_rc.kinematics import RobotModel
    from vision_rc.services.rc import SetpointLimits
    from vision_rc.wire import messages as m

    cfg = load_launch_file(out.parent / "cell.toml").cell_config
    statuses: list[tuple[int, m.SimStatus]] = []
    chunks: list[tuple[int, m.SetpointChunk]] = []
    joints: list[np.ndarray] = []
    for _schema, channel, message in segment_messages(out / "run.mcap"):
        name = channel.topic.lstrip("/")
        if name == m.SIM_STATUS:
            statuses.append((message.log_time, m.decode(name, message.data)))
        elif name == m.ROBOT_SETPOINTS:
            chunks.append((message.log_time, m.decode(name, message.data)))
        elif name == m.ROBOT_JOINT_STATES:
            joints.append(np.asarray(m.decode(name, message.data).positions))
    # the sim's progress (sample against wall-clock log time) at each chunk's arrival
    times = np.array([t for t, _ in statuses], dtype=float)
    samples = np.array([s.sample for _, s in statuses], dtype=float)
    lateness = [float(np.interp(t, times, samples) - c.start_sample) * cfg.Ts * 1e3
                for t, c in chunks if t > times[0]]  # before its first status the sim waits
    # launch stops the rc first: the sim then holds (an underrun by design); count only
    # what happened while the rc still streamed
    rc_end = max(t for t, _ in chunks)
    statuses = [(t, s) for t, s in statuses if t <= rc_end]
    health = [s.health for _, s in statuses]
    episodes = sum(1 for a, b in itertools.pairwise(health)
                   if a != "underrun" and b == "underrun")
    robot = RobotModel(cfg.urdf, cfg.flange_link)
    limits = SetpointLimits(robot, cfg.Ts, None, cfg.home)
    violation = None
    for _, c in chunks:
        q = np.asarray(c.positions)
        if len(q) > 2:
            violation = limits.violation(q[2:], q[:2], c.start_sample + 2)
        elif np.any((q < limits.lower) | (q > limits.upper)):
            violation = f"chunk at sample {c.start_sample} beyond the position range"
        if violation:
            break
    if violation is None and joints:
        js = np.vstack(joints)
        if np.any((js < limits.lower - 1e-6) | (js > limits.upper + 1e-6)):
            violation = "a joint state beyond the URDF position range"
    summary_path = out / "summary.json"
    cycles = json.loads(summary_path.read_text())["cycles"] if summary_path.is_file() else []
    last = cycles[-1]["true"]["knot_pos_rms"] if cycles else None
    sim_log = (out / "logs" / "sim.log").read_text(errors="replace")
    return LoadRun(label, code, wall_s, load, len(cycles),
                   None if last is None else last * 1e3, statuses[-1][1].underruns, episodes,
                   max(lateness), -float(np.median(lateness)), dict(statuses[-1][1].refused),
                   violation, "setpoints again after" in sim_log)


def table(runs: Sequence[LoadRun]) -> str:
    head = ("| run | load avg before | exit | cycles | last true RMS mm | underruns (samples) "
            "| underrun episodes | worst setpoint lateness ms | median lead ms | refused "
            "| within limits | wall s |")
    rows = [head, "|" + "---|" * 12]
    for r in runs:
        rms = "-" if r.last_true_rms_mm is None else f"{r.last_true_rms_mm:.3f}"
        refused = ", ".join(f"{k} {v}" for k, v in sorted(r.refused.items())) or "none"
        rows.append(f"| {r.label} | {r.load_before:.1f} | {r.code} | {r.cycles} | {rms} | "
                    f"{r.underruns} | {r.underrun_episodes} | {r.worst_lateness_ms:+.1f} | "
                    f"{r.median_lead_ms:.1f} | {refused} | "
                    f"{'yes' if r.limit_violation is None else r.limit_violation} | "
                    f"{r.wall_s:.0f} |")
    return "\n".join(rows)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cycles", type=int, default=10)
    parser.add_argument("--burners", type=int, default=os.cpu_count() or 2,
                        help="processes spinning a core each in the loaded run (default: "
                             "one per core)")
    parser.add_argument("--out", type=Path, default=ROOT / "runs" / "bench_load")
    parser.add_argument("--port", type=int, default=17960)
    parser.add_argument("--json", type=Path, help="also write the rows here")
    args = parser.parse_args(list(argv) if argv is not None else None)
    args.out.mkdir(parents=True, exist_ok=True)
    launch_file = short_cell(args.out)
    runs = [run_cell(args.out / "unloaded", launch_file, port=args.port, cycles=args.cycles),
            run_cell(args.out / "loaded", launch_file, port=args.port + 1, cycles=args.cycles,
                     burn=args.burners)]
    print(f"realtime, n = 12, T = 0.1 s, {args.cycles} cycles; loaded: {args.burners} "
          f"{'stress-ng' if shutil.which('stress-ng') else 'Python'} burner(s) on "
          f"{os.cpu_count()} cores")
    print(table(runs))
    if args.json is not None:
        args.json.write_text(json.dumps([asdict(r) for r in runs], indent=1) + "\n")
    counts = Counter(r.code for r in runs)
    return 0 if counts.get(0, 0) == len(runs) else 1


if __name__ == "__main__":
    raise SystemExit(main())
