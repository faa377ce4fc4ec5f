"""Fixtures for the security tests: started processes, a run secret, a free entry port."""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest
from security_procs import free_port

from vision_rc.wire.auth import RunSecret


@pytest.fixture
def processes():
    """Processes started by a test; any still running at the end is killed."""
    started: list[subprocess.Popen[str]] = []
    yield started
    for proc in started:
        if proc.poll() is None:
            proc.kill()
        proc.communicate()


@pytest.fixture
def secret_file(tmp_path) -> Path:
    return RunSecret.new().write(tmp_path / "run-secret")


@pytest.fixture
def entry() -> str:
    return f"tcp/127.0.0.1:{free_port()}"
