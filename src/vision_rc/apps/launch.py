"""``vision-rc launch services/cell.toml [--cycles K] [--out DIR] [--summary PATH]``.

Starts the process set of a launch file (each service a child process with its own log
in ``DIR/logs/``), waits for every service's liveliness token (declared only once the
service is ready), shows a progress bar and one table row per cycle (measured and true
via-point errors), and after K cycles -- or on SIGINT/SIGTERM -- stops the services in
order (rc, tracker, sim, recorder last) with SIGINT, then writes ``DIR/summary.json``
and ``DIR/report.png`` from the log and exits 0.

If a required service dies, the rest are stopped and launch exits 1, naming it and
printing its last log lines; a service marked ``restartable = true`` in the launch file is
restarted instead (at most 3 times, each with a new log; a restarted recorder writes
``run.restart<k>.mcap`` so the crashed log is kept). A dead recorder's log is salvaged
into ``DIR/run.recovered.mcap`` (:func:`vision_rc.apps.logtools.recover`) and launch says how
much of it is whole. The launcher's own zenoh session joins the cell like any other peer
(it is started first, so it normally holds the entry endpoint).

Before it starts anything, launch runs ``vision-rc cell check`` on the launch file's cell
(:func:`vision_rc.apps.preflight.check_before_start`: every file, then every via-point's
reach, margins, speeds and view) and refuses to start (exit 2) with the same messages
when a via-point is not usable; ``--no-check`` skips it. While the cell runs, a cycle in
which the tracker accepted fewer than half of the via-point frames gets a warning line
after its table row, with the refusal counts per reason and what to check; a run in
which no via-point error was accepted at all ends with that message and exit 3.

Exit codes: 0 done; 1 a required service died or exited non-zero, or the log is
unreadable; 2 a bad launch file or a cell that fails the check; 3 the run learned
nothing (the rc never received a usable measurement).

Launch also watches every service's liveliness token while the cell runs and reports a
token that disappears (a stopped process, a cut link: the 1 s lease runs out) and its
return, with how long it was gone. ``--remote NAME`` names services of the launch file
that run on another host (``vision-rc service NAME`` there, docs/multi-host.md): launch
does not start or stop them, waits for their token like the others, and treats their
loss as a fault to report, not as a death.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

from vision_rc.apps.progress import Liveliness, Monitor, follow, nothing_learned
from vision_rc.apps.report import read_run, summary, write_report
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

__all__ = ["Child", "main"]

log = logging.getLogger("vision_rc.apps.launch")

#: seconds a service gets to exit after SIGINT before it is killed
STOP_GRACE_S = 30.0


@dataclass
class Child:
    """One service process."""

    spec: ServiceSpec
    argv: list[str]
    log_path: Path
    proc: subprocess.Popen[bytes] | None = None
    log_file: IO[bytes] | None = None
    exit_code: int | None = None
    killed: bool = False
    extra: dict[str, Any] = field(default_factory=dict)

    def start(self) -> None:
        self.log_path.parent.mkdir(parents=True, exist_ok=True)
        self.log_file = open(self.log_path, "wb")  # noqa: SIM115 -- closed in stop()
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        # own session: a Ctrl-C in the terminal reaches launch only, which stops in order
        self.proc = subprocess.Popen(self.argv, stdout=self.log_file, stderr=subprocess.STDOUT,
                                     stdin=subprocess.DEVNULL, env=env, start_new_session=True)

    def poll(self) -> int | None:
        if self.proc is None:
            return None
        code = self.proc.poll()
        if code is not None:
            self.exit_code = code
        return code

    def stop(self, grace_s: float = STOP_GRACE_S) -> int | None:
        if self.proc is None:
            return None
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(grace_s)
            except subprocess.TimeoutExpired:
                self.killed = True
                self.proc.kill()
                self.proc.wait()
        self.exit_code = self.proc.returncode
        if self.log_file is not None:
            self.log_file.close()
            self.log_file = None
        return self.exit_code

    def tail(self, lines: int = 15) -> str:
        try:
            text = self.log_path.read_text(errors="replace")
        except OSError:
            return "(no log)"
        return "\n".join(text.rstrip().splitlines()[-lines:])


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
                        ("--cell", args.cell)):
        if value is not None:
            out += [flag, str(value)]
    if args.zenoh_config is not None:
        out += ["--zenoh-config", str(args.zenoh_config)]
    return out


def run(launch: LaunchFile, args: argparse.Namespace, out: Path) -> int:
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
    try:
        with ZenohTransport(launch.transport) as transport:
            monitor = Monitor(launch.cell_config.n, transport)
            if args.view is not None:  # before any service starts, so it misses nothing
                from vision_rc.apps.view import start_view

                view = start_view(launch.transport, args.view)
                print(f"vision-rc launch: live view on {view.url}", flush=True)
            for child in children:
                child.start()
            names = {c.spec.name for c in children} | remote
            if show:
                away = f" ({', '.join(sorted(remote))} on another host)" if remote else ""
                print(f"vision-rc launch: {', '.join(sorted(names))}{away} on vrc/{launch.cell}/ "
                      f"({launch.cell_config.mode}, n = {launch.cell_config.n}, "
                      f"T = {launch.cell_config.T} s, {cycles} cycles) -> {out}", flush=True)
            failed, startup_failed = _wait_ready(launch, monitor, children, names, stop,
                                                 reason)
            if failed is None and not startup_failed and not stop.is_set():
                monitor.take_events()  # the start-up's tokens
                failed = follow(launch.cell_config.n, monitor, lambda: _dead(children),
                                cycles, stop, show,
                                Liveliness({c.spec.name: c for c in children}, remote))
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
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
        print(f"vision-rc launch: required service {failed.spec.name!r} {what}; stopped the "
              f"others. Last lines of {failed.log_path}:\n{failed.tail()}", file=sys.stderr)
        if failed.spec.name == "recorder":
            _salvage(failed)
        return 1
    return _finish(out, children, cycles, args, show, reason["why"])


def _wait_ready(launch: LaunchFile, monitor: Monitor, children: Sequence[Child],
                names: set[str], stop: threading.Event,
                reason: dict[str, str]) -> tuple[Child | None, bool]:
    """Wait for every service's liveliness token: ``(a child that died or is late,
    whether only services on another host are late)``."""
    deadline = time.monotonic() + launch.startup_timeout_s
    while not stop.is_set():
        failed = _dead(children)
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
    recorder = next((c for c in children if c.spec.name == "recorder"), None)
    if recorder is not None and recorder.extra.get("restarts", 0):
        code = _join_parts(out, recorder) or code
    written = _write_outputs(out, cycles, args, show)
    if written == NOTHING_LEARNED:
        return code or written  # a dead service's 1 says more
    return written or code


#: launch's exit code when the run learned nothing
NOTHING_LEARNED = 3


def _join_parts(out: Path, recorder: Child) -> int:
    """A restarted recorder left the run in parts: the salvage of each crashed file and
    the last, finished one. Join them into ``run.mcap`` (the first crashed file is kept as
    ``run.crashed.mcap``) so the summary and report cover the whole run."""
    from vision_rc.apps.logtools import merge

    restarts = recorder.extra["restarts"]
    first = out / "run.mcap"
    parts = [first.with_name("run.recovered.mcap")]
    parts += [out / f"run.restart{k}.recovered.mcap" for k in range(1, restarts)]
    parts.append(out / f"run.restart{restarts}.mcap")
    missing = [p.name for p in parts if not p.is_file()]
    if missing:
        print(f"vision-rc launch: cannot join the recorder's parts: {', '.join(missing)} "
              "missing", file=sys.stderr)
        return 1
    first.replace(first.with_name("run.crashed.mcap"))
    try:
        count = merge(parts, first)
    except DecodeError as exc:
        print(f"vision-rc launch: cannot join the recorder's parts: {exc}", file=sys.stderr)
        return 1
    print(f"vision-rc launch: the recorder was restarted {restarts} time(s): joined "
          f"{', '.join(p.name for p in parts)} ({count} messages) into {first}",
          file=sys.stderr, flush=True)
    return 0


#: a restartable service is restarted at most this many times
MAX_RESTARTS = 3


def _mcap_out(child: Child) -> Path | None:
    """The MCAP file a recorder child writes (its ``--out``)."""
    if "--out" not in child.argv:
        return None
    return Path(child.argv[child.argv.index("--out") + 1])


def _salvage(child: Child) -> None:
    """Recover what is whole of a dead recorder's log next to it, and say how much."""
    from vision_rc.apps.logtools import recover

    src = _mcap_out(child)
    if src is None or not src.is_file():
        return
    dst = src.with_name(src.stem + ".recovered.mcap")
    stats = recover(src, dst)
    print(f"vision-rc launch: salvaged {stats.messages} messages ({stats.chunks} whole "
          f"chunks, {stats.bad_chunks} damaged) of the recorder's unfinished {src} into "
          f"{dst}", file=sys.stderr, flush=True)


