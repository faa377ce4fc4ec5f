"""A service process launch starts while it runs the cell check waits at its gate: it
starts its service only when launch releases it, and never when launch aborts it."""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from pathlib import Path

from vision_rc.apps.children import Child
from vision_rc.apps.entry import free_entry
from vision_rc.apps.service import GATE_WAITING
from vision_rc.config.launch import ServiceSpec

ROOT = Path(__file__).parents[2]
WAIT_S = 120.0  # a generous bound for a loaded machine; the tests never rely on it


def _until(what: Callable[[], bool]) -> bool:
    deadline = time.monotonic() + WAIT_S
    while not what():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.05)
    return True


def _recorder(tmp_path: Path) -> tuple[Child, Path]:
    out = tmp_path / "run.mcap"
    argv = [sys.executable, "-m", "vision_rc.apps.cli", "service", "recorder",
            "--launch-file", str(ROOT / "services" / "cell.toml"), "--alone",
            "--entry", free_entry(), "--out", str(out)]
    return Child(ServiceSpec("recorder"), argv, tmp_path / "logs" / "recorder.log"), out


def test_a_gated_service_starts_only_once_released(tmp_path: Path) -> None:
    child, out = _recorder(tmp_path)
    child.start(gated=True)
    try:
        assert _until(lambda: GATE_WAITING in child.log_path.read_text())
        assert not out.exists()  # at the gate: no file opened, no zenoh session
        child.release()
        assert _until(out.exists)  # released: it records
    finally:
        code = child.stop()
    assert code == 0, child.tail()


def test_an_aborted_service_never_starts(tmp_path: Path) -> None:
    child, out = _recorder(tmp_path)
    child.start(gated=True)
    assert _until(lambda: GATE_WAITING in child.log_path.read_text())
    child.abort()
    assert child.proc is not None and child.proc.returncode == 2
    child.stop()
    assert "not started" in child.log_path.read_text()
    assert not out.exists()
