"""The processes of a launched set: start, watch, restart, stop, and what they use.

:class:`Child` is one service process (its own session and log file); a stateless one that
crashes is restarted, at most :data:`RESTART_LIMIT` times within
:data:`RESTART_WINDOW_S` (:func:`restart`); a recorder's crashed segment is salvaged in
place (:func:`salvage`); :class:`MemoryWatch` samples every service's resident memory.
Used by :mod:`vision_rc.apps.launch`.
"""

from __future__ import annotations

import contextlib
import logging
import os
import re
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

from vision_rc.apps.logtools import crashed_name, recover, segment_name
from vision_rc.config.launch import (
    ServiceSpec,
)
from vision_rc.services.base import PARENT_PID_ENV, START_GATE_ENV

__all__ = ["ABORT_GRACE_S", "RESTART_LIMIT", "RESTART_WINDOW_S", "STOP_GRACE_S", "Child",
           "MemoryWatch", "first_dead", "mcap_out", "restart", "salvage"]

log = logging.getLogger("vision_rc.apps.launch")

#: seconds a service gets to exit after SIGINT before it is killed
STOP_GRACE_S = 30.0
#: seconds a gated process gets to reach its gate and exit when launch aborts it
ABORT_GRACE_S = 5.0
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

    def start(self, gated: bool = False) -> None:
        """Start the process; ``gated``: it imports its modules and waits for
        :meth:`release` before it starts the service (apps.service)."""
        self.log_path.parent.mkdir(parents=True, exist_ok=True)
        self.log_file = open(self.log_path, "wb")  # noqa: SIM115 -- closed in stop()
        # the service stops (SIGTERM, as on a Ctrl-C) if launch itself dies without
        # stopping it (services.base.stop_with_parent)
        env = dict(os.environ, PYTHONUNBUFFERED="1", **{PARENT_PID_ENV: str(os.getpid())})
        if gated:
            env[START_GATE_ENV] = "1"
        # own session: a Ctrl-C in the terminal reaches launch only, which stops in order
        self.proc = subprocess.Popen(self.argv, stdout=self.log_file, stderr=subprocess.STDOUT,
                                     stdin=subprocess.PIPE if gated else subprocess.DEVNULL,
                                     env=env, start_new_session=True)

    def release(self) -> None:
        """Let a gated process start its service."""
        self._close_gate(b"go\n")

    def abort(self) -> None:
        """End a gated process before it started its service: it exits 2 when it reaches
        its gate (killed if that takes more than :data:`ABORT_GRACE_S`)."""
        self._close_gate(b"")
        if self.proc is None:
            return
        try:
            self.proc.wait(ABORT_GRACE_S)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()

    def _close_gate(self, word: bytes) -> None:
        stdin = self.proc.stdin if self.proc is not None else None
        if stdin is None:
            return
        with contextlib.suppress(OSError):  # it died already: launch sees that as any death
            stdin.write(word)
        with contextlib.suppress(OSError):
            stdin.close()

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

    def rss_kb(self) -> int | None:
        """The process's resident memory (``VmRSS`` of /proc/<pid>/status, kB), or None."""
        if self.proc is None or self.proc.poll() is not None:
            return None
        try:
            text = Path(f"/proc/{self.proc.pid}/status").read_text()
        except OSError:
            return None
        found = re.search(r"^VmRSS:\s+(\d+) kB", text, re.MULTILINE)
        return int(found.group(1)) if found else None

    def tail(self, lines: int = 15) -> str:
        try:
            text = self.log_path.read_text(errors="replace")
        except OSError:
            return "(no log)"
        return "\n".join(text.rstrip().splitlines()[-lines:])




#: launch samples the services' resident memory this often (s)
MEMORY_SAMPLE_S = 2.0


