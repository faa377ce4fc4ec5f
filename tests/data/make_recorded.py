"""Record the short test log ``cell_n12.mcap`` and its expected results.

Runs the cell of ``record.toml`` (12 via-points, T = 0.1 s, frames only at via-point
instants) for one cycle through ``vision-rc launch``, then keeps what the replay tests
need -- the cycle-0 frames at the via-point instants, the camera info, the true marker
poses at those instants, the via-point errors (measured and true), the scene and the TF
tree -- byte for byte, in a small MCAP beside this script, and writes
``cell_n12.expected.json`` with the per-via-point truth and recorded tracker output.

    .venv/bin/python tests/data/make_recorded.py
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
from mcap.reader import make_reader

from vision_rc.config.launch import load_launch_file
from vision_rc.services.recorder import McapRecorder
from vision_rc.wire import messages as m

HERE = Path(__file__).resolve().parent
LAUNCH = HERE / "record.toml"
OUT = HERE / "cell_n12.mcap"
EXPECTED = HERE / "cell_n12.expected.json"


def main() -> int:
    launch = load_launch_file(LAUNCH)
    sched = launch.schedule
    n = launch.cell_config.n
    via_stamps = {sched.via_sample(0, i) * sched.Ts_ns: i for i in range(n)}
    with tempfile.TemporaryDirectory() as tmp:
        run = Path(tmp) / "run"
        subprocess.run([sys.executable, "-m", "vision_rc.apps.cli", "launch", str(LAUNCH),
                        "--cycles", "1", "--out", str(run), "--quiet"], check=True)
        keep: list[tuple[str, bytes, int]] = []
        meta: dict[str, str] = {}
        expected: dict[int, dict] = {i: {"via_index": i, "cycle": 0} for i in range(n)}
        seen_once: set[str] = set()
        with open(run / "run.mcap", "rb") as f:
            reader = make_reader(f)
            for record in reader.iter_metadata():
                meta = dict(record.metadata)
            for _s, channel, message in reader.iter_messages(log_time_order=True):
                name = channel.topic.lstrip("/")
                data = message.data
                decoded = m.decode(name, data)
                stamp = getattr(decoded, "stamp_ns", None)
                if name in (m.CAMERA_INFO, m.TF, m.SCENE):
                    if name in seen_once and name != m.SCENE:
                        continue
                    seen_once.add(name)
                elif name in (m.CAMERA_RGB, m.CAMERA_DEPTH, m.TRUTH_MARKER_POSE, m.TRACKER_POSE):
                    if stamp not in via_stamps:
                        continue
                    if name == m.TRUTH_MARKER_POSE:
                        expected[via_stamps[stamp]]["task_T_marker"] = decoded.T.tolist()
                        expected[via_stamps[stamp]]["stamp_ns"] = stamp
                elif name == m.TRACKER_ERROR:
                    if decoded.cycle != 0:
                        continue
                    expected[decoded.via_index]["tracker_error"] = decoded.error.tolist()
                    expected[decoded.via_index]["accepted"] = decoded.accepted
                elif name == m.TRUTH_ERROR:
                    if decoded.cycle != 0:
                        continue
                    expected[decoded.via_index]["true_error"] = decoded.error.tolist()
                else:
                    continue
                keep.append((name, data, message.log_time))
    with open(OUT, "wb") as f:
        rec = McapRecorder(f, compression="zstd", metadata=meta)
        for name, data, log_time in keep:
            rec.write(name, data, log_time)
        rec.finish()
    rows = [expected[i] for i in range(n)]
    assert all("task_T_marker" in r and "tracker_error" in r for r in rows), rows
    true = np.array([r["true_error"] for r in rows])
    EXPECTED.write_text(json.dumps({
        "launch_file": LAUNCH.name, "n": n, "cycle": 0,
        "true_knot_pos_rms": float(np.sqrt(np.mean(np.sum(true[:, :3] ** 2, axis=1)))),
        "vias": rows}, indent=1) + "\n")
    print(f"wrote {OUT} ({OUT.stat().st_size / 1e6:.1f} MB, {len(keep)} messages) and {EXPECTED}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
