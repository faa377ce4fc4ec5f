"""Vision tracker benchmark: accuracy by distance and tilt, flips, speed, real photos.

    .venv/bin/python benchmarks/bench_tracker.py            # full run (about 2 minutes)
    .venv/bin/python benchmarks/bench_tracker.py --quick    # smaller samples

Rendered frames come from ``vision_rc.sim.renderer.FloatingMarkerScene``: the cell's
``RGBDCamera`` (calib/camera_info.yaml, TinyRenderer, Xtion-class noise) looking at the
calib/marker.yaml marker on a free-floating visual body in front of a grey backdrop.
Ground truth is the pose the marker was placed at. Prints markdown tables (the ones in
benchmarks/RESULTS.md). Timing is single-threaded (``cv2.setNumThreads(1)``) against
OpenCV's bare ``detectMarkers`` on the same frames, in the same run.
"""

from __future__ import annotations

import argparse
import json
import time
from collections import Counter
from pathlib import Path

import cv2
import numpy as np
from scipy.spatial.transform import Rotation

from vision_rc.sim.marker_scene import FloatingMarkerScene
from vision_rc.sim.renderer import CameraIntrinsics, CameraNoise
from vision_rc.transforms import pose_error
from vision_rc.vision import (
    DetectorConfig,
    MarkerDetector,
    MarkerSpec,
    Tracker,
    TrackerConfig,
    aruco_dictionary,
    fit_marker_plane,
    load_camera,
    marker_object_points,
    marker_pose_candidates,
    resolve_flip,
    to_gray,
)
from vision_rc.vision.board import BoardSpec, estimate_board_pose

ROOT = Path(__file__).resolve().parents[1]
CALIB = ROOT / "calib"
REAL = ROOT.parent / "shared" / "testdata" / "aruco-real"


def rms(values: list[float] | np.ndarray) -> float:
    arr = np.asarray(values, dtype=float)
    return float(np.sqrt(np.mean(arr**2))) if arr.size else float("nan")


def errors(truth: np.ndarray, measured: np.ndarray) -> tuple[float, float, float]:
    """(position error m, orientation error deg, range error m) in the camera frame."""
    e = pose_error(truth, measured)
    return (float(np.linalg.norm(e[:3])), float(np.degrees(np.linalg.norm(e[3:]))),
            float(measured[2, 3] - truth[2, 3]))


def refinement_table(scene: FloatingMarkerScene, intr: CameraIntrinsics, spec: MarkerSpec,
                     n: int, rng: np.random.Generator) -> None:
    poses = [scene.random_pose(rng, rng.uniform(1.0, 1.5), rng.uniform(0, 45)) for _ in range(n)]
    frames = [scene.render(T) for T in poses]
    dictionary = spec.aruco_dictionary()
    configs = {
        "NONE": DetectorConfig(refinement="NONE"),
        "SUBPIX": DetectorConfig(refinement="SUBPIX"),
        "CONTOUR": DetectorConfig(refinement="CONTOUR"),
        "APRILTAG, no pixel-convention fix": DetectorConfig(apriltag_centre_offset_px=0.0,
                                                            edge_refinement=False),
        "APRILTAG on the whole frame (one detectMarkers call, no crop)":
            DetectorConfig(refine_on_crop=False),
        "APRILTAG, aprilTagMinWhiteBlackDiff 5 (OpenCV default)":
            DetectorConfig(apriltag_min_white_black_diff=5, edge_refinement=False),
        "APRILTAG on a crop, no edge step": DetectorConfig(edge_refinement=False),
        "APRILTAG + edge step (tracker default)": DetectorConfig(),
    }
    print(f"\n### Corner refinement on rendered frames ({n} poses, 1.0-1.5 m, tilt 0-45 deg, "
          "Xtion noise; PnP only, flip chosen by depth)\n")
    print("| refinement | corner RMS (px) | corner bias (px) | PnP position RMS (mm) | "
          "PnP orientation RMS (deg) | detected |")
    print("|---|---|---|---|---|---|")
    for name, cfg in configs.items():
        det = MarkerDetector(dictionary, cfg)
        corner_err, pos, rot = [], [], []
        found = 0
        for T, f in zip(poses, frames, strict=True):
            ds = det.detect(to_gray(f.rgb), {spec.marker_id})
            if not ds:
                continue
            found += 1
            truth_px = intr.project((T[:3, :3] @ marker_object_points(spec.side_m).T).T
                                    + T[:3, 3])
            corner_err.append(ds[0].corners - truth_px)
            cands = marker_pose_candidates(ds[0].corners, spec.side_m, intr.camera_matrix,
                                           intr.dist_coeffs)
            plane = fit_marker_plane(f.depth, intr, ds[0].corners)
            choice = resolve_flip(cands, depth_normal=None if plane is None else plane.normal,
                                  depth_normal_sigma_rad=0.0 if plane is None else float(
                                      plane.normal_sigma_rad.max()))
            p, r, _ = errors(T, cands[choice.index].camera_T_marker)
            pos.append(p)
            rot.append(r)
        ce = np.concatenate(corner_err)
        print(f"| {name} | {np.sqrt(np.mean(np.sum(ce**2, axis=1))):.3f} | "
              f"{ce.mean(axis=0)[0]:+.3f}, {ce.mean(axis=0)[1]:+.3f} | {rms(pos) * 1e3:.2f} | "
              f"{rms(rot):.3f} | {found}/{n} |")


