"""Process faults injected into a running cell (issue 7), and damaged run logs.

Each scenario launches the short cell of ``tests/data/record.toml`` (12 via-points,
T = 0.1 s, lockstep, frames at the via-points only) as real processes, injects a fault
with a signal once the cell is learning, and checks what the issue asks:

- tracker SIGSTOP then SIGCONT, and SIGKILL of the tracker (restarted by default): the
  rc notices within 1.5 s (liveliness, lease 1 s), freezes learning while the sim keeps
  moving on the current control points, and resumes; launch reports the loss, the
  return and the restart;
- sim SIGSTOP, SIGCONT, then SIGKILL: launch and the rc report it, the rc stops
  streaming (never more than a cycle ahead of where the sim stopped: nothing runs away),
  the cell resumes after SIGCONT, a dead sim stops the set and the summary of the
  complete cycles is still written; the same for a killed rc;
- recorder SIGKILL: restarted by default, it continues in ``run-1.mcap`` and ``report``
  reads both segments; one that may not restart is named and its log salvaged; at most
  about a second of messages is lost (measured against the wall-clock log times);
- a service that keeps crashing (more than 3 times in 60 s) stops the set, saying so;
- a truncated and a corrupt MCAP: :func:`vision_rc.apps.logtools.check_log` and ``vision-rc
  report`` say which file and what is wrong, ``vision-rc log recover`` keeps what is whole.

Detection latencies are printed (``-s``) and recorded in benchmarks/RESULTS.md.
Every scenario uses a free entry port of its own, never 7447. The waits are on the cell's
progress (a new line from launch, a service log or the MCAP growing; ``procs.Progress``),
failing only after ``STALL_S`` without any: a loaded machine makes them slower, not red.
"""

from __future__ import annotations

import contextlib
import datetime as dt
import itertools
import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path

import numpy as np
import pytest

from vision_rc.apps.entry import free_entry
from vision_rc.apps.logtools import check_log, recover
from vision_rc.apps.report import read_run
from vision_rc.errors import DecodeError
from vision_rc.wire import messages as m

#: the cell scenarios wait on progress (STALL_S); this only catches a test that hangs
pytestmark = [pytest.mark.faults, pytest.mark.timeout(3600)]

ROOT = Path(__file__).resolve().parents[2]
DATA = ROOT / "tests" / "data"
sys.path.insert(0, str(ROOT / "tests" / "integration"))
from procs import STALL_S, Progress  # noqa: E402 -- the shared process-test helpers

#: the issue's bound on noticing a lost service (lease 1 s plus the rc's 0.2 s poll)
DETECT_S = 1.5
#: the issue's bound on what a killed recorder may lose
LOSS_S = 1.0


def short_launch_file(directory: Path, *, restartable: Sequence[str] = (),
                      fatal: Sequence[str] = ()) -> Path:
    """``tests/data/record.toml`` with the four services (absolute calib path, and a lead-in
    long enough for any home the calib files may name); ``restartable`` / ``fatal`` set
    ``restartable = true`` / ``false`` on those services (else the default)."""
    from vision_rc.config.launch import load_launch_file

    def spec(name: str) -> dict:
        if name in restartable:
            return {"name": name, "restartable": True}
        return {"name": name, "restartable": False} if name in fatal else {"name": name}

    services = [spec(name) for name in ("recorder", "sim", "tracker", "rc")]
    return load_launch_file(DATA / "record.toml", {"scenario.lead_in_s": 3.0,
                                                   "service": services}).write(
        directory / "cell.toml")


def log_times(path: Path, text: str) -> list[float]:
    """Wall-clock times (s since the epoch) of the service log lines containing ``text``."""
    out = []
    for line in path.read_text(errors="replace").splitlines():
        if text in line:
            stamp = dt.datetime.strptime(line[:23], "%Y-%m-%d %H:%M:%S,%f")
            out.append(stamp.timestamp())  # local time, as the logging module wrote it
    return out


def wait_for_log(path: Path, text: str, after: float, timeout: float) -> float:
    """Time of the first line of a service log with ``text`` logged at or after ``after``
    (the log's stamps are whole milliseconds), waiting while the run folder the log is in
    shows progress; fails after ``timeout`` without any."""
    progress = Progress(path.parent.parent)
    while progress.stalled_for() < timeout:
        if path.is_file():
            times = [t for t in log_times(path, text) if t >= after - 1e-3]
            if times:
                return times[0]
        time.sleep(0.05)
    raise AssertionError(f"{path.name}: no line with {text!r} after {after:.3f}, and no "
                         f"progress for {timeout:.0f} s:\n"
                         f"{path.read_text(errors='replace')[-3000:]}")


