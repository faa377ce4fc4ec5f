"""The lowest-versions constraints file (.ci/constraints-lowest.txt) is pyproject's floors."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_every_direct_dependency_is_pinned_at_its_floor_in_the_constraints_file() -> None:
    done = subprocess.run([sys.executable, str(ROOT / ".ci" / "check-floors.py")],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert done.stdout.startswith("check-floors: ") and "floors match" in done.stdout