def accuracy_table(scene: FloatingMarkerScene, spec: MarkerSpec, n: int,
                   rng: np.random.Generator, keep: list) -> None:
    fused_tracker = Tracker(TrackerConfig(marker=spec))
    # the baseline fusion without the edge fit's covariance: every corner at a fixed
    # 0.1 px, depth pixels within 1.1x the square; the same frames, for comparison
    fixed_tracker = Tracker(TrackerConfig(marker=spec, edge_covariance=False, depth_shrink=1.1))
    rgb_tracker = Tracker(TrackerConfig(marker=spec, use_depth=False))
    print(f"\n### Accuracy by distance and tilt ({n} poses per cell, random in-plane rotation "
          "and position in the central 60 % of the view, Xtion noise)\n")
    print("Camera frame. *PnP*: IPPE-square on the refined corners (flip chosen with depth). "
          "*Plane*: the depth image alone (normal angle; distance of the true marker centre "
          "from the fitted plane). *Fused*: the tracker's output. *Fixed 0.1 px*: the "
          "fusion with every corner at 0.1 px and depth within 1.1x the square (the "
          "baseline, same frames). *RGB-only*: the tracker with depth off (it refuses "
          "what it cannot disambiguate).\n")
    print("| z (m) | tilt (deg) | PnP pos RMS (mm) | PnP range RMS (mm) | PnP rot RMS (deg) | "
          "plane normal RMS (deg) | plane dist RMS (mm) | **fused pos RMS (mm)** | "
          "fused range RMS (mm) | **fused rot RMS (deg)** | fixed 0.1 px pos / rot RMS | "
          "fused refused | RGB-only accepted | RGB-only pos / rot RMS |")
    print("|" + "---|" * 14)
    all_fused, all_fixed = [], []
    stamp = 0
    for z in (1.0, 1.25, 1.5):
        for tilt in (0.0, 15.0, 30.0, 45.0):
            pnp, fused, fixed, normal_err, dist_err, rgb_only = [], [], [], [], [], []
            refused = 0
            for _ in range(n):
                T = scene.random_pose(rng, z, tilt)
                stamp += 10**9
                frame = scene.render(T, stamp_ns=stamp)
                fused_tracker.reset()
                fixed_tracker.reset()
                rgb_tracker.reset()
                res = fused_tracker.process(frame)
                old = fixed_tracker.process(frame)
                if old.accepted:
                    fixed.append(errors(T, old.camera_T_marker))
                rgb = rgb_tracker.process(frame)
                if len(keep) < 60:
                    keep.append(frame)
                if rgb.accepted:
                    rgb_only.append(errors(T, rgb.camera_T_marker))
                if not res.accepted:
                    refused += 1
                    continue
                pnp.append(errors(T, res.pnp_camera_T_marker))
                fused.append(errors(T, res.camera_T_marker))
                plane = fit_marker_plane(frame.depth, frame.intrinsics, res.corners)
                if plane is not None:
                    normal_err.append(np.degrees(np.arccos(np.clip(plane.normal @ T[:3, 2],
                                                                   -1, 1))))
                    dist_err.append(plane.normal @ T[:3, 3] - plane.offset_m)
            all_fused += fused
            all_fixed += fixed
            P, F, R = np.array(pnp), np.array(fused), np.array(rgb_only).reshape(-1, 3)
            X = np.array(fixed).reshape(-1, 3)
            print(f"| {z:.2f} | {tilt:.0f} | {rms(P[:, 0]) * 1e3:.2f} | {rms(P[:, 2]) * 1e3:.2f} | "
                  f"{rms(P[:, 1]):.3f} | {rms(normal_err):.3f} | {rms(dist_err) * 1e3:.2f} | "
                  f"**{rms(F[:, 0]) * 1e3:.2f}** | {rms(F[:, 2]) * 1e3:.2f} | "
                  f"**{rms(F[:, 1]):.3f}** | {rms(X[:, 0]) * 1e3:.2f} / {rms(X[:, 1]):.3f} | "
                  f"{refused} | {len(R)}/{n} | "
                  + (f"{rms(R[:, 0]) * 1e3:.2f} / {rms(R[:, 1]):.2f}" if len(R) else "-")
                  + " |")
    A = np.array(all_fused)
    print(f"\nAll cells together, fused: position RMS {rms(A[:, 0]) * 1e3:.3f} mm, orientation "
          f"RMS {rms(A[:, 1]):.3f} deg, worst {A[:, 0].max() * 1e3:.2f} mm / "
          f"{A[:, 1].max():.2f} deg over {len(A)} accepted frames; refusals "
          f"{dict(fused_tracker.counters)}")
    X = np.array(all_fixed)
    print(f"Fixed 0.1 px (previous fusion), same frames: position RMS {rms(X[:, 0]) * 1e3:.3f} "
          f"mm, orientation RMS {rms(X[:, 1]):.3f} deg, worst {X[:, 0].max() * 1e3:.2f} mm / "
          f"{X[:, 1].max():.2f} deg over {len(X)} accepted frames")


