"""``vision-rc launch services/cell.toml [--cycles K] [--out DIR] [--summary PATH]``.

Starts the process set of a launch file (each service a child process with its own log
in ``DIR/logs/``), waits for every service's liveliness token (declared only once the
service is ready), shows a progress bar and one table row per cycle (measured and true
via-point errors), and after K cycles -- or on SIGINT/SIGTERM -- stops the services in
order (rc, tracker, sim, recorder last) with SIGINT, then writes ``DIR/summary.json``
and ``DIR/report.png`` from the log and exits 0.

A restartable service (by default the stateless ones: tracker, camera, recorder --
``restartable`` in the launch file, :data:`vision_rc.config.launch.RESTARTABLE_BY_DEFAULT`)
that dies is restarted, each time with a new log (``logs/tracker.restart1.log``, ...), at
most :data:`RESTART_LIMIT` times within :data:`RESTART_WINDOW_S`; one more crash in that
window stops the set with the reason. While the tracker is gone the rc keeps the robot
on its current control points and the via-points nobody measured count as missing. A
restarted recorder continues in a new segment ``run-1.mcap``, ``run-2.mcap``, ... and
the crashed segment is replaced by its salvage (:func:`vision_rc.apps.logtools.recover`;
the raw file kept as ``run.crashed.mcap``), so every segment is a finished MCAP that
``vision-rc report`` and ``vision-rc play`` read with ``run.mcap``.

If a required service that is not restartable (the sim, the rc) dies, the rest are
stopped (the robot stops: nothing streams to it), launch names it with its last log
lines, writes ``summary.json`` and ``report.png`` of the cycles completed so far, and
exits 1. A dead recorder's log is salvaged the same way. The launcher's own zenoh session
joins the cell like any other peer (it is started first, so it holds the entry endpoint).

One cell per entry endpoint on a machine: launch holds a lock file per endpoint
(:func:`claim_entry`, in the temp folder); a second launch on a taken endpoint refuses
(exit 2), naming the cell, launch file and pid that hold it; ``--entry auto`` picks a
free loopback port instead. Launch samples every service's resident memory (VmRSS) while
the cell runs into ``logs/memory.tsv`` and prints it at the start and the end.

Before any service starts, launch runs ``vision-rc cell check`` on the launch file's cell
(:func:`vision_rc.apps.preflight.check_before_start`: every file, then every via-point's
reach, margins, speeds and view) and refuses to start (exit 2) with the same messages
when a via-point is not usable; ``--no-check`` skips it. The service processes are
started meanwhile, but held at a gate (:mod:`vision_rc.apps.service`): they import their
modules and wait, before they parse their arguments, open zenoh or read a file, until
the check has passed; a failed check ends them there and removes their empty logs.

While the cell runs, a cycle in which the tracker accepted fewer than half of the
via-point frames gets a warning line after its table row, with the refusal counts per
reason and what to check; a run in which no via-point error was accepted at all ends
with that message and exit 3.

Exit codes: 0 done; 1 a required service died or exited non-zero, or the log is
unreadable; 2 a bad launch file, a cell that fails the check, or an entry endpoint another
cell holds; 3 the run learned nothing (the rc never received a usable measurement).

Launch also watches every service's liveliness token while the cell runs and reports a
token that disappears (a stopped process, a cut link: the 1 s lease runs out) and its
return, with how long it was gone. ``--remote NAME`` names services of the launch file
that run on another host (``vision-rc service NAME`` there, docs/multi-host.md): launch
does not start or stop them, waits for their token like the others, and treats their
loss as a fault to report, not as a death.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import signal
import sys
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from vision_rc.apps.children import (
    RESTART_LIMIT,
    RESTART_WINDOW_S,
    Child,
    MemoryWatch,
    first_dead,
    salvage,
)
from vision_rc.apps.cli import describe
from vision_rc.apps.entry import AUTO_ENTRY, EntryLock, claim_entry, free_entry
from vision_rc.apps.progress import Liveliness, Monitor, follow, nothing_learned
from vision_rc.apps.report import preload, read_run, summary, write_report
from vision_rc.config.launch import (
    STOP_ORDER,
    LaunchFile,
    ServiceSpec,
    load_launch_file,
    with_cli_overrides,
)
from vision_rc.errors import ConfigError, DecodeError, VisionRCError
from vision_rc.wire import messages as msg
from vision_rc.wire.auth import SECRET_FILE_NAME, RunSecret
from vision_rc.wire.status import Mode
from vision_rc.wire.transport import ZenohTransport

__all__ = ["RESTART_LIMIT", "RESTART_WINDOW_S", "Child", "EntryLock", "claim_entry", "main"]

log = logging.getLogger("vision_rc.apps.launch")


#: the services that sign or check ``robot/setpoints`` with the run secret
SIGNED_SERVICES = ("sim", "rc")


def _service_argv(launch: LaunchFile, spec: ServiceSpec, out: Path,
                  overrides: list[str], mcap_name: str = "run.mcap") -> list[str]:
    argv = [sys.executable, "-m", "vision_rc.apps.cli", "service", spec.name, "--launch-file",
            str(launch.path), *overrides, *spec.args]
    if spec.name == "recorder":
        argv += ["--out", str(out / mcap_name)]
    if spec.name in SIGNED_SERVICES:  # the run secret (docs/robot-adapter.md, Authentication)
        argv += ["--secret-file", str(out / SECRET_FILE_NAME)]
    return argv


def _overrides(args: argparse.Namespace) -> list[str]:
    out: list[str] = []
    for flag, value in (("--seed", args.seed), ("--entry", args.entry), ("--T", args.T),
                        ("--n", args.n), ("--kp", args.kp), ("--degree", args.degree),
                        ("--mode", args.mode), ("--camera-rate", args.camera_rate_hz),
                        ("--via-window", args.via_window_ms), ("--cell", args.cell)):
        if value is not None:
            out += [flag, str(value)]
    if args.zenoh_config is not None:
        out += ["--zenoh-config", str(args.zenoh_config)]
    return out


def run(launch: LaunchFile, args: argparse.Namespace, out: Path, check: bool = False) -> int:
    """Start the set, follow the run, stop it, write the summary; ``check``: run the cell
    check while the service processes start, and start no service unless it passes."""
    cycles = args.cycles if args.cycles is not None else launch.cycles
    overrides = _overrides(args)
    remote = set(args.remote)
    RunSecret.new().write(out / SECRET_FILE_NAME)  # 0600; read by the rc and the sim
    children = [Child(spec, _service_argv(launch, spec, out, overrides),
                      out / "logs" / f"{spec.name}.log")
                for spec in launch.services if spec.name not in remote]
    stop = threading.Event()
    reason = {"why": "done"}

    def on_signal(signum: int, _frame: Any) -> None:
        reason["why"] = signal.Signals(signum).name
        stop.set()

    previous = {sig: signal.signal(sig, on_signal) for sig in (signal.SIGINT, signal.SIGTERM)}
    failed: Child | None = None
    startup_failed = False
    show = not args.quiet
    view: Any = None
    memory = MemoryWatch(children, out / "logs" / "memory.tsv")
    try:
        with ZenohTransport(launch.transport) as transport:
            monitor = Monitor(launch.cell_config.n, transport)
            if args.view is not None:  # before any service starts, so it misses nothing
                from vision_rc.apps.view import start_view

                view = start_view(launch.transport, args.view)
                print(f"vision-rc launch: live view on {view.url}", flush=True)
            # with a check to run, the processes import their modules meanwhile and
            # wait at their gate: no service starts before the check has passed
            for child in children:
                child.start(gated=check)
            if check:
                refused = _cell_check(launch)
                if refused is None and stop.is_set():
                    refused = f"stopped ({reason['why']}) during the cell check; nothing started"
                for child in children:
                    if refused is None:
                        child.release()
                    else:
                        child.abort()
                if refused is not None:
                    return _refuse(refused, children, out)
            names = {c.spec.name for c in children} | remote
            if show:
                away = f" ({', '.join(sorted(remote))} on another host)" if remote else ""
                print(f"vision-rc launch: {', '.join(sorted(names))}{away} on vrc/{launch.cell}/ "
                      f"({launch.cell_config.mode}, n = {launch.cell_config.n}, "
                      f"T = {launch.cell_config.T} s, {cycles} cycles) -> {out}", flush=True)
            failed, startup_failed = _wait_ready(launch, monitor, children, names, stop,
                                                 reason)
            if failed is None and not startup_failed and not stop.is_set():
                memory.start()
                if show:
                    print(f"memory at start (VmRSS): {memory.line(memory.first())}", flush=True)
                monitor.take_events()  # the start-up's tokens
                failed = follow(launch.cell_config.n, monitor, lambda: first_dead(children),
                                cycles, stop, show,
                                Liveliness({c.spec.name: c for c in children}, remote))
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        if memory.started:  # the report's imports while the services stop
            threading.Thread(target=preload, name="preload", daemon=True).start()
        last = memory.stop()
        if show and last:
            print(f"memory at the end (VmRSS): {memory.line(last)}; every sample in "
                  f"{memory.path}", flush=True)
        by_name = {c.spec.name: c for c in children}
        for name in STOP_ORDER:
            if name in by_name:
                by_name[name].stop()
        if view is not None:
            view.close()
    if startup_failed:
        return 1
    if failed is not None:
        what = (f"exited with code {failed.exit_code}" if failed.exit_code is not None
                else reason["why"])
        why = failed.extra.get("why")
        print(f"vision-rc launch: required service {failed.spec.name!r} {what}"
              f"{f' ({why})' if why else ''}; stopped the others. Last lines of "
              f"{failed.log_path}:\n{failed.tail()}", file=sys.stderr)
        if failed.spec.name == "recorder":
            salvage(failed)
        if memory.started:  # the cell ran: the summary of the cycles it completed
            _summary_after_failure(out, cycles, args, show)
        return 1
    return _finish(out, children, cycles, args, show, reason["why"])


def _summary_after_failure(out: Path, cycles: int, args: argparse.Namespace,
                           show: bool) -> None:
    """After a fatal death: ``summary.json`` and ``report.png`` of the complete cycles in
    the log (launch exits 1 all the same)."""
    if not (out / "run.mcap").is_file():
        return
    written = _write_outputs(out, cycles, args, show)
    if written != 1:
        done = json.loads((out / "summary.json").read_text())["cycles"]
        print(f"vision-rc launch: wrote the summary of the {len(done)} complete cycle(s) "
              f"before the failure to {out / 'summary.json'}", file=sys.stderr, flush=True)


def _refuse(refused: str, children: Sequence[Child], out: Path) -> int:
    """A failed cell check (or a stop during it): the gated processes are gone; their
    logs, which hold nothing of a service, and the run secret are removed; exit 2."""
    for child in children:
        child.stop()  # closes the log
        child.log_path.unlink(missing_ok=True)
    (out / SECRET_FILE_NAME).unlink(missing_ok=True)
    for folder in (out / "logs", out):
        with contextlib.suppress(OSError):  # only if empty: nothing else is touched
            folder.rmdir()
    print(f"vision-rc launch: {refused}", file=sys.stderr)
    return 2


def _wait_ready(launch: LaunchFile, monitor: Monitor, children: Sequence[Child],
                names: set[str], stop: threading.Event,
                reason: dict[str, str]) -> tuple[Child | None, bool]:
    """Wait for every service's liveliness token: ``(a child that died or is late,
    whether only services on another host are late)``."""
    deadline = time.monotonic() + launch.startup_timeout_s
    while not stop.is_set():
        failed = first_dead(children)
        if failed is not None:
            return failed, False
        missing = names - monitor.alive.alive()
        if not missing:
            break
        if time.monotonic() > deadline:
            late = sorted(missing)
            reason["why"] = f"{', '.join(late)} not ready after " \
                            f"{launch.startup_timeout_s:.0f} s"
            local = [c for c in children if c.spec.name in missing]
            if not local:  # only remote services are missing: nothing of ours died
                print(f"vision-rc launch: {reason['why']} (started on another host: "
                      "check it runs and can reach the entry endpoint)",
                      file=sys.stderr, flush=True)
                return None, True
            return local[0], False
        monitor.alive.wait_change(0.2)
    return None, False


def _finish(out: Path, children: Sequence[Child], cycles: int, args: argparse.Namespace,
            show: bool, why: str) -> int:
    """After a run that ended without a dead required service: exit codes, the recorder's
    parts joined, summary and report written."""
    codes = {c.spec.name: c.exit_code for c in children}
    bad = {name: code for name, code in codes.items() if code != 0}
    if show:
        print(f"stopped ({why}): exit codes {codes}", flush=True)
    code = 0 if not bad else 1
    if bad:
        for child in children:
            if child.spec.name in bad:
                print(f"vision-rc launch: {child.spec.name} exited with {child.exit_code}"
                      f"{' (killed after the grace period)' if child.killed else ''}; last "
                      f"lines of {child.log_path}:\n{child.tail()}", file=sys.stderr)
    written = _write_outputs(out, cycles, args, show)
    if written == NOTHING_LEARNED:
        return code or written  # a dead service's 1 says more
    return written or code


#: launch's exit code when the run learned nothing
NOTHING_LEARNED = 3


def _write_outputs(out: Path, cycles: int, args: argparse.Namespace, show: bool) -> int:
    mcap = out / "run.mcap"
    try:
        run_log = read_run(mcap)
    except DecodeError as exc:
        print(f"vision-rc launch: {exc}", file=sys.stderr)
        return 1
    result = summary(run_log, cycles)
    (out / "summary.json").write_text(json.dumps(result, indent=1) + "\n")
    if args.summary is not None:
        args.summary.parent.mkdir(parents=True, exist_ok=True)
        args.summary.write_text(json.dumps(result, indent=1) + "\n")
    write_report(run_log, out / "report.png", cycles)
    speed = run_log.speed()
    if show and speed is not None:
        print(f"{speed[0]:.1f} s of cell time in {speed[1]:.1f} s of wall time "
              f"({speed[0] / speed[1]:.2f}x real time)", flush=True)
    if show:
        logs = ", ".join(str(seg) for seg in run_log.segments) or str(mcap)
        print(f"wrote {logs}, {out / 'summary.json'}, {out / 'report.png'}", flush=True)
    missing = [name for name in msg.TOPICS if run_log.topics.get(name, 0) == 0]
    if missing and show:
        print(f"note: no messages on {', '.join(missing)}", flush=True)
    scored = run_log.scorer.complete_cycles()[:cycles]
    why = nothing_learned(run_log.scorer, scored)
    if why is not None:
        print(f"vision-rc launch: {why} (exit {NOTHING_LEARNED})", file=sys.stderr, flush=True)
        return NOTHING_LEARNED
    return 0


def _cell_check(launch: LaunchFile) -> str | None:
    """Why the cell must not start (``vision-rc cell check``'s messages), or None."""
    from vision_rc.apps.preflight import check_before_start

    try:
        result = check_before_start(launch)
    except VisionRCError as exc:
        return str(exc)
    if result.usable:
        return None
    return (f"the cell check failed; nothing started (see `vision-rc cell check "
            f"{launch.path}`, or --no-check):\n{result.text(failures_only=True)}")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="vision-rc launch", description=describe(__doc__),
        epilog="exit codes: 0 done; 1 a required service died or exited non-zero (or the "
               "log is unreadable); 2 a bad launch file, or the cell check failed (nothing "
               "started); 3 the run learned nothing (the tracker accepted no via-point frame)")
    parser.add_argument("launch_file", type=Path, nargs="?", default=Path("services/cell.toml"),
                        help="the launch file (default services/cell.toml)")
    parser.add_argument("--cycles", type=int, help="stop after K complete cycles "
                        "(default: the file's [scenario] cycles)")
    parser.add_argument("--out", type=Path, help="run folder (default runs/<timestamp>)")
    parser.add_argument("--summary", type=Path, help="also write summary.json here")
    parser.add_argument("--paper", action="store_true",
                        help="every parameter of the paper's Scenario B (T = 1 s)")
    parser.add_argument("--seed", type=int, help="random seed, overrides the cell file")
    parser.add_argument("--entry", help="entry endpoint, e.g. tcp/127.0.0.1:7447, or 'auto' "
                        "(a free loopback port); one cell per endpoint on a machine")
    parser.add_argument("--zenoh-config", type=Path,
                        help="zenoh config file (several hosts); replaces the loopback defaults")
    parser.add_argument("--cell", help="cell name (zenoh prefix vrc/<cell>/), overrides the file")
    parser.add_argument("--n", type=int, help="via-points per cycle, overrides the cell file")
    parser.add_argument("--T", type=float, help="knot span (s), overrides the cell file")
    parser.add_argument("--kp", type=float, help="learning gain, Kp = kp * I6")
    parser.add_argument("--degree", type=int, help="spline degree (3 or 5)")
    parser.add_argument("--mode", choices=tuple(Mode),
                        help="how the run keeps time (lockstep: deterministic; realtime: the "
                             "wall clock), overrides the cell file")
    parser.add_argument("--camera-rate", type=float, dest="camera_rate_hz",
                        help="free-running camera rate (Hz, 0 = via-point frames only)")
    parser.add_argument("--via-window", type=float, dest="via_window_ms", metavar="MS",
                        help="fuse every frame within MS of a via-point instant into its "
                             "measurement ([tracker] via_window_ms; the sim renders them at "
                             "30 Hz)")
    parser.add_argument("--remote", nargs="+", default=[], metavar="SERVICE",
                        choices=("sim", "tracker", "rc"),
                        help="services of the launch file that run on another host: not "
                             "started here, but waited for and watched (docs/multi-host.md)")
    parser.add_argument("--quiet", action="store_true", help="no progress bar or table")
    parser.add_argument("--view", type=int, nargs="?", const=8765, default=None, metavar="PORT",
                        help="also serve the cell live to Foxglove on ws://127.0.0.1:PORT "
                             "(default 8765; see vision-rc view)")
    parser.add_argument("--no-check", action="store_true",
                        help="start without running `vision-rc cell check` on the cell first")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(list(argv) if argv is not None else None)
    logging.basicConfig(level=logging.WARNING, stream=sys.stderr)
    if args.paper:
        args.T = 1.0 if args.T is None else args.T
        args.n = 60 if args.n is None else args.n
        args.kp = 1.0 if args.kp is None else args.kp
    if args.cycles is not None and args.cycles < 1:
        print("vision-rc launch: --cycles must be >= 1", file=sys.stderr)
        return 2
    if args.entry == AUTO_ENTRY:
        args.entry = free_entry()
        print(f"vision-rc launch: --entry auto: the cell's entry endpoint is {args.entry}",
              flush=True)
    try:
        launch = with_cli_overrides(load_launch_file(args.launch_file), args)
    except ConfigError as exc:
        print(f"vision-rc launch: {exc}", file=sys.stderr)
        return 2
    out = (args.out or Path("runs") / time.strftime("%Y%m%d-%H%M%S")).resolve()
    entry = claim_entry(launch, out)
    if isinstance(entry, str):
        print(f"vision-rc launch: {entry}", file=sys.stderr)
        return 2
    try:
        out.mkdir(parents=True, exist_ok=True)
        return run(launch, args, out, check=not args.no_check)
    finally:
        entry.release()


if __name__ == "__main__":
    raise SystemExit(main())
