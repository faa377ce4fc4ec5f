"""The decreasing learning gain through a bumped camera, in the whole cell (``vision-rc
launch``, short: 30 via-points, T = 0.1 s, frames at the via-points only).

The bump (8 mm, 0.3 deg at cycle 5) is reported as a lasting step, the gain goes back to
1, the new level is learned and, within 4 more cycles, the error is back where it was
before the bump. The truth after the bump is scored in
the task frame of the moved camera (the frame the cell now learns in; against the old one
the truth carries the bump, which nothing in the cell can tell).
"""

from __future__ import annotations

import json
import subprocess
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from scipy.spatial.transform import Rotation

from vision_rc.apps.entry import free_entry
from vision_rc.config.calib import load_transform
from vision_rc.config.launch import LaunchFile, load_launch_file
from vision_rc.transforms import invert, pose_error
from vision_rc.wire import messages as m

pytestmark = [pytest.mark.faults, pytest.mark.slow, pytest.mark.long]  # 13 cycles: a long run

ROOT = Path(__file__).resolve().parents[2]
SEED, CYCLES, BUMP_CYCLE = 1, 12, 5
SHORT = {"scenario.n": 30, "scenario.T": 0.1, "sim.camera_rate_hz": 0.0, "cell.seed": SEED}


def _true_errors(out: Path, launch: LaunchFile) -> dict[int, np.ndarray]:
    """Per cycle the ``(n, 6)`` true via-point errors in the task frame the camera defines
    at the time (the bumped one after the bump)."""
    task = launch.task()
    cfg = launch.cell_config
    camera_T_task = load_transform(cfg.camera_T_task, "camera", "task")
    bump = np.eye(4)
    bump[:3, :3] = Rotation.from_rotvec(launch.faults.camera_bump_rad).as_matrix()
    bump[:3, 3] = launch.faults.camera_bump_m
    taskb_T_task = invert(invert(camera_T_task) @ bump @ camera_T_task)
    assert launch.faults.camera_bump_at_s is not None
    bump_ns = round(launch.faults.camera_bump_at_s / cfg.Ts) * launch.schedule.Ts_ns
    rows: defaultdict[int, dict[int, np.ndarray]] = defaultdict(dict)
    with open(out / "run.mcap", "rb") as f:
        for _s, _c, message in make_reader(f).iter_messages(topics=["/" + m.TRUTH_ERROR]):
            e = m.TruthError.decode(message.data)
            desired = task.task_T_marker[e.via_index]
            error = e.error
            if e.stamp_ns >= bump_ns:  # the true marker pose, seen from the moved camera
                task_T_marker = np.eye(4)
                task_T_marker[:3, 3] = desired[:3, 3] - e.error[:3]
                task_T_marker[:3, :3] = (Rotation.from_rotvec(e.error[3:]).as_matrix().T
                                         @ desired[:3, :3])
                error = pose_error(desired, taskb_T_task @ task_T_marker)
            rows[e.cycle][e.via_index] = error
    return {c: np.array([v[i] for i in sorted(v)]) for c, v in rows.items()
            if len(v) == cfg.n}


def _rms(errors: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum(errors[:, :3] ** 2, axis=1))))


@pytest.fixture(scope="module")
def bumped(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("gain")
    probe = load_launch_file(ROOT / "services" / "cell.toml", SHORT)
    at_s = probe.schedule.via_sample(BUMP_CYCLE, 0) * probe.cell_config.Ts - 0.05
    overrides = {**SHORT, "faults.camera_bump_at_s": round(at_s, 3),
                 "faults.camera_bump_m": [0.008, 0.0, 0.0],
                 "faults.camera_bump_deg": [0.0, 0.0, 0.3]}
    launch_file = load_launch_file(ROOT / "services" / "cell.toml", overrides).write(
        tmp / "bump.toml")
    out = tmp / "bump"
    proc = subprocess.run(
        [sys.executable, "-m", "vision_rc.apps.cli", "launch", str(launch_file), "--quiet",
         "--cycles", str(CYCLES), "--entry", free_entry(), "--out", str(out)],
        cwd=ROOT, capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return out, load_launch_file(launch_file)


def test_after_a_bumped_camera_the_error_is_back_to_its_level_within_4_cycles(bumped) -> None:
    out, launch = bumped
    assert launch.safety.gain_schedule == "decreasing"  # the default
    true = _true_errors(out, launch)
    cycles = json.loads((out / "summary.json").read_text())["cycles"]
    measured = {c["cycle"]: c["measured"]["knot_pos_rms"] for c in cycles}
    rc_log = (out / "logs" / "rc.log").read_text()
    assert f"lasting step in the via-point errors from (cycle {BUMP_CYCLE}, via" in rc_log
    table = {c: (_rms(e), measured.get(c)) for c, e in sorted(true.items())}
    print("cycle: (true RMS in the camera's task frame, measured RMS)", table)
    before = _rms(true[BUMP_CYCLE - 1])
    # the 8 mm step is learned at gain 1 again (the gate's held via-points a cycle late)
    assert _rms(true[BUMP_CYCLE + 1]) < 0.35 * _rms(true[BUMP_CYCLE])
    # and within 4 more cycles the error is back to where it was before the bump
    assert _rms(true[BUMP_CYCLE + 4]) < 1.5 * before, table
    assert _rms(true[CYCLES - 1]) < 1.5 * before, table
