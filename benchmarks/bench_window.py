"""The tracker's error at the main job's via-points: one frame against a window of frames.

    .venv/bin/python benchmarks/bench_window.py [--seeds 4] [--frames 5]

The marker is rendered (``FloatingMarkerScene``: the cell's camera model, Xtion-class
noise) where the main job's desired path holds it -- at each of the 60 via-points of
services/cell.toml and at the instants a 30 Hz camera would add around them, 33 ms
apart -- once per noise seed. Each frame's error against its own true pose is split into
what stays the same over the seeds (the **bias** at that via-point: rendering and depth
quantization are functions of the pose) and what does not (the **noise**). The window
fuses its frames as the tracker does (``fuse_window``). What the table shows is why
``[tracker] via_window_ms`` helps beyond averaging the noise: between the frames the
marker moves about a pixel, so their biases differ and partly average out too.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from vision_rc.config.launch import load_launch_file
from vision_rc.sim.marker_scene import FloatingMarkerScene
from vision_rc.sim.renderer import CameraNoise
from vision_rc.task.desired import DesiredPath
from vision_rc.task.via_frames import fuse_window
from vision_rc.transforms import invert, pose_error
from vision_rc.vision import MarkerSpec, Tracker, TrackerConfig
from vision_rc.vision.intrinsics import CameraIntrinsics

ROOT = Path(__file__).resolve().parents[1]
PERIOD_S = 1.0 / 30.0


def _rms_mm(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum(x[..., :3] ** 2, axis=-1)))) * 1e3


def _rms_deg(x: np.ndarray) -> float:
    return float(np.degrees(np.sqrt(np.mean(np.sum(x[..., 3:] ** 2, axis=-1)))))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=4, help="noise seeds per pose")
    parser.add_argument("--frames", type=int, default=5, help="the widest window (odd)")
    args = parser.parse_args()
    launch = load_launch_file(ROOT / "services" / "cell.toml")
    task, cfg, schedule = launch.task(), launch.cell_config, launch.schedule
    desired = DesiredPath(task.base_vectors, cfg.degree, cfg.N)
    camera_T_base = invert(task.base_T_camera)
    half = args.frames // 2
    offsets_s = np.arange(-half, half + 1) * PERIOD_S
    knot_s = schedule.knot_ns * 1e-9
    spec = MarkerSpec.from_yaml(cfg.marker)
    intr = CameraIntrinsics.from_camera_info(cfg.camera_info)
    # errors[seed, via, frame] (camera frame, m and rad)
    errors = np.full((args.seeds, cfg.n, offsets_s.size, 6), np.nan)
    rng = np.random.default_rng(0)
    with FloatingMarkerScene(intr, CameraNoise.xtion(), rng, dictionary=spec.aruco_dictionary(),
                             marker_id=spec.marker_id, side_m=spec.side_m) as scene:
        tracker = Tracker(TrackerConfig(marker=spec))
        for seed in range(args.seeds):
            for via in range(cfg.n):
                for k, offset in enumerate(offsets_s):
                    truth = camera_T_base @ task.pose_from_vector(
                        desired.at_via(via, offset / knot_s))
                    tracker.reset()
                    result = tracker.process(scene.render(truth, stamp_ns=1))
                    if not result.accepted or result.camera_T_marker is None:
                        raise SystemExit(f"seed {seed} via {via} frame {k}: refused "
                                         f"({result.reason})")
                    errors[seed, via, k] = pose_error(truth, result.camera_T_marker)
    speed = np.linalg.norm(np.diff(task.base_vectors[:, :3], axis=0), axis=1).mean() / knot_s
    print(f"{cfg.n} via-points x {args.seeds} seeds; the marker moves {speed * 1e3:.0f} mm/s "
          f"({speed * PERIOD_S * 1e3:.1f} mm between two 30 Hz frames)\n")
    print("| frames fused | window | noise mm RMS | noise ° RMS | bias mm RMS | bias ° RMS |")
    print("|---|---|---|---|---|---|")
    for width in range(1, args.frames + 1, 2):
        sel = slice(half - width // 2, half + width // 2 + 1)
        fused = np.array([[fuse_window(offsets_s[sel], errors[s, v, sel])
                           for v in range(cfg.n)] for s in range(args.seeds)])
        bias = fused.mean(axis=0)
        noise = fused - bias
        # the mean over the seeds still holds noise / sqrt(seeds): take it out
        b_mm = np.sqrt(max(0.0, _rms_mm(bias) ** 2 - _rms_mm(noise) ** 2 / (args.seeds - 1)))
        b_deg = np.sqrt(max(0.0, _rms_deg(bias) ** 2 - _rms_deg(noise) ** 2 / (args.seeds - 1)))
        print(f"| {width} | ±{1e3 * PERIOD_S * (width // 2):.0f} ms | {_rms_mm(noise):.4f} | "
              f"{_rms_deg(noise):.4f} | {b_mm:.4f} | {b_deg:.4f} |")


if __name__ == "__main__":
    main()