class LaunchRun:
    """``vision-rc launch`` as a child process, its output lines stamped as they arrive."""

    def __init__(self, args: Sequence[str], prefix: Sequence[str] = ()) -> None:
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        self.out = Path(args[list(args).index("--out") + 1]) if "--out" in args else None
        self.proc = subprocess.Popen(
            [*prefix, sys.executable, "-m", "vision_rc.apps.cli", "launch", *args], cwd=ROOT,
            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        self.lines: list[tuple[float, str]] = []
        self._cond = threading.Condition()
        self._readers = [threading.Thread(target=self._read, args=(pipe,), daemon=True)
                         for pipe in (self.proc.stdout, self.proc.stderr)]
        for t in self._readers:
            t.start()

    def _read(self, pipe) -> None:
        for line in pipe:  # text mode: tqdm's carriage returns split lines too
            with self._cond:
                self.lines.append((time.time(), line.rstrip("\n")))
                self._cond.notify_all()

    def progress(self) -> Progress:
        """The cell's progress: launch's lines (the progress bar moves with every
        via-point) and the files of its run folder."""
        return Progress(*([self.out] if self.out else []), extra=lambda: len(self.lines))

    def wait(self, match: Callable[[str], bool], timeout: float, after: float = 0.0) -> float:
        """Arrival time of the first line after ``after`` that ``match`` accepts; fails
        when the cell shows no progress for ``timeout`` (or launch is gone)."""
        progress = self.progress()
        while True:
            with self._cond:
                for at, line in self.lines:
                    if at >= after and match(line):
                        return at
                if self.proc.poll() is not None and not any(t.is_alive()
                                                            for t in self._readers):
                    raise AssertionError(f"launch ended without such a line:\n{self.text()}")
                self._cond.wait(0.1)
            if progress.stalled_for() > timeout:
                raise AssertionError(f"no such line and no progress for {timeout:.0f} s:\n"
                                     f"{self.text()}")

    def wait_text(self, text: str, timeout: float, after: float = 0.0) -> float:
        return self.wait(lambda line: text in line, timeout, after)

    def wait_cycle(self, cycle: int, timeout: float) -> float:
        """When the table row of ``cycle`` was printed (that cycle is complete)."""
        return self.wait(lambda line: line.split()[:1] == [str(cycle)], timeout)

    def text(self) -> str:
        with self._cond:
            return "\n".join(line for _, line in self.lines if "via-points:" not in line)

    def pid(self, service: str) -> int:
        """The process id of the running ``service`` child (from /proc)."""
        marker = f"service\0{service}\0".encode()
        for pid in _descendants(self.proc.pid):
            try:
                if marker in Path(f"/proc/{pid}/cmdline").read_bytes():
                    return pid
            except OSError:
                continue
        raise AssertionError(f"no {service} process under launch {self.proc.pid}")

    def finish(self, timeout: float = STALL_S) -> int:
        """Launch's exit code, however long the run takes; fails only when the cell shows
        no progress for ``timeout``."""
        progress = self.progress()
        while True:
            try:
                code = self.proc.wait(1.0)
                break
            except subprocess.TimeoutExpired:
                if progress.stalled_for() > timeout:
                    raise AssertionError(f"launch made no progress for {timeout:.0f} s:\n"
                                         f"{self.text()}") from None
        for t in self._readers:
            t.join(10)
        return code

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(60)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        for t in self._readers:
            t.join(10)
        for pipe in (self.proc.stdout, self.proc.stderr):
            if pipe is not None:
                pipe.close()


def _descendants(pid: int) -> list[int]:
    out: list[int] = []
    todo = [pid]
    while todo:
        p = todo.pop()
        try:
            tasks = list(Path(f"/proc/{p}/task").iterdir())
        except OSError:
            continue
        for task in tasks:
            try:
                kids = [int(t) for t in (task / "children").read_text().split()]
            except OSError:
                continue
            out += kids
            todo += kids
    return out


class SimKnots:
    """The sim's knot as ``sim/status`` reports it live, from a peer of the test's own."""

    def __init__(self, entry: str) -> None:
        from vision_rc.wire.transport import TransportConfig, ZenohTransport

        self.knot = -1
        self.underrun = threading.Event()  #: set when a status says ``underrun``
        self._transport = ZenohTransport(TransportConfig(entry=entry))
        self._transport.__enter__()
        self._sub = self._transport.subscribe(m.SIM_STATUS)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()

    def _read(self) -> None:
        while not self._stop.is_set():
            payload = self._sub.recv(timeout=0.2)
            if payload is not None:
                status = m.SimStatus.decode(payload)
                self.knot = max(self.knot, status.knot)
                if status.health == "underrun":
                    self.underrun.set()

    def wait_advance(self, knots: int, stall_s: float = STALL_S) -> None:
        """Wait until the sim is ``knots`` further than now, however slowly it goes;
        fails after ``stall_s`` without a new knot."""
        start = last = self.knot
        since = time.monotonic()
        while self.knot < start + knots or start < 0:
            if self.knot != last:
                last, since = self.knot, time.monotonic()
                start = self.knot if start < 0 else start
            if time.monotonic() - since > stall_s:
                raise AssertionError(f"the sim stayed at knot {self.knot} for {stall_s:.0f} s")
            time.sleep(0.05)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(5)
        self._transport.__exit__(None, None, None)


@pytest.fixture
def launched() -> Iterator[list[LaunchRun]]:
    runs: list = []  # LaunchRun (and SimKnots: anything with close())
    yield runs
    for run in reversed(runs):
        if not isinstance(run, LaunchRun):
            run.close()
            continue
        for pid in _descendants(run.proc.pid):  # a service left SIGSTOPped by a failure
            with contextlib.suppress(OSError):
                os.kill(pid, signal.SIGCONT)
        run.close()


def messages(path: Path, *names: str) -> dict[str, list[tuple[int, object]]]:
    """(log time ns, decoded message) of the named channels of a finished MCAP."""
    from mcap.reader import make_reader

    out: dict[str, list[tuple[int, object]]] = {name: [] for name in names}
    with open(path, "rb") as f:
        for _schema, channel, message in make_reader(f).iter_messages(log_time_order=True):
            name = channel.topic.lstrip("/")
            if name in out:
                out[name].append((message.log_time, m.decode(name, message.data)))
    return out


def report_latency(what: str, seconds: float) -> None:
    print(f"\n[faults] {what}: {seconds * 1e3:.0f} ms")


# --------------------------------------------------------------------------- tracker


@pytest.mark.long  # 24 cycles
def test_tracker_stopped_then_killed_learning_freezes_and_resumes(tmp_path, launched):
    out = tmp_path / "run"
    entry = free_entry()
    run = LaunchRun([str(short_launch_file(tmp_path)), "--cycles",
                     "24", "--entry", entry, "--out", str(out)])
    launched.append(run)
    rc_log = out / "logs" / "rc.log"
    run.wait_cycle(1, STALL_S)  # the cell is learning
    knots = SimKnots(entry)
    launched.append(knots)

    # SIGSTOP: the process lives, its zenoh session goes silent; the 1 s lease runs out
    t_stop = time.time()
    os.kill(run.pid("tracker"), signal.SIGSTOP)
    t_launch = run.wait_text("vision-rc launch: tracker lost (liveliness token gone; its "
                             "process is still running", 30, after=t_stop)
    t_rc = wait_for_log(rc_log, "tracker lost: learning frozen", t_stop, 30)
    k_frozen = knots.knot
    knots.wait_advance(12 + 1)  # the robot keeps going meanwhile: a whole cycle of knots
    k_cont = knots.knot
    t_cont = time.time()
    os.kill(run.pid("tracker"), signal.SIGCONT)
    t_back = run.wait_text("vision-rc launch: tracker back after", 30, after=t_cont)
    t_rc_back = wait_for_log(rc_log, "tracker back: learning resumes", t_cont, 60)
    report_latency("tracker SIGSTOP -> rc freezes learning", t_rc - t_stop)
    report_latency("tracker SIGSTOP -> launch reports it", t_launch - t_stop)
    report_latency("tracker SIGCONT -> launch sees it back", t_back - t_cont)
    report_latency("tracker SIGCONT -> rc resumes learning", t_rc_back - t_cont)

    time.sleep(1.0)  # measuring again before the next fault

    # SIGKILL of the tracker (restartable by default): launch restarts it, the rc freezes
    # until it is back
    t_kill = time.time()
    flaps = sum(1 for at, line in run.lines if t_cont < at < t_kill and "tracker lost" in line)
    print(f"\n[faults] tracker lost again after SIGCONT (token flapping): {flaps} time(s)")
    os.kill(run.pid("tracker"), signal.SIGKILL)
    t_rc_kill = wait_for_log(rc_log, "tracker lost: learning frozen", t_kill, 30)
    t_restart = run.wait_text("tracker exited with -9; restarting it (1/3)", 30, after=t_kill)
    t_rc_back2 = wait_for_log(rc_log, "tracker back: learning resumes", t_restart, 120)
    report_latency("tracker SIGKILL -> rc freezes learning", t_rc_kill - t_kill)
    report_latency("tracker SIGKILL -> launch restarts it", t_restart - t_kill)
    report_latency("tracker SIGKILL -> rc learns again (restart included)",
                   t_rc_back2 - t_kill)

    code = run.finish()
    assert code == 0, run.text()
    assert "exit codes {'recorder': 0, 'sim': 0, 'tracker': 0, 'rc': 0}" in run.text()
    assert 0 < t_rc - t_stop < DETECT_S
    assert 0 < t_launch - t_stop < DETECT_S
    assert 0 < t_rc_kill - t_kill < DETECT_S
    assert t_rc_back > t_cont

    # while learning is frozen the sim keeps moving, on setpoints it accepted, no underrun
    log = messages(out / "run.mcap", m.RC_STATUS, m.SIM_STATUS)
    frozen = [t / 1e9 for t, s in log[m.RC_STATUS] if not s.learning]
    assert any(t_rc <= t <= t_rc_back for t in frozen), "no rc/status with learning = False"
    # a whole cycle of motion while the tracker was stopped, as the sim reported it live
    # (the log's receipt times can lag the sim on a loaded machine)
    assert k_frozen >= 0 and k_cont - k_frozen >= 12
    bad = [(s.knot, s.health, dict(s.refused)) for _, s in log[m.SIM_STATUS]
           if s.health != "ok" or s.refused]
    assert not bad, bad[:5]

    import json

    cycles = json.loads((out / "summary.json").read_text())["cycles"]
    assert len(cycles) == 24
    assert sum(c["missing"] for c in cycles) > 0  # frames nobody measured are left out
    assert cycles[-1]["missing"] == 0  # and the tracker is measuring again
    used_after = [int(x) for x in re.findall(
        r"cycle \d+: (\d+) errors used", rc_log.read_text().split(
            "tracker back: learning resumes")[-1])]
    assert used_after and max(used_after) > 0  # errors are observed again after the restart


# --------------------------------------------------------------------------- sim


#: how long a resumed sim may take to complete a cycle before the test calls it stuck (a
#: hang guard: the wait ends at the first complete cycle; a cycle of the short cell is 1.2 s
#: of sim time)
RESUME_GUARD_S = 180.0


@pytest.fixture(scope="module")
def sim_stopped(tmp_path_factory) -> Iterator[dict]:
    """A cell whose sim is SIGSTOPped for 4 s, SIGCONTed, then SIGKILLed."""
    tmp = tmp_path_factory.mktemp("sim")
    out = tmp / "run"
    entry = free_entry()
    run = LaunchRun([str(short_launch_file(tmp)), "--cycles", "60", "--entry",
                     entry, "--out", str(out)])
    try:
        run.wait_cycle(0, STALL_S)
        t_stop = time.time()
        os.kill(run.pid("sim"), signal.SIGSTOP)
        t_launch = run.wait_text("vision-rc launch: sim lost (liveliness token gone; its "
                                 "process is still running", 30, after=t_stop)
        time.sleep(4.0)
        t_cont = time.time()
        os.kill(run.pid("sim"), signal.SIGCONT)
        t_back = run.wait_text("vision-rc launch: sim back after", 30, after=t_cont)
        rows_before = sum(1 for _, ln in run.lines if re.match(r"^\s*\d+\s+[\d-]", ln))
        # until the cell completes a cycle again, as soon as it does; RESUME_GUARD_S only
        # guards against a cell that never picks up (launch's own files keep growing then,
        # so no-progress cannot tell)
        deadline = time.monotonic() + RESUME_GUARD_S
        rows_after = rows_before
        while rows_after <= rows_before and time.monotonic() < deadline:
            time.sleep(0.2)
            rows_after = sum(1 for _, ln in run.lines if re.match(r"^\s*\d+\s+[\d-]", ln))
        t_kill = time.time()
        os.kill(run.pid("sim"), signal.SIGKILL)
        t_dead = run.wait_text("vision-rc launch: sim exited with -9; stopping the set", 60,
                               after=t_kill)
        code = run.finish()
    finally:
        for pid in _descendants(run.proc.pid):
            with contextlib.suppress(OSError):
                os.kill(pid, signal.SIGCONT)
        run.close()
    report_latency("sim SIGSTOP -> launch reports it", t_launch - t_stop)
    report_latency("sim SIGCONT -> launch sees it back", t_back - t_cont)
    report_latency("sim SIGKILL -> launch names it and stops the set", t_dead - t_kill)
    yield {"run": run, "out": out, "code": code, "t_stop": t_stop, "t_launch": t_launch,
           "t_cont": t_cont, "t_kill": t_kill, "resumed": rows_after > rows_before}


def test_a_stopped_sim_is_reported_and_the_rc_does_not_run_away(sim_stopped):
    s = sim_stopped
    assert 0 < s["t_launch"] - s["t_stop"] < DETECT_S
    log = messages(s["out"] / "run.mcap", m.ROBOT_SETPOINTS, m.SIM_STATUS)
    sim_knot = max(st.knot for t, st in log[m.SIM_STATUS] if t / 1e9 < s["t_stop"])
    ahead = max(ch.knot for t, ch in log[m.ROBOT_SETPOINTS] if t / 1e9 < s["t_cont"])
    n = 12
    # lockstep keeps the rc at most a cycle (n knots) ahead of the sim's last status
    assert ahead <= sim_knot + n + 1, (ahead, sim_knot)


def test_a_killed_sim_stops_the_set_and_the_log_is_finished(sim_stopped):
    s = sim_stopped
    assert s["code"] == 1
    text = s["run"].text()
    assert "required service 'sim' exited with code -9; stopped the others" in text
    for name in ("rc", "tracker", "recorder"):
        assert f"{name} stopped (exit 0)" in (s["out"] / "logs" / f"{name}.log").read_text()
    run = read_run(s["out"] / "run.mcap")  # the recorder finished its file on SIGINT
    assert run.topics.get(m.SIM_STATUS, 0) > 0
    # the summary of the cycles completed before the sim died, as `vision-rc report` has it
    summary = json.loads((s["out"] / "summary.json").read_text())
    assert 0 < len(summary["cycles"]) == len(run.scorer.complete_cycles())
    assert "wrote the summary of the" in text and (s["out"] / "report.png").is_file()


def test_a_killed_rc_stops_the_set_safely_and_the_summary_is_written(tmp_path, launched):
    """The rc is fatal (it holds the learned control points): the robot gets nothing more
    to follow (it holds, every setpoint it took within the limits), launch stops the set,
    exits 1 naming the rc, and still writes the summary of the complete cycles."""
    out = tmp_path / "run"
    entry = free_entry()
    run = LaunchRun([str(short_launch_file(tmp_path)), "--cycles", "60", "--entry",
                     entry, "--out", str(out)])
    launched.append(run)
    run.wait_cycle(1, STALL_S)
    os.kill(run.pid("rc"), signal.SIGKILL)
    code = run.finish()
    text = run.text()
    assert code == 1, text
    assert "required service 'rc' exited with code -9; stopped the others" in text
    for name in ("tracker", "sim", "recorder"):
        assert f"{name} stopped (exit 0)" in (out / "logs" / f"{name}.log").read_text()
    log = messages(out / "run.mcap", m.SIM_STATUS)
    assert not [s for _, s in log[m.SIM_STATUS] if s.refused]  # nothing unsafe was sent
    summary = json.loads((out / "summary.json").read_text())
    assert len(summary["cycles"]) >= 2  # cycles 0 and 1 were complete before the kill
    from vision_rc.apps.report import summary as summary_of

    assert summary == summary_of(read_run(out / "run.mcap"), 60)  # the log's complete cycles


def test_the_rc_says_when_the_sim_is_lost_and_back(sim_stopped):
    s = sim_stopped
    rc_log = s["out"] / "logs" / "rc.log"
    t_lost = wait_for_log(rc_log, "sim lost: setpoint streaming stopped", s["t_stop"], 5)
    t_back = wait_for_log(rc_log, "sim back: streaming resumes", s["t_cont"], 5)
    report_latency("sim SIGSTOP -> rc stops streaming and says so", t_lost - s["t_stop"])
    report_latency("sim SIGCONT -> rc streams again", t_back - s["t_cont"])
    assert 0 < t_lost - s["t_stop"] < DETECT_S
    assert t_back < s["t_kill"]


def test_the_cell_resumes_when_a_stopped_sim_continues(sim_stopped):
    assert sim_stopped["resumed"]  # a table row (a complete cycle) after SIGCONT


# --------------------------------------------------------------------------- recorder


def test_a_killed_recorder_that_may_not_restart_is_named_and_its_log_salvaged(tmp_path,
                                                                              launched):
    out = tmp_path / "run"
    entry = free_entry()
    run = LaunchRun([str(short_launch_file(tmp_path, fatal=("recorder",))), "--cycles", "60",
                     "--entry", entry, "--out", str(out)])
    launched.append(run)
    run.wait_cycle(1, STALL_S)
    t_kill = time.time()
    os.kill(run.pid("recorder"), signal.SIGKILL)
    code = run.finish()
    text = run.text()
    assert code == 1, text
    assert "required service 'recorder' exited with code -9; stopped the others" in text
    salvaged = re.search(r"salvaged (\d+) messages .* into (\S+) \(the raw file kept as "
                         r"run\.crashed\.mcap\)", text)
    assert salvaged, text
    with pytest.raises(DecodeError, match=r"run\.crashed\.mcap: truncated: the record at byte"):
        check_log(out / "run.crashed.mcap")
    recovered = Path(salvaged.group(2))
    assert recovered == out / "run.mcap"  # the salvage takes the crashed file's place
    check_log(recovered)  # whole
    log = read_run(recovered)  # a finished, readable log with the cell's topics
    assert {m.TRACKER_ERROR, m.TRUTH_ERROR, m.ROBOT_SETPOINTS, m.CAMERA_RGB} <= {
        name for name, count in log.topics.items() if count}
    from mcap.reader import make_reader

    with open(recovered, "rb") as f:
        last = max(msg.log_time for _, _, msg in make_reader(f).iter_messages())
    assert int(salvaged.group(1)) == sum(log.topics.values())
    lost = t_kill - last / 1e9
    report_latency("recorder SIGKILL: wall time lost from the log", lost)
    assert lost < LOSS_S + 0.5  # "about 1 s": the recorder flushes every 0.5 s
    # ... and nothing after its death (a message may still be logged in the moment between
    # the kill being sent and SIGKILL landing, so the bound is launch seeing it dead)
    t_dead = next(at for at, line in run.lines if "required service 'recorder' exited" in line)
    assert last / 1e9 < t_dead
    # the summary of what the salvage holds is written all the same
    cycles = json.loads((out / "summary.json").read_text())["cycles"]
    assert len(cycles) == len(log.scorer.complete_cycles()) >= 1  # cycle 1 may be cut


def test_a_killed_recorder_continues_in_a_new_segment_that_report_reads_with_the_first(
        tmp_path, launched):
    """Restarted by default: ``run.mcap`` (the crashed segment, replaced by its salvage)
    then ``run-1.mcap``; ``vision-rc report run.mcap`` reads both, and the summary covers
    every cycle of the run."""
    out = tmp_path / "run"
    entry = free_entry()
    run = LaunchRun([str(short_launch_file(tmp_path)), "--cycles", "8", "--entry",
                     entry, "--out", str(out)])
    launched.append(run)
    run.wait_cycle(1, STALL_S)
    t_kill = time.time()
    os.kill(run.pid("recorder"), signal.SIGKILL)
    t_restart = run.wait_text("recorder exited with -9; restarting it (1/3)", 30, after=t_kill)
    code = run.finish()
    text = run.text()
    assert code == 0, text
    assert "exit codes {'recorder': 0, 'sim': 0, 'tracker': 0, 'rc': 0}" in text
    assert (out / "logs" / "recorder.restart1.log").is_file()
    with pytest.raises(DecodeError, match="truncated"):
        check_log(out / "run.crashed.mcap")  # the raw crashed file is kept
    first, second = check_log(out / "run.mcap"), check_log(out / "run-1.mcap")  # both whole
    assert first.messages > 0 and second.messages > 0
    from vision_rc.apps.logtools import segment_messages, segments

    assert segments(out / "run.mcap") == [out / "run.mcap", out / "run-1.mcap"]
    stamps = [msg.log_time / 1e9 for _, _, msg in segment_messages(out / "run.mcap")]
    assert stamps == sorted(stamps) and len(stamps) == first.messages + second.messages
    gaps = [(b - a, a) for a, b in itertools.pairwise(stamps)]
    gap, gap_start = max(gaps)
    report_latency("recorder SIGKILL + restart: longest hole across the segments", gap)
    report_latency("recorder SIGKILL -> launch restarts it", t_restart - t_kill)
    # the hole is the crash: it opens before launch saw the recorder dead (not necessarily
    # before the kill was sent: a message may still be logged in the moment before SIGKILL
    # lands) and closes after the kill
    assert gap_start < t_restart and gap_start + gap > t_kill
    assert t_kill - gap_start < LOSS_S + 0.5  # what was lost before the crash
    # report reads the two segments as one run: every cycle, the same summary launch wrote
    proc = _cli("report", str(out / "run.mcap"), "--out", str(tmp_path / "report"),
                "--no-plot")
    assert proc.returncode == 0, proc.stderr
    assert "read 2 segments: run.mcap, run-1.mcap" in proc.stdout
    again = json.loads((tmp_path / "report" / "summary.json").read_text())
    assert again == json.loads((out / "summary.json").read_text())
    # every cycle the two segments hold whole: all but those the crash's hole cut
    listed = [c["cycle"] for c in again["cycles"]]
    truth = messages(out / "run.mcap", m.TRUTH_ERROR)[m.TRUTH_ERROR] + messages(
        out / "run-1.mcap", m.TRUTH_ERROR)[m.TRUTH_ERROR]
    cut = {c for c in range(8) if sum(1 for _, e in truth if e.cycle == c) < 12}
    before = max(e.cycle for t, e in truth if t / 1e9 <= gap_start)
    after = min(e.cycle for t, e in truth if t / 1e9 >= gap_start + gap)
    print(f"[faults] recorder SIGKILL + restart: cycles in the summary {listed}; cut by the "
          f"hole {sorted(cut)}")
    assert listed == [c for c in range(8) if c not in cut]
    assert cut <= set(range(before, after + 1))  # only the cycles the hole ran through
    alone = read_run(out / "run-1.mcap")  # a segment is a whole log on its own too
    assert alone.meta["n"] == 12 and alone.topics.get(m.TRUTH_ERROR, 0) > 0


def test_a_service_that_keeps_crashing_stops_the_set_with_the_reason(tmp_path):
    """A tracker that dies at once every time: restarted 3 times within 60 s, then the
    set stops, naming the service and why."""
    from vision_rc.config.launch import load_launch_file

    launch_file = load_launch_file(short_launch_file(tmp_path), {"service": [
        {"name": "recorder"}, {"name": "sim"}, {"name": "tracker", "args": ["--no-such-option"]},
        {"name": "rc"}]}).write(tmp_path / "crashing.toml")
    entry = free_entry()
    run = LaunchRun([str(launch_file), "--entry", entry, "--out",
                     str(tmp_path / "run"), "--quiet"])
    try:
        code = run.finish()
    finally:
        run.close()
    text = run.text()
    assert code == 1, text
    for k in (1, 2, 3):
        assert f"tracker exited with 2; restarting it ({k}/3)" in text
    assert ("required service 'tracker' exited with code 2 (crashed 4 times within 60 s; "
            "restarted at most 3 times in that window)") in text
    assert "--no-such-option" in text  # its last log lines
    assert (tmp_path / "run" / "logs" / "tracker.restart3.log").is_file()


# --------------------------------------------------------------------------- damaged logs


@pytest.fixture(scope="module")
def damaged(tmp_path_factory) -> dict[str, Path]:
    """The recorded test log cut in half, and with one byte flipped inside a chunk."""
    from mcap.records import Chunk
    from mcap.stream_reader import StreamReader

    tmp = tmp_path_factory.mktemp("damaged")
    data = (DATA / "cell_n12.mcap").read_bytes()
    with open(DATA / "cell_n12.mcap", "rb") as f:
        chunks = [r for r in StreamReader(f, emit_chunks=True).records if isinstance(r, Chunk)]
    middle = chunks[len(chunks) // 2]
    at = data.index(middle.data) + len(middle.data) // 2
    corrupt = bytearray(data)
    corrupt[at] ^= 0xFF
    paths = {"truncated": tmp / "truncated.mcap", "corrupt": tmp / "corrupt.mcap",
             "whole": DATA / "cell_n12.mcap"}
    paths["truncated"].write_bytes(data[: len(data) // 2])
    paths["corrupt"].write_bytes(bytes(corrupt))
    (tmp / "notmcap.mcap").write_bytes(b"this is not an mcap file at all")
    paths["notmcap"] = tmp / "notmcap.mcap"
    return paths


def _cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "vision_rc.apps.cli", *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=120)


@pytest.mark.parametrize(("which", "pattern"), [
    ("truncated", r"truncated\.mcap: truncated: the record at byte \d+ runs past the end"),
    ("corrupt", r"corrupt\.mcap: the chunk at byte \d+ is damaged \(it does not decompress"),
    ("notmcap", r"notmcap\.mcap: not an MCAP file"),
])
def test_check_log_names_the_file_and_the_damage(damaged, which, pattern):
    with pytest.raises(DecodeError, match=pattern) as info:
        check_log(damaged[which])
    assert "vision-rc log recover" in str(info.value)


def test_log_recover_keeps_every_whole_chunk(damaged, tmp_path):
    whole = check_log(damaged["whole"])
    for which in ("truncated", "corrupt"):
        dst = tmp_path / f"{which}.recovered.mcap"
        proc = _cli("log", "recover", str(damaged[which]), str(dst))
        assert proc.returncode == 0, proc.stderr
        salvaged = check_log(dst)
        assert 0 < salvaged.messages < whole.messages
        assert f"recovered {salvaged.messages} messages" in proc.stdout
        read_run(dst)  # finished and readable
    stats = recover(damaged["corrupt"], tmp_path / "again.mcap")
    assert (stats.bad_chunks, stats.chunks, stats.complete) == (1, whole.chunks - 1, True)
    stats = recover(damaged["truncated"], tmp_path / "again.mcap")
    assert not stats.complete and "truncated" in stats.stopped


def test_report_refuses_a_truncated_log_naming_it(damaged, tmp_path):
    proc = _cli("report", str(damaged["truncated"]), "--out", str(tmp_path))
    assert proc.returncode != 0
    assert "truncated.mcap" in proc.stderr and "log recover" in proc.stderr
    assert "Traceback" not in proc.stderr


def test_report_refuses_a_corrupt_log_naming_it(damaged, tmp_path):
    proc = _cli("report", str(damaged["corrupt"]), "--out", str(tmp_path))
    assert proc.returncode != 0
    assert "corrupt.mcap" in proc.stderr and "Traceback" not in proc.stderr


@pytest.mark.parametrize("which", ["truncated", "corrupt"])
def test_play_refuses_a_damaged_log_naming_it(damaged, which):
    entry = free_entry()
    proc = _cli("play", str(damaged[which]), "--rate", "0", "--entry", entry)
    assert proc.returncode != 0
    assert f"{which}.mcap" in proc.stderr and "Traceback" not in proc.stderr


# ------------------------------------------------------------------ realtime underrun


def test_a_realtime_underrun_is_followed_by_a_smooth_reentry(tmp_path, launched):
    """Realtime: the rc is SIGSTOPped long enough for the sim to run out of setpoints.

    The robot holds its last setpoint; after SIGCONT the rc brings it back to the path on
    a ramp from that setpoint (nothing jumps onto the path: the sim would refuse it), the
    via-points measured off the path are left out, and the cell learns on."""
    out = tmp_path / "run"
    entry = free_entry()
    run = LaunchRun([str(short_launch_file(tmp_path)), "--mode", "realtime", "--cycles",
                     "8", "--entry", entry, "--out", str(out)])
    launched.append(run)
    run.wait_cycle(2, STALL_S)
    knots = SimKnots(entry)
    launched.append(knots)
    os.kill(run.pid("rc"), signal.SIGSTOP)
    # until the sim holds (it has run past the rc's 2-knot lookahead): 0.2 s of sim time,
    # which a loaded machine's sim may take longer than the 1 s lease to run through (then
    # launch reports the rc lost and back, nothing else changes)
    knots.underrun.wait(30)
    os.kill(run.pid("rc"), signal.SIGCONT)
    assert knots.underrun.is_set(), "the sim never ran out of setpoints"
    code = run.finish()
    assert code == 0, run.text()
    rc_log = (out / "logs" / "rc.log").read_text()
    sim_log = (out / "logs" / "sim.log").read_text()
    assert "sim underrun: the robot holds from sample" in rc_log, rc_log[-3000:]
    assert "setpoints again after" in sim_log, sim_log[-3000:]

    log = messages(out / "run.mcap", m.SIM_STATUS, m.ROBOT_SETPOINTS, m.RC_STATUS)
    statuses = [s for _, s in log[m.SIM_STATUS]]
    assert any(s.health == "underrun" for s in statuses)
    final = statuses[-1]
    # nothing the rc sent was refused: the re-entry started where the robot held, and every
    # later chunk continued it (a chunk that arrived after its samples had passed is only
    # dropped: wholly behind the sim's clock, it cannot move the robot)
    assert set(final.refused) <= {"repeated_or_late"}, final.refused
    # the setpoints the robot followed: every chunk taken from the sample the sim needed
    # (later ones overwrite nothing; a re-entry starts at the hold)
    sent = [c for _, c in log[m.ROBOT_SETPOINTS]]
    chunks = sorted(((c.start_sample, c.positions) for c in sent), key=lambda c: c[0])
    hold = next(s for s in statuses if s.health == "underrun").buffer_end
    reentry = [(c.start_sample, c.positions) for c in sent
               if c.cycle == -1 and c.start_sample >= hold]
    assert len(reentry) == 1, [(c.start_sample, c.cycle) for c in sent][-20:]
    start, ramp = reentry[0]
    s0, before = next((s, q) for s, q in chunks if s < hold <= s + len(q))
    held = before[hold - 1 - s0]
    assert np.array_equal(ramp[0], held)  # starts at the held setpoint
    after = next(q for s, q in chunks if s == start + len(ramp))  # the path continues it
    # within the joint limits the rc enforces (URDF velocity, effort over inertia), at most
    # the lead-in's 80 % of the velocity limits, from rest at the held setpoint
    from vision_rc.config.launch import load_launch_file
    from vision_rc.kinematics import RobotModel
    from vision_rc.services.rc import LEAD_IN_SPEED, SetpointLimits

    cfg = load_launch_file(tmp_path / "cell.toml").cell_config
    robot = RobotModel(cfg.urdf, cfg.flange_link)
    limits = SetpointLimits(robot, cfg.Ts, None, cfg.home)
    assert limits.violation(np.vstack([ramp, after]), np.vstack([held, held]), start) is None
    v = np.diff(np.vstack([held, ramp, after[:1]]), axis=0) / cfg.Ts
    assert np.all(np.abs(v) <= LEAD_IN_SPEED * robot.limits.velocity + 1e-9)
    # what holding then taking the path where the clock is would have been: a jump
    jump = np.max(np.abs(after[0] - held) / cfg.Ts / robot.limits.velocity)
    assert jump > 1.0, jump  # beyond a velocity limit in one sample: the sim refuses that
    a = np.diff(v, axis=0) / cfg.Ts
    print(f"\n[faults] realtime underrun: hold from sample {hold}, re-entry chunk "
          f"{start}..{start + len(ramp)} ({len(ramp)} samples); peak |v| / v_max "
          f"{np.max(np.abs(v) / robot.limits.velocity):.3f}, peak |a| / a_max "
          f"{np.max(np.abs(a) / limits.acceleration):.4f}; a jump onto the path would have "
          f"been {jump:.0f} x v_max in one sample")
    # the via-points measured while holding or on the ramp are left out, not used
    used = [tuple(k) for _, s in log[m.RC_STATUS]
            for k in json.loads(s.message).get("used", [])]
    ignored = [tuple(k) for _, s in log[m.RC_STATUS]
               for k in json.loads(s.message).get("ignored", [])]
    assert ignored
    assert not set(ignored) & set(used)
    cycles = json.loads((out / "summary.json").read_text())["cycles"]
    assert len(cycles) == 8
    rms = [c["true"]["knot_pos_rms"] for c in cycles]
    print(f"[faults] realtime underrun: true knot RMS per cycle (mm) "
          f"{[round(1e3 * r, 2) for r in rms]}; {len(ignored)} via-points left out")
    assert rms[-1] < rms[0] / 4, rms  # learning goes on after the re-entry