def flip_table(scene: FloatingMarkerScene, spec: MarkerSpec, n: int,
               rng: np.random.Generator) -> None:
    with_depth = Tracker(TrackerConfig(marker=spec))
    rgb_only = Tracker(TrackerConfig(marker=spec, use_depth=False))
    worst = {"fused": 0.0, "rgb": 0.0}
    over5 = {"fused": 0, "rgb": 0}
    wrong_branch = {"fused": 0, "rgb": 0}
    wrong_how: dict[str, list[str]] = {"fused": [], "rgb": []}
    decided: Counter[str] = Counter()
    tilts = []
    for k in range(n):
        tilt = rng.uniform(0.0, 10.0) if k % 2 else rng.uniform(0.0, 60.0)
        tilts.append(tilt)
        T = scene.random_pose(rng, rng.uniform(1.0, 1.5), tilt)
        frame = scene.render(T, stamp_ns=k * 10**9)
        for name, tracker in (("fused", with_depth), ("rgb", rgb_only)):
            res = tracker.process(frame)
            if res.accepted:
                err = errors(T, res.camera_T_marker)[1]
                worst[name] = max(worst[name], err)
                over5[name] += err > 5.0
                # a flip proper: the other IPPE solution was the one nearer the truth
                cands = marker_pose_candidates(res.corners, tracker.config.marker.side_m,
                                               frame.intrinsics.camera_matrix,
                                               frame.intrinsics.dist_coeffs)
                if len(cands) == 2:
                    chosen = int(np.argmin([errors(res.pnp_camera_T_marker,
                                                   c.camera_T_marker)[1] for c in cands]))
                    truest = int(np.argmin([errors(T, c.camera_T_marker)[1] for c in cands]))
                    sep = errors(cands[0].camera_T_marker, cands[1].camera_T_marker)[1]
                    if chosen != truest and sep > 5.0:
                        wrong_branch[name] += 1
                        wrong_how[name].append(
                            f"{res.quality.flip.decided_by} (tilt {tilt:.1f} deg, solutions "
                            f"{sep:.1f} deg apart, final error {err:.2f} deg)")
                if name == "fused":
                    decided[res.quality.flip.decided_by] += 1
    tl = np.array(tilts)
    print(f"\n### Flips: {n} rendered poses, 1.0-1.5 m, half of them within 10 deg of "
          f"fronto-parallel ({int((tl < 5).sum())} under 5 deg), tilt up to 60 deg\n")
    print("| tracker | accepted | refused (reasons) | worst orientation error (deg) | "
          "errors > 5 deg | wrong IPPE branch taken (solutions > 5 deg apart) |")
    print("|---|---|---|---|---|---|")
    for name, tracker in (("RGB-D (default)", with_depth), ("RGB only", rgb_only)):
        key = "fused" if tracker is with_depth else "rgb"
        c = tracker.counters
        reasons = {k: v for k, v in c.items() if k not in {"frames", "accepted"}}
        print(f"| {name} | {c['accepted']}/{c['frames']} | {reasons or '-'} | "
              f"{worst[key]:.2f} | {over5[key]} | {wrong_branch[key]} |")
    print(f"\nHow the RGB-D tracker chose between the two IPPE solutions: {dict(decided)}")
    for name, label in (("fused", "RGB-D"), ("rgb", "RGB only")):
        for how in wrong_how[name]:
            print(f"\n{label}, wrong branch: {how}")


