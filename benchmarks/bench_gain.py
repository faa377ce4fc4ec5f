"""Per-cycle true via-point error of a workspace run and its error budget.

    vision-rc launch services/cell.toml --cycles 13 --out RUN [--entry tcp/127.0.0.1:PORT]
    python benchmarks/bench_gain.py RUN services/cell.toml [--budget C0 C1]

Reads RUN/run.mcap (``truth/error`` and ``tracker/error``). The true error is scored in
the task frame the camera defines at the time: after a ``[faults] camera_bump_at_s`` the
moved camera's (against the old one the truth carries the bump, which nothing in the cell
can tell). ``--budget C0 C1`` splits the true error of cycles C0..C1 into its persistent
part (the mean over the cycles per via-point) and its fluctuating part, and the
tracker's error (measured minus true) into its bias per via-point and its single-frame
noise; the bias is what no learning can remove (the rc drives the measured error to zero).
"""

from __future__ import annotations

import argparse
import math
from collections import defaultdict

import numpy as np
from mcap.reader import make_reader
from scipy.spatial.transform import Rotation

from vision_rc.config.calib import load_transform
from vision_rc.config.launch import load_launch_file
from vision_rc.transforms import invert, pose_error
from vision_rc.wire import messages as m


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum(x[..., :3] ** 2, axis=-1)))) * 1e3


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run")
    parser.add_argument("launch_file")
    parser.add_argument("--budget", type=int, nargs=2, metavar=("C0", "C1"))
    args = parser.parse_args()
    launch = load_launch_file(args.launch_file)
    task, cfg, f = launch.task(), launch.cell_config, launch.faults
    camera_T_task = load_transform(cfg.camera_T_task, "camera", "task")
    bump = np.eye(4)
    bump[:3, :3] = Rotation.from_rotvec(f.camera_bump_rad).as_matrix()
    bump[:3, 3] = f.camera_bump_m
    taskb_T_task = invert(invert(camera_T_task) @ bump @ camera_T_task)
    bump_ns = (None if f.camera_bump_at_s is None
               else round(f.camera_bump_at_s / cfg.Ts) * launch.schedule.Ts_ns)
    true: defaultdict[int, dict[int, np.ndarray]] = defaultdict(dict)
    meas: defaultdict[int, dict[int, np.ndarray]] = defaultdict(dict)
    topics = ["/" + m.TRUTH_ERROR, "/" + m.TRACKER_ERROR]
    with open(f"{args.run}/run.mcap", "rb") as fh:
        for _s, channel, message in make_reader(fh).iter_messages(topics=topics):
            if channel.topic.endswith(m.TRACKER_ERROR):
                pe = m.PoseError.decode(message.data)
                if pe.accepted:
                    meas[pe.cycle][pe.via_index] = pe.error
                continue
            e = m.TruthError.decode(message.data)
            error = e.error
            if bump_ns is not None and e.stamp_ns >= bump_ns:
                desired = task.task_T_marker[e.via_index]
                marker = np.eye(4)
                marker[:3, 3] = desired[:3, 3] - e.error[:3]
                marker[:3, :3] = Rotation.from_rotvec(e.error[3:]).as_matrix().T @ desired[:3, :3]
                error = pose_error(desired, taskb_T_task @ marker)
            true[e.cycle][e.via_index] = error
    print(f"{'cycle':>5s} {'true RMS mm':>11s} {'max mm':>7s} {'rot max deg':>11s}")
    for c in sorted(true):
        if len(true[c]) < cfg.n:
            continue
        E = np.array(list(true[c].values()))
        pos, rot = np.linalg.norm(E[:, :3], axis=1), np.linalg.norm(E[:, 3:], axis=1)
        print(f"{c:5d} {_rms(E):11.5f} {pos.max() * 1e3:7.4f} {math.degrees(rot.max()):11.4f}")
    if args.budget is None:
        return
    c0, c1 = args.budget
    cycles = range(c0, c1 + 1)
    T = np.array([[true[c][i] for i in range(cfg.n)] for c in cycles])
    M = np.array([[meas[c][i] for i in range(cfg.n)] for c in cycles])
    D = M - T
    noise = _rms(D - D.mean(0))
    bias = math.sqrt(max(0.0, _rms(D.mean(0)) ** 2 - noise**2 / len(cycles)))
    print(f"cycles {c0}-{c1}: true RMS {_rms(T):.4f} mm = persistent {_rms(T.mean(0)):.4f} "
          f"(+) fluctuating {_rms(T - T.mean(0)):.4f}")
    print(f"tracker (measured - true): single-frame noise {noise:.4f} mm RMS, bias per "
          f"via-point {bias:.4f} mm RMS (mean over the cycles less its noise)")


if __name__ == "__main__":
    main()