def _dead(children: Sequence[Child]) -> Child | None:
    """A required service that died (a restartable one is restarted instead)."""
    for child in children:
        if child.poll() is None:
            continue
        restarts = child.extra.get("restarts", 0)
        if child.spec.restartable and restarts < MAX_RESTARTS:
            print(f"vision-rc launch: {child.spec.name} exited with {child.exit_code}; "
                  f"restarting it ({restarts + 1}/{MAX_RESTARTS})", file=sys.stderr, flush=True)
            if child.log_file is not None:
                child.log_file.close()
            child.log_path = child.log_path.with_name(
                f"{child.spec.name}.restart{restarts + 1}.log")
            child.extra["restarts"] = restarts + 1
            mcap = _mcap_out(child)
            if mcap is not None:  # a restarted recorder must not overwrite the crashed log
                _salvage(child)
                child.argv[child.argv.index("--out") + 1] = str(
                    mcap.with_name(f"run.restart{restarts + 1}.mcap"))
            child.start()
            continue
        if child.spec.required:
            print(f"vision-rc launch: {child.spec.name} exited with {child.exit_code}; "
                  "stopping the set", file=sys.stderr, flush=True)
            return child
    return None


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
        print(f"wrote {mcap}, {out / 'summary.json'}, {out / 'report.png'}", flush=True)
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
        prog="vision-rc launch", description=__doc__.splitlines()[0],
        epilog="exit codes: 0 done; 1 a required service died or exited non-zero (or the "
               "log is unreadable); 2 a bad launch file, or the cell check failed (nothing "
               "started); 3 the run learned nothing (the tracker accepted no via-point frame)")
    parser.add_argument("launch_file", type=Path, nargs="?", default=Path("services/cell.toml"))
    parser.add_argument("--cycles", type=int, help="stop after K complete cycles "
                        "(default: the file's [scenario] cycles)")
    parser.add_argument("--out", type=Path, help="run folder (default runs/<timestamp>)")
    parser.add_argument("--summary", type=Path, help="also write summary.json here")
    parser.add_argument("--paper", action="store_true",
                        help="every parameter of the paper's Scenario B (T = 1 s)")
    parser.add_argument("--seed", type=int)
    parser.add_argument("--entry", help="entry endpoint, e.g. tcp/127.0.0.1:7447")
    parser.add_argument("--zenoh-config", type=Path)
    parser.add_argument("--cell")
    parser.add_argument("--n", type=int)
    parser.add_argument("--T", type=float)
    parser.add_argument("--kp", type=float)
    parser.add_argument("--degree", type=int)
    parser.add_argument("--mode", choices=tuple(Mode))
    parser.add_argument("--camera-rate", type=float, dest="camera_rate_hz")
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
    try:
        launch = with_cli_overrides(load_launch_file(args.launch_file), args)
    except ConfigError as exc:
        print(f"vision-rc launch: {exc}", file=sys.stderr)
        return 2
    if not args.no_check:
        refused = _cell_check(launch)
        if refused is not None:
            print(f"vision-rc launch: {refused}", file=sys.stderr)
            return 2
    out = args.out or Path("runs") / time.strftime("%Y%m%d-%H%M%S")
    out.mkdir(parents=True, exist_ok=True)
    return run(launch, args, out.resolve())


if __name__ == "__main__":
    raise SystemExit(main())
