"""Helpers for tests that start real processes on loopback zenoh (scouting off).

Every test uses its own port (not 7447) so the tests neither collide with each other
nor with a demo running on the same machine.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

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
