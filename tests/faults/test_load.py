"""The realtime cell with every core saturated by another process (issue 15, "Under load").

``benchmarks/bench_load.py`` runs the short cell in ``--mode realtime`` while one burner
per core spins (stress-ng if installed, else Python loops) for exactly the run's
duration. The run completes; an underrun is handled as designed (the robot holds its
last setpoint, the rc brings it back on a ramp); no setpoint the robot got is outside
the limits (the sim refused none for it, every chunk and joint state is within range);
the cell still learns. The numbers (underruns, worst setpoint lateness, against the
unloaded run) are in benchmarks/RESULTS.md from ``bench_load.py`` itself.
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import pytest

from vision_rc.apps.entry import free_port

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "benchmarks"))
from bench_load import run_cell, short_cell  # noqa: E402 -- the benchmark's own runner

pytestmark = [pytest.mark.faults, pytest.mark.slow, pytest.mark.long, pytest.mark.timeout(3600)]

CYCLES = 6


def test_realtime_on_saturated_cores_holds_ramps_back_and_completes(tmp_path):
    run = run_cell(tmp_path / "loaded", short_cell(tmp_path), port=free_port(), cycles=CYCLES,
                   burn=os.cpu_count() or 2)
    text = (tmp_path / "loaded" / "launch.out").read_text()
    print(f"\n[load] {run}")
    assert run.code == 0, text[-5000:]
    assert run.cycles == CYCLES
    assert run.limit_violation is None, run.limit_violation
    assert set(run.refused) <= {"repeated_or_late"}, run.refused  # resends, never a limit
    sim_log = (tmp_path / "loaded" / "logs" / "sim.log").read_text()
    rc_log = (tmp_path / "loaded" / "logs" / "rc.log").read_text()
    if run.underrun_episodes:  # held, then back on a ramp from the held setpoint
        assert "sim underrun: the robot holds from sample" in rc_log
        assert run.reentered, sim_log[-3000:]
    cycles = json.loads((tmp_path / "loaded" / "summary.json").read_text())["cycles"]
    rms = [c["true"]["knot_pos_rms"] for c in cycles]
    assert rms[-1] < rms[0] / 2, rms  # and it learns on
