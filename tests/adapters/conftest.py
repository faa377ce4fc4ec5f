"""Processes for the adapter tests: each test its own loopback port (never 7447) and its
own run secret (the adapter and the check are given the same ``--secret-file``)."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from vision_rc.wire.auth import RunSecret

ROOT = Path(__file__).resolve().parents[2]
HERE = Path(__file__).resolve().parent
#: the check's own waits are bounded; this only stops a hung test
CHECK_TIMEOUT_S = 300


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _popen(args: list[str]) -> subprocess.Popen[bytes]:
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    return subprocess.Popen([sys.executable, *args], cwd=ROOT, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT)


class Cell:
    """Starts one adapter and runs ``vision-rc adapter check`` against it."""

    def __init__(self, folder: Path) -> None:
        self.entry = f"tcp/127.0.0.1:{free_port()}"
        self.started: list[subprocess.Popen[bytes]] = []
        self.secret_file = RunSecret.new().write(folder / "run-secret")

    def start(self, *args: str, secret: bool = True) -> subprocess.Popen[bytes]:
        """``start("-m", "vision_rc.apps.cli", "service", "sim", ...)``; --entry is added,
        and the run secret (``secret=False``: ``--insecure``)."""
        auth = ["--secret-file", str(self.secret_file)] if secret else ["--insecure"]
        proc = _popen([*args, "--entry", self.entry, *auth])
        self.started.append(proc)
        return proc

    def sim(self, *args: str, secret: bool = True) -> subprocess.Popen[bytes]:
        return self.start("-m", "vision_rc.apps.cli", "service", "sim", "--alone", *args,
                          secret=secret)

    def reference(self, *args: str) -> subprocess.Popen[bytes]:
        return self.start("-m", "vision_rc.apps.cli", "adapter", "serve", *args)

    def broken(self, fault: str, *args: str) -> subprocess.Popen[bytes]:
        return self.start(str(HERE / "broken_adapters.py"), fault, *args)

    def check(self, *args: str, secret: Path | bool | None = True) -> dict[str, Any]:
        """The check's JSON, with ``rows`` by check name and the exit code; signed with
        the cell's secret (``secret``: another file; False: unsigned)."""
        path = self.secret_file if secret is True else secret or None
        auth = ["--secret-file", str(path)] if path is not None else []
        proc = _popen(["-m", "vision_rc.apps.cli", "adapter", "check", "--entry", self.entry,
                       "--json", *auth, *args])
        out, _ = proc.communicate(timeout=CHECK_TIMEOUT_S)
        lines = out.decode().strip().splitlines()
        assert lines, "adapter check printed nothing"
        result: dict[str, Any] = json.loads(lines[-1])
        result["exit"] = proc.returncode
        result["rows"] = {row["check"]: row for row in result["checks"]}
        return result

    def stop(self) -> None:
        for proc in self.started:
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)
            try:
                proc.communicate(timeout=30)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.communicate()


@pytest.fixture
def cell(tmp_path):
    c = Cell(tmp_path)
    yield c
    c.stop()
