"""A run that learned nothing says so: while it runs, at the end, and in launch's exit code.

The short recorded cell (tests/data/record.toml: 12 via-points, T = 0.1 s) with the marker
hidden in every frame: the tracker refuses every via-point frame (``no_marker``), so the
rc never gets a measurement to learn from.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from vision_rc.config.launch import load_launch_file

pytestmark = [pytest.mark.integration, pytest.mark.slow]

ROOT = Path(__file__).resolve().parents[2]


def test_a_run_with_the_marker_hidden_warns_each_cycle_and_exits_3(tmp_path):
    launch = load_launch_file(ROOT / "tests" / "data" / "record.toml", overrides={
        "faults.marker_hidden_share": 1.0, "scenario.cycles": 2})
    path = launch.write(tmp_path / "hidden.toml")
    out = tmp_path / "run"
    # its own free entry (never a fixed port another run may hold) and its own process
    # group, so that a launch stopped by the timeout takes its services with it
    with subprocess.Popen([sys.executable, "-m", "vision_rc.apps.cli", "launch", str(path),
                           "--out", str(out), "--entry", "auto"], cwd=ROOT,
                          stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                          start_new_session=True) as launched:
        try:
            stdout, stderr = launched.communicate(timeout=1800)
        except subprocess.TimeoutExpired:
            os.killpg(launched.pid, signal.SIGKILL)
            raise
    proc = subprocess.CompletedProcess(launched.args, launched.returncode, stdout, stderr)
    assert proc.returncode == 3, proc.stdout + proc.stderr
    warnings = [line for line in proc.stdout.splitlines() if line.startswith("warning: cycle")]
    assert len(warnings) == 2, proc.stdout
    for cycle, line in enumerate(warnings):
        assert f"warning: cycle {cycle}: the tracker accepted 0 of 12 via-point frames" in line
        assert "the rc learns nothing from it" in line
        assert "refused: no_marker 12" in line
        assert "the marker faces the camera and is in view" in line and "lighting" in line
    assert "nothing was learned: the tracker accepted none of the 24 via-point frames of 2 " \
           "cycle(s) (refused: no_marker 24)" in proc.stderr
    assert "(exit 3)" in proc.stderr
    summary = json.loads((out / "summary.json").read_text())  # still written, for the record
    assert [c["rejected"] for c in summary["cycles"]] == [12, 12]


def test_launch_help_documents_exit_3():
    proc = subprocess.run([sys.executable, "-m", "vision_rc.apps.cli", "launch", "--help"],
                          cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0
    assert "3 the run learned nothing" in " ".join(proc.stdout.split())