class MemoryWatch:
    """Every service's VmRSS, sampled while the cell runs, into a tab-separated file
    (``time_s`` since the start, then one column per service, kB)."""

    def __init__(self, children: Sequence[Child], path: Path,
                 every_s: float = MEMORY_SAMPLE_S) -> None:
        self.children = list(children)
        self.path = path
        self.every_s = every_s
        self.started = False
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._t0 = 0.0
        self._samples: list[dict[str, int | None]] = []

    def sample(self) -> dict[str, int | None]:
        row = {c.spec.name: c.rss_kb() for c in self.children}
        self._samples.append(row)
        with open(self.path, "a") as f:
            f.write("\t".join([f"{time.monotonic() - self._t0:.1f}",
                               *(str(v) if v is not None else "-" for v in row.values())])
                    + "\n")
        return row

    def start(self) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.path.write_text("\t".join(["time_s", *(c.spec.name for c in self.children)])
                             + "\n")
        self._t0 = time.monotonic()
        self.started = True
        self.sample()
        self._thread = threading.Thread(target=self._run, name="memory", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.wait(self.every_s):
            self.sample()

    def first(self) -> dict[str, int | None]:
        return self._samples[0] if self._samples else {}

    def stop(self) -> dict[str, int | None]:
        """Stop sampling; the last sample (taken now, before the services stop)."""
        if not self.started or self._thread is None:
            return {}
        self._stop.set()
        self._thread.join()
        return self.sample()

    @staticmethod
    def line(row: dict[str, int | None]) -> str:
        return ", ".join(f"{name} {'-' if kb is None else f'{kb / 1024:.1f} MB'}"
                         for name, kb in row.items())




#: a restartable service is restarted at most this many times within
#: :data:`RESTART_WINDOW_S`; one more crash in that window stops the set
RESTART_LIMIT = 3
RESTART_WINDOW_S = 60.0


def mcap_out(child: Child) -> Path | None:
    """The MCAP file a recorder child writes (its ``--out``)."""
    if "--out" not in child.argv:
        return None
    return Path(child.argv[child.argv.index("--out") + 1])


def salvage(child: Child, src: Path | None = None) -> None:
    """Replace a dead recorder's unfinished segment by what is whole of it (a finished
    MCAP; the raw file kept as ``<stem>.crashed.mcap``), and say how much."""
    src = src or mcap_out(child)
    if src is None or not src.is_file():
        return
    raw = crashed_name(src)
    src.replace(raw)
    stats = recover(raw, src)
    print(f"vision-rc launch: salvaged {stats.messages} messages ({stats.chunks} whole "
          f"chunks, {stats.bad_chunks} damaged) of the recorder's unfinished {src.name} "
          f"into {src} (the raw file kept as {raw.name})", file=sys.stderr, flush=True)


def first_dead(children: Sequence[Child]) -> Child | None:
    """A required service that died and is not restarted (a restartable one is restarted
    while it crashes at most :data:`RESTART_LIMIT` times within :data:`RESTART_WINDOW_S`)."""
    for child in children:
        if child.poll() is None or child.extra.get("let_go"):
            continue
        now = time.monotonic()
        crashes = [t for t in child.extra.get("crashes", []) if now - t < RESTART_WINDOW_S]
        crashes.append(now)
        child.extra["crashes"] = crashes
        if child.spec.restartable and len(crashes) <= RESTART_LIMIT:
            restart(child, len(crashes))
            continue
        if child.spec.restartable:
            child.extra["why"] = (f"crashed {len(crashes)} times within "
                                  f"{RESTART_WINDOW_S:.0f} s; restarted at most "
                                  f"{RESTART_LIMIT} times in that window")
        if child.spec.required:
            why = child.extra.get("why")
            print(f"vision-rc launch: {child.spec.name} exited with {child.exit_code}"
                  f"{f' ({why})' if why else ''}; stopping the set",
                  file=sys.stderr, flush=True)
            return child
        child.extra["let_go"] = True  # not required: the set goes on without it
    return None


def restart(child: Child, in_window: int) -> None:
    """Start ``child`` again with a new log; a recorder in a new segment, after which
    its crashed one is salvaged."""
    restarts = child.extra.get("restarts", 0) + 1
    child.extra["restarts"] = restarts
    print(f"vision-rc launch: {child.spec.name} exited with {child.exit_code}; restarting "
          f"it ({in_window}/{RESTART_LIMIT}) -- restart {restarts} of the run; at most "
          f"{RESTART_LIMIT} within {RESTART_WINDOW_S:.0f} s", file=sys.stderr, flush=True)
    if child.log_file is not None:
        child.log_file.close()
    child.log_path = child.log_path.with_name(f"{child.spec.name}.restart{restarts}.log")
    crashed = mcap_out(child)
    if crashed is not None:  # the recorder goes on in the next segment at once
        first = crashed.parent / "run.mcap"
        child.argv[child.argv.index("--out") + 1] = str(segment_name(first, restarts))
    child.start()
    if crashed is not None:
        salvage(child, crashed)


