"""Helpers for the security tests that start real processes (loopback zenoh, never 7447)."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
DATA = ROOT / "tests" / "data"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def cli(*args: str) -> subprocess.Popen[str]:
    """``vision-rc ARGS`` as a process (stdout and stderr together, text), without any
    run secret from the environment."""
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    env.pop("VISION_RC_SECRET_FILE", None)
    return subprocess.Popen([sys.executable, "-m", "vision_rc.apps.cli", *args], cwd=ROOT,
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True)
