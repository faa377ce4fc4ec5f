"""A launch killed outright (SIGKILL: no chance to stop its services in order) leaves no
service running: each one was asked to be stopped with it (services.base.stop_with_parent)
and stops as on a Ctrl-C, the recorder closing its file."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytestmark = [pytest.mark.integration, pytest.mark.faults, pytest.mark.slow]

ROOT = Path(__file__).resolve().parents[2]


def _children(pid: int) -> list[int]:
    out = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid:
                out.append(int(entry.name))
    return out


def _alive(pid: int) -> bool:
    try:
        state = (Path("/proc") / str(pid) / "stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="prctl is Linux's")
def test_a_launch_killed_outright_takes_its_services_with_it(tmp_path) -> None:
    with subprocess.Popen(
            [sys.executable, "-m", "vision_rc.apps.cli", "launch", "tests/data/record.toml",
             "--out", str(tmp_path / "run"), "--entry", "auto", "--cycles", "50"],
            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True) as launch:
        assert launch.stdout is not None
        # wait on progress: the first table row means every service is up and running
        for line in launch.stdout:
            if line.strip().startswith("0 "):
                break
        else:
            pytest.fail("the launch ended before its first cycle")
        services = _children(launch.pid)
        assert len(services) == 4
        os.kill(launch.pid, signal.SIGKILL)
        launch.wait()
    deadline = time.monotonic() + 120
    while any(_alive(pid) for pid in services) and time.monotonic() < deadline:
        time.sleep(0.2)
    left = [pid for pid in services if _alive(pid)]
    for pid in left:
        os.kill(pid, signal.SIGKILL)
    assert not left, f"services still running after their launch was killed: {left}"