def speed_table(frames: list, spec: MarkerSpec, repeats: int) -> None:
    cv2.setNumThreads(1)
    dictionary = spec.aruco_dictionary()
    grays = [to_gray(f.rgb) for f in frames]
    bare = cv2.aruco.ArucoDetector(dictionary)
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_APRILTAG
    april_full = cv2.aruco.ArucoDetector(dictionary, params)
    ours = MarkerDetector(dictionary)
    tracker = Tracker(TrackerConfig(marker=spec))
    rgb_tracker = Tracker(TrackerConfig(marker=spec, use_depth=False))

    found: dict[int, int] = {}

    def timed(fn, items) -> np.ndarray:
        out = []
        hits = 0
        for _ in range(repeats):
            for item in items:
                t0 = time.perf_counter()
                result = fn(item)
                out.append(time.perf_counter() - t0)
                hits += _found(result, spec.marker_id)
        times = np.array(out) * 1e3
        found[id(times)] = hits // repeats
        return times

    def track(tr: Tracker):
        def run(f):
            tr.reset()
            return tr.process(f)
        return run

    two_windows = cv2.aruco.DetectorParameters()
    two_windows.adaptiveThreshWinSizeMax = 13
    bare13 = cv2.aruco.ArucoDetector(dictionary, two_windows)
    rows = [
        ("OpenCV `detectMarkers`, default parameters (baseline; grey frame)",
         timed(bare.detectMarkers, grays)),
        ("OpenCV `detectMarkers`, threshold windows 3 and 13 px only (our coarse pass)",
         timed(bare13.detectMarkers, grays)),
        ("OpenCV `detectMarkers`, APRILTAG refinement on the whole frame",
         timed(april_full.detectMarkers, grays[: max(len(grays) // 4, 5)])),
        ("our detection: bare detect + APRILTAG refinement on a crop (grey frame)",
         timed(lambda g: ours.detect(g, {spec.marker_id}), grays)),
        ("tracker, RGB only: RGB->grey, detection, IPPE pose, flip (found = accepted)",
         timed(track(rgb_tracker), frames)),
        ("**tracker, RGB-D: RGB->grey, detection, pose, flip, plane fit, fusion**",
         timed(track(tracker), frames)),
    ]
    base = float(np.median(rows[0][1]))
    print(f"\n### Speed per 640x480 frame, one core ({len(frames)} rendered frames x "
          f"{repeats}; `cv2.setNumThreads(1)`)\n")
    print("| step | median (ms) | p90 (ms) | median / baseline | marker found |")
    print("|---|---|---|---|---|")
    for name, t in rows:
        med = float(np.median(t))
        n = len(t) // repeats
        print(f"| {name} | {med:.2f} | {np.percentile(t, 90):.2f} | {med / base:.2f} | "
              f"{found[id(t)]}/{n} |")


def grid_alignment_table(intr: CameraIntrinsics, spec: MarkerSpec, n: int, seed: int) -> None:
    """Tracker error against in-plane rotation at the workspace demo's view, by the
    camera's pixel-area integration factor k and with/without the detector's edge step."""
    home = np.eye(4)  # the cell at home: 1.11 m, 29 deg tilt about the camera x axis
    home[:3, :3] = Rotation.from_euler("x", 180.0 + 28.7, degrees=True).as_matrix()
    home[:3, 3] = [0.0013, -0.2508, 1.1088]
    configs = [(1, False, True), (1, True, False), (4, False, True), (2, True, False),
               (3, True, False), (4, True, True), (6, True, False)]
    angles = (0.0, 0.5, 1.0, 2.0, 3.0)
    print(f"\n### Grid alignment: in-plane rotation at the demo's view ({n} frames per row, "
          "marker at the cell's home pose +-30 mm laterally, +0-150 mm in range)\n")
    print("k = pixel-area integration on the marker (1 = TinyRenderer's point samples); "
          "errors in the camera frame; *in-plane* = rotation about the optical axis.\n")
    print("| k | edge step | noise | in-plane rot (deg) | corner RMS (px) | rot RMS (deg) | "
          "rot std x / y / in-plane (deg) | pos RMS (mm) |")
    print("|---|---|---|---|---|---|---|---|")
    for k, edges, with_clean in configs:
        for noisy in ((False, True) if with_clean else (True,)):
            rng = np.random.default_rng(seed + 5)
            noise = CameraNoise.xtion() if noisy else CameraNoise()
            tracker = Tracker(TrackerConfig(marker=spec, intrinsics=intr,
                                            detector=DetectorConfig(edge_refinement=edges)))
            with FloatingMarkerScene(intr, noise, np.random.default_rng(seed + 1),
                                     dictionary=spec.aruco_dictionary(),
                                     marker_id=spec.marker_id, side_m=spec.side_m) as scene:
                scene.camera.supersample = k
                for angle in angles:
                    rot, pos, corner = [], [], []
                    for i in range(n):
                        T = home.copy()
                        T[:3, :3] = home[:3, :3] @ Rotation.from_euler(
                            "z", angle, degrees=True).as_matrix()
                        T[:3, 3] += [rng.uniform(-0.03, 0.03), rng.uniform(-0.03, 0.03),
                                     rng.uniform(0.0, 0.15)]
                        tracker.reset()
                        res = tracker.process(scene.render(T, stamp_ns=i))
                        if not res.accepted:
                            continue
                        e = pose_error(T, res.camera_T_marker)
                        rot.append(np.degrees(e[3:]))
                        pos.append(np.linalg.norm(e[:3]))
                        truth = intr.project((T[:3, :3] @ marker_object_points(spec.side_m).T).T
                                             + T[:3, 3])
                        corner.append(np.linalg.norm(res.corners - truth, axis=1))
                    R = np.array(rot)
                    std = R.std(axis=0)
                    print(f"| {k} | {'yes' if edges else 'no'} | {'Xtion' if noisy else 'none'} "
                          f"| {angle:.1f} | {rms(np.ravel(corner)):.3f} | "
                          f"{rms(np.linalg.norm(R, axis=1)):.3f} | {std[0]:.3f} / {std[1]:.3f} "
                          f"/ {std[2]:.3f} | {rms(pos) * 1e3:.2f} |" + (
                              "" if len(R) == n else f" ({n - len(R)} refused)"))


def _reference_noise(noise: CameraNoise, rgb: np.ndarray, depth: np.ndarray,
                     rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """The camera's previous noise code (float64 normals, float64 depth): the baseline."""
    out = cv2.GaussianBlur(rgb, (0, 0), noise.blur_sigma_px)
    noisy = out.astype(np.float32) + rng.normal(0.0, noise.pixel_sigma,
                                                size=out.shape).astype(np.float32)
    out = np.clip(np.rint(noisy), 0, 255).astype(np.uint8)
    z = depth.astype(np.float64)
    z = z + rng.normal(size=z.shape) * (noise.depth_sigma_m + noise.depth_sigma_per_m2 * z * z)
    with np.errstate(divide="ignore"):
        levels = np.rint(1.0 / (noise.depth_step_per_m2 * np.where(z > 0, z, np.inf)))
    z = np.where(levels > 0, 1.0 / (noise.depth_step_per_m2 * np.maximum(levels, 1.0)), 0.0)
    z = np.where((z >= noise.min_range_m) & (z <= noise.max_range_m), z, 0.0)
    return out, z.astype(np.float32)


def camera_table(repeats: int) -> None:
    """Where RGBDCamera.render's time goes on the cell (robot at home), and the noise
    statistics of the camera's noise code against the previous one."""
    from vision_rc.config import cell as calib
    from vision_rc.sim.cell import Cell

    def best(fn) -> tuple[float, float]:
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            fn()
            times.append(time.perf_counter() - t0)
        return 1e3 * float(np.min(times)), 1e3 * float(np.median(times))

    cfg = calib.load_cell_config(calib.DEFAULT_CELL_FILE)
    with Cell(cfg, np.random.default_rng(0)) as cell:
        cell.reset(np.asarray(cfg.home, dtype=float))
        cell.render()
        cam = cell._camera  # the cell's own camera (robot, flange marker, true pose)
        noise = cam.noise
        print(f"\n### Camera cost per 640x480 frame, the cell at home ({repeats} repeats; "
              "min and median, machine shared)\n")
        print("| step | min (ms) | median (ms) |")
        print("|---|---|---|")
        rows = [("`pb.getCameraImage` 640x480, whole scene (baseline: the bare renderer)",
                 best(lambda: cam._get_image(640, 480, cam._projection)))]
        rgb, depth = cam.render_clean()
        for k in (2, 3, 4, 6):
            cam.supersample = k
            wins = cam.detail_windows()
            px = sum((w.u1 - w.u0) * (w.v1 - w.v0) for w in wins)
            rows.append((f"marker windows at k = {k}: {len(wins)} bands along the black "
                         f"square's edges, {px} px, {k * k * px} fine pixels (marker copy)",
                         best(lambda ws=wins: [cam._render_window(w, rgb.copy(), depth)
                                               for w in ws])))
        cam.supersample_region = "frame"
        cam.supersample = 4
        rows.append(("(whole frame at k = 4 in the cell's client, for comparison)",
                     best(cam.render_clean)))
        cam.supersample_region = "markers"
        cam.supersample = 4
        rng = np.random.default_rng(0)
        rows += [
            ("noise, previous code (float64 normals and depth)",
             best(lambda: _reference_noise(noise, rgb, depth, rng))),
            ("noise, `CameraNoise.apply` (int8 table draws, float32 depth in place)",
             best(lambda: noise.apply(rgb, depth, rng))),
            ("**`RGBDCamera.render`, k = 4 (render, window, depth, noise)**",
             best(cam.render)),
        ]
        cam.supersample = 1
        rows.append(("`RGBDCamera.render`, k = 1 (no window)", best(cam.render)))
        rows.append(("previous camera: point samples, previous noise code (baseline)",
                     best(lambda: _reference_noise(noise, *cam.render_clean(), rng))))
        cam.supersample = 4
        for name, (lo, med) in rows:
            print(f"| {name} | {lo:.2f} | {med:.2f} |")

    print("\n### Noise statistics, previous code vs `CameraNoise.apply` (Xtion; flat grey "
          "128 RGB, constant depth, 640x480, seed 0)\n")
    print("| z (m) | code | RGB noise mean / std (levels) | depth error mean / std (mm) | "
          "depth levels seen | no return |")
    print("|---|---|---|---|---|---|")
    grey = np.full((480, 640, 3), 128, dtype=np.uint8)
    for z in (0.8, 1.25, 2.0, 3.0):
        depth = np.full((480, 640), z, dtype=np.float32)
        for name, fn in (("previous", _reference_noise), ("apply", CameraNoise.apply)):
            out_rgb, out_z = fn(noise, grey, depth, np.random.default_rng(0))
            d = out_rgb.astype(float) - 128
            ok = out_z > 0
            dz = (out_z[ok].astype(float) - z) * 1e3
            print(f"| {z:.2f} | {name} | {d.mean():+.3f} / {d.std():.3f} | {dz.mean():+.2f} / "
                  f"{dz.std():.2f} | {len(np.unique(out_z[ok]))} | {1 - ok.mean():.4f} |")


def _found(result: object, marker_id: int) -> bool:
    """Did a detector / tracker call find the marker? (for the speed table)"""
    if isinstance(result, tuple):  # detectMarkers: (corners, ids, rejected)
        ids = result[1]
        return ids is not None and marker_id in np.asarray(ids).ravel()
    if isinstance(result, list):  # MarkerDetector.detect
        return any(d.marker_id == marker_id for d in result)
    return bool(getattr(result, "accepted", False))


def real_data_table() -> None:
    if not REAL.is_dir():
        print(f"\n(real photographs not found at {REAL}: section skipped)")
        return
    gold = json.loads((REAL / "gold_corners.json").read_text())
    print("\n### Real photographs (OpenCV tutorial images, shared/testdata/aruco-real next "
          "to the checkout)\n")
    print("| image | refinement | markers (expected) | max corner diff to gold (px) | "
          "mean diff (px) | RMS diff (px) |")
    print("|---|---|---|---|---|---|")
    for name in ("singlemarkersoriginal.jpg", "gboriginal.png", "choriginal.jpg",
                 "chocclusion_original.jpg"):
        entry = gold[name]
        dname = REAL / "tutorial_dict.yml" if "custom" in entry["dictionary"] else entry[
            "dictionary"]
        dictionary = aruco_dictionary(dname)
        gray = to_gray(cv2.imread(str(REAL / name)), bgr=True)
        expected = {int(k): np.array(v, dtype=float) for k, v in entry["markers"].items()}
        for ref in ("NONE", "APRILTAG"):
            # NONE with OpenCV's default parameters (the gold's condition); APRILTAG as
            # the tracker runs it
            cfg = (DetectorConfig(refinement="NONE", adaptive_window_max=None) if ref == "NONE"
                   else DetectorConfig())
            detector = MarkerDetector(dictionary, cfg)
            found = {d.marker_id: d.corners for d in detector.detect(gray)}
            diff = np.concatenate([found[k] - v for k, v in expected.items() if k in found])
            print(f"| {name} | {ref} | {len(found)} ({len(expected)}) | "
                  f"{np.abs(diff).max():.2f} | {diff.mean():+.3f} | {rms(diff):.3f} |")
    camera = load_camera(REAL / "tutorial_camera_charuco.yml")
    spec = BoardSpec("charuco", (5, 7), marker_m=0.02, square_m=0.04)
    board = spec.board()
    centres = {int(i): np.asarray(c).reshape(4, 3).mean(axis=0)
               for i, c in zip(board.getIds(), board.getObjPoints(), strict=True)}
    detector = MarkerDetector(aruco_dictionary("DICT_6X6_250"))
    print("\n| image | ChArUco corners | board reprojection RMS (px) | range (m) | markers | "
          "worst single-marker position vs board (% of range) | single-marker flips "
          "(normal > 10 deg off the board's) |")
    print("|---|---|---|---|---|---|---|")
    for name in ("choriginal.jpg", "chocclusion_original.jpg", "img_00.jpg", "img_02.jpg",
                 "img_03.jpg"):
        image = cv2.imread(str(REAL / name))
        pose = estimate_board_pose(image, spec, camera)
        if pose is None:
            print(f"| {name} | board not found | | | | | |")
            continue
        rel, flips = [], 0
        found = detector.detect(to_gray(image, bgr=True))
        for det in found:
            best = marker_pose_candidates(det.corners, 0.02, camera.camera_matrix,
                                          camera.dist_coeffs)[0]
            p = (pose.camera_T_board @ np.r_[centres[det.marker_id], 1.0])[:3]
            rel.append(np.linalg.norm(best.camera_T_marker[:3, 3] - p) / np.linalg.norm(p))
            flips += best.camera_T_marker[:3, 2] @ -pose.camera_T_board[:3, 2] < np.cos(
                np.radians(10))
        print(f"| {name} | {pose.n_points} | {pose.reprojection_px:.3f} | "
              f"{np.linalg.norm(pose.camera_T_board[:3, 3]):.3f} | {len(found)} | "
              f"{max(rel) * 100:.2f} | {flips} |")


def facing_table(scene: FloatingMarkerScene, spec: MarkerSpec, n: int,
                 rng: np.random.Generator) -> None:
    """The marker facing the camera as the workspace main job holds it (1.2-1.3 m, tilt
    within 1.2 deg): PnP knows little of the tilt there, so the orientation is the depth
    plane's. The tracker's edge-fit fusion against the fixed 0.1 px corner noise, same
    frames."""
    poses = []
    for _ in range(n):
        truth = np.eye(4)
        truth[:3, :3] = Rotation.from_euler("xyz", [180 + rng.uniform(-1.2, 1.2),
                                                    rng.uniform(-1.2, 1.2), rng.uniform(-3, 3)],
                                            degrees=True).as_matrix()
        truth[:3, 3] = [rng.uniform(-0.15, 0.15), rng.uniform(-0.1, 0.1), rng.uniform(1.2, 1.3)]
        poses.append(truth)
    frames = [scene.render(T, stamp_ns=k * 10**9) for k, T in enumerate(poses)]
    print(f"\n### Facing the camera as in the main job ({n} frames, 1.2-1.3 m, tilt within "
          f"1.2 deg, Xtion noise)\n")
    print("| fusion | accepted | pos RMS (mm) | rot RMS (deg) | rot max (deg) |")
    print("|---|---|---|---|---|")
    for name, config in (("corners weighed by their edge fit (tracker default)",
                          TrackerConfig(marker=spec)),
                         ("fixed corner noise 0.1 px (baseline)",
                          TrackerConfig(marker=spec, edge_covariance=False))):
        tracker = Tracker(config)
        pos, rot = [], []
        for truth, frame in zip(poses, frames, strict=True):
            tracker.reset()
            result = tracker.process(frame)
            if result.accepted and result.camera_T_marker is not None:
                p, r, _ = errors(truth, result.camera_T_marker)
                pos.append(p)
                rot.append(r)
        print(f"| {name} | {len(rot)}/{n} | {rms(pos) * 1e3:.3f} | {rms(rot):.3f} | "
              f"{max(rot, default=float('nan')):.3f} |")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="small samples (a smoke run)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--marker-side", type=float, metavar="M",
                        help="override calib/marker.yaml's side_m (marker-size study)")
    parser.add_argument("--skip", nargs="*", default=[],
                        choices=["refinement", "accuracy", "flips", "facing", "speed", "real",
                                 "grid", "camera"],
                        help="sections to leave out")
    args = parser.parse_args()
    n_cell, n_flip, n_ref, repeats = (6, 100, 20, 1) if args.quick else (25, 1000, 60, 3)
    cv2.setNumThreads(1)
    intr = CameraIntrinsics.from_camera_info(CALIB / "camera_info.yaml")
    spec = MarkerSpec.from_yaml(CALIB / "marker.yaml")
    if args.marker_side is not None:
        spec = MarkerSpec(spec.dictionary, spec.marker_id, args.marker_side)
    rng = np.random.default_rng(args.seed)
    t0 = time.perf_counter()
    print(f"camera {intr.width}x{intr.height} f={intr.fx:.0f} px, marker {spec.dictionary} "
          f"id {spec.marker_id} side {spec.side_m * 1e3:.0f} mm, noise {CameraNoise.xtion()}")
    with FloatingMarkerScene(intr, CameraNoise.xtion(), np.random.default_rng(args.seed + 1),
                             dictionary=spec.aruco_dictionary(), marker_id=spec.marker_id,
                             side_m=spec.side_m) as scene:
        if "refinement" not in args.skip:
            refinement_table(scene, intr, spec, n_ref, rng)
        keep: list = []
        if "accuracy" not in args.skip:
            accuracy_table(scene, spec, n_cell, rng, keep)
        if "flips" not in args.skip:
            flip_table(scene, spec, n_flip, rng)
        if "facing" not in args.skip:
            facing_table(scene, spec, 10 if args.quick else 40, rng)
        if "speed" not in args.skip:
            if not keep:
                keep = [scene.render(scene.random_pose(rng, rng.uniform(1.0, 1.5),
                                                       rng.uniform(0, 45))) for _ in range(60)]
            speed_table(keep, spec, repeats)
    if "grid" not in args.skip:
        grid_alignment_table(intr, spec, 4 if args.quick else 12, args.seed)
    if "camera" not in args.skip:
        camera_table(5 if args.quick else 30)
    if "real" not in args.skip:
        real_data_table()
    print(f"\n(total {time.perf_counter() - t0:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
