"""Helpers for tests that start real processes on loopback zenoh (scouting off).

Every test uses a free port of its own (:func:`free_port`, never 7447) so the tests
neither collide with each other (they run in parallel) nor with a demo on the same
machine. A test waits on the progress its cell reports (:class:`Progress`,
:func:`wait_exit`), never on a fixed wall-clock budget: a slow machine makes it slower,
not red.
"""

from __future__ import annotations

import contextlib
import os
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

from vision_rc.apps.entry import free_port  # noqa: F401 -- the process tests take it from here

ROOT = Path(__file__).resolve().parents[2]

DATA = ROOT / "tests" / "data"


def vision_rc(*args: str, **kwargs) -> subprocess.Popen:
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    return subprocess.Popen([sys.executable, "-m", "vision_rc.apps.cli", *args], cwd=ROOT, env=env,
                            stdout=kwargs.pop("stdout", subprocess.PIPE),
                            stderr=kwargs.pop("stderr", subprocess.STDOUT), **kwargs)


#: a tracker on the recorded frames measures within this of the truth (camera frame)
POS_TOL_M, ROT_TOL_RAD = 3e-3, 0.026
#: ... and agrees with the recorded tracker output (a retuned tracker may move this much)
AGREE_POS_M, AGREE_ROT_RAD = 5e-4, 5e-3


#: a cell that shows no progress at all for this long is stuck (a slow, loaded machine
#: only makes the progress slower: tests wait on it, not on a wall-clock budget)
STALL_S = 300.0


class Progress:
    """What a running cell has reported so far: the bytes of every file under its run
    folder (service logs, the MCAP, launch's memory samples) plus anything ``extra``
    returns (e.g. the lines launch printed). :meth:`moved` says whether any of it grew
    since the last call."""

    def __init__(self, *folders: Path, extra: Callable[[], object] | None = None) -> None:
        self.folders = folders
        self.extra = extra
        self._last: object = None
        self._since = time.monotonic()

    def mark(self) -> object:
        sizes = []
        for folder in self.folders:
            if folder.is_dir():
                for path in sorted(folder.rglob("*")):
                    with contextlib.suppress(OSError):
                        sizes.append((str(path), path.stat().st_size))
        return (tuple(sizes), self.extra() if self.extra is not None else None)

    def moved(self) -> bool:
        now = self.mark()
        if now != self._last:
            self._last = now
            self._since = time.monotonic()
            return True
        return False

    def stalled_for(self) -> float:
        """Seconds since the last progress (checks for progress first)."""
        self.moved()
        return time.monotonic() - self._since


def wait_exit(proc: subprocess.Popen, progress: Progress, stall_s: float = STALL_S,
              what: Callable[[], str] = lambda: "") -> int:
    """Wait for ``proc`` to exit, however long the cell takes, failing only when it makes
    no progress for ``stall_s``."""
    while True:
        try:
            return proc.wait(1.0)
        except subprocess.TimeoutExpired:
            pass
        if progress.stalled_for() > stall_s:
            raise AssertionError(f"no progress for {stall_s:.0f} s (pid {proc.pid} still "
                                 f"running):\n{what()}")


class Output:
    """The lines a process prints on a pipe, read by a thread as they come."""

    def __init__(self, pipe) -> None:
        self.lines: list[str] = []
        self._thread = threading.Thread(target=self._read, args=(pipe,), daemon=True)
        self._thread.start()

    def _read(self, pipe) -> None:
        for line in pipe:
            self.lines.append(line if isinstance(line, str) else line.decode(errors="replace"))

    def count(self) -> int:
        return len(self.lines)

    def text(self) -> str:
        self._thread.join(0)
        return "".join(self.lines)

    def join(self) -> str:
        self._thread.join(30)
        return "".join(self.lines)


def run_watched(args: list[str], out: Path, stall_s: float = STALL_S,
                **kwargs) -> subprocess.CompletedProcess[str]:
    """``vision-rc ARGS`` to the end, as :func:`subprocess.run` with ``text=True`` and
    both pipes captured, failing only when neither its output nor the files under ``out``
    (its run folder) move for ``stall_s``."""
    proc = vision_rc(*args, text=True, stderr=subprocess.PIPE, **kwargs)
    stdout, stderr = Output(proc.stdout), Output(proc.stderr)
    progress = Progress(out, extra=lambda: (stdout.count(), stderr.count()))
    try:
        code = wait_exit(proc, progress, stall_s, lambda: stdout.text() + stderr.text())
        result = subprocess.CompletedProcess(proc.args, code, stdout.join(), stderr.join())
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        for pipe in (proc.stdout, proc.stderr):
            if pipe is not None:
                pipe.close()
    return result
