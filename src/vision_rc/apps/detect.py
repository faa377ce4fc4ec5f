"""``vision-rc detect IMAGE... [--dictionary NAME] [--camera YAML --marker-length M]
[--depth FILE] [--json]``: ArUco detections per image.

A line per image and one per marker on stdout; with ``--json`` one JSON object instead
(``{"images": [{"image", "width", "height", "markers": [...]}]}``).

Each marker: ``id`` and ``corners`` (four [x, y] in detectMarkers order: top-left,
top-right, bottom-right, bottom-left of the marker as printed). With ``--camera`` and
``--marker-length`` also ``camera_T_marker`` (4x4, OpenCV marker frame: centre, x
right, y up, z out of the face) and ``reprojection_px``; with ``--depth`` (one depth
image per colour image, registered to it) the pose is fused with the marker plane
fitted in the depth image. ``--camera`` and ``--marker-length`` go together (a pose
needs both). ``--camera`` reads ROS ``camera_info`` YAML or OpenCV
FileStorage YAML (``camera_matrix``, ``distortion_coefficients``); ``--dictionary`` is a
predefined name (``DICT_6X6_250``) or a FileStorage dictionary YAML.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from vision_rc.apps.cli import describe
from vision_rc.errors import ConfigError, DecodeError, VisionRCError
from vision_rc.vision.depth import fit_marker_plane, fuse_pose
from vision_rc.vision.detect import REFINEMENTS, DetectorConfig, MarkerDetector, to_gray
from vision_rc.vision.intrinsics import CameraIntrinsics, load_camera
from vision_rc.vision.markers import aruco_dictionary
from vision_rc.vision.pose import marker_pose_candidates, resolve_flip

__all__ = ["detect_image", "format_text", "load_depth", "main"]


def load_depth(path: str | Path, scale_m: float | None = None) -> NDArray[np.float32]:
    """A depth image in metres: ``.npy`` or any image OpenCV reads unchanged.

    Integer images are taken as millimetres (OpenNI/ROS 16UC1), float ones as metres,
    unless ``scale_m`` (metres per stored unit) says otherwise. 0 means no return.
    """
    p = Path(path)
    if p.suffix == ".npy":
        try:
            raw = np.load(p)
        except (OSError, ValueError) as exc:
            raise DecodeError(f"depth file {p}: cannot load it as .npy ({exc})") from exc
    else:
        raw = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
        if raw is None:
            raise DecodeError(f"depth file {p}: OpenCV cannot read it (expected a 16-bit "
                              "PNG in mm, a float TIFF/EXR in m, or a .npy)")
    if raw.ndim != 2:
        raise DecodeError(f"depth file {p}: expected one channel (H, W), got shape {raw.shape}")
    if scale_m is None:
        scale_m = 1e-3 if np.issubdtype(raw.dtype, np.integer) else 1.0
    depth = raw.astype(np.float64) * scale_m
    depth[~np.isfinite(depth) | (depth < 0)] = 0.0
    return np.asarray(depth, dtype=np.float32)


def _as_list(T: NDArray[np.float64]) -> list[list[float]]:
    return [[float(x) for x in row] for row in T]


def detect_image(image: NDArray[Any], detector: MarkerDetector,
                 camera: CameraIntrinsics | None = None, marker_length_m: float | None = None,
                 depth: NDArray[np.float32] | None = None) -> list[dict[str, Any]]:
    """Detections of one BGR (OpenCV-loaded) or grey image as JSON-ready dicts."""
    gray = to_gray(image, bgr=True)
    out = []
    for det in sorted(detector.detect(gray), key=lambda d: d.marker_id):
        item: dict[str, Any] = {"id": det.marker_id,
                                "corners": [[float(x), float(y)] for x, y in det.corners]}
        if camera is not None and marker_length_m is not None:
            candidates = marker_pose_candidates(det.corners, marker_length_m,
                                                camera.camera_matrix, camera.dist_coeffs)
            if candidates:
                plane = None
                if depth is not None:
                    plane = fit_marker_plane(depth, camera, det.corners)
                flip = resolve_flip(
                    candidates, depth_normal=None if plane is None else plane.normal,
                    depth_normal_sigma_rad=0.0 if plane is None else float(
                        plane.normal_sigma_rad.max()))
                chosen = candidates[flip.index]
                T = chosen.camera_T_marker
                if plane is not None:
                    T = fuse_pose(T, det.corners, marker_length_m, camera, plane,
                                  corner_sigma_px=0.1).camera_T_marker
                item["camera_T_marker"] = _as_list(T)
                item["reprojection_px"] = float(chosen.reprojection_px)
                item["flip"] = flip.decided_by
                item["depth_fused"] = plane is not None
                if plane is not None:
                    item["depth_points"] = plane.n_points
        out.append(item)
    return out


def format_text(results: list[dict[str, Any]]) -> str:
    """The human-readable form of ``{"images": results}``: a line per image, one per
    marker (its corners; the pose's translation, reprojection and depth fusion if any)."""
    lines = []
    for image in results:
        markers = image["markers"]
        lines.append(f"{image['image']} ({image['width']}x{image['height']}): "
                     f"{len(markers)} marker(s)")
        for m in markers:
            corners = " ".join(f"({x:.1f}, {y:.1f})" for x, y in m["corners"])
            text = f"  id {m['id']}: corners {corners}"
            if "camera_T_marker" in m:
                t = [row[3] for row in m["camera_T_marker"][:3]]
                text += (f"; camera_T_marker t = [{t[0]:.4f}, {t[1]:.4f}, {t[2]:.4f}] m, "
                         f"reprojection {m['reprojection_px']:.3f} px")
                if m.get("depth_fused"):
                    text += f", depth fused ({m['depth_points']} points)"
            lines.append(text)
    return "\n".join(lines)


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="vision-rc detect", description=describe(__doc__))
    p.add_argument("images", nargs="+", metavar="IMAGE", help="image files (any OpenCV format)")
    p.add_argument("--dictionary", default="DICT_6X6_250",
                   help="predefined dictionary name or FileStorage YAML (default DICT_6X6_250)")
    p.add_argument("--camera", metavar="YAML",
                   help="intrinsics: ROS camera_info YAML or OpenCV FileStorage YAML")
    p.add_argument("--marker-length", type=float, metavar="M",
                   help="side of the black square in metres (needed for poses)")
    p.add_argument("--depth", action="append", metavar="FILE", default=[],
                   help="registered depth image for each IMAGE, in order (16-bit mm or float m)")
    p.add_argument("--depth-scale", type=float, metavar="M_PER_UNIT",
                   help="metres per stored depth unit (default: mm for integer, m for float)")
    p.add_argument("--refinement", choices=sorted(REFINEMENTS), default="APRILTAG",
                   help="corner refinement (default APRILTAG, the most accurate on renders; "
                        "NONE = OpenCV's default detector parameters)")
    p.add_argument("--json", action="store_true",
                   help="print one JSON object (the detections of every image) instead of text")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = _parser().parse_args(list(sys.argv[1:] if argv is None else argv))
    try:
        if args.marker_length is not None and not args.marker_length > 0:
            raise ConfigError(f"--marker-length must be a positive length in m, got "
                              f"{args.marker_length}")
        if (args.camera is None) != (args.marker_length is None):
            given, needed = (("--camera", "--marker-length") if args.marker_length is None
                             else ("--marker-length", "--camera"))
            raise ConfigError(f"{given} needs {needed}: a marker pose needs the intrinsics "
                              "and the marker side; give both, or neither for corners only")
        if args.depth and len(args.depth) != len(args.images):
            raise ConfigError(f"--depth needs one file per image: {len(args.images)} images, "
                              f"{len(args.depth)} depth files")
        if args.depth and (args.camera is None or args.marker_length is None):
            raise ConfigError("--depth needs --camera and --marker-length (it fuses a pose)")
        dictionary = aruco_dictionary(args.dictionary)
        camera = load_camera(args.camera) if args.camera else None
        # a general tool for any image: OpenCV's default thresholding windows
        detector = MarkerDetector(dictionary, DetectorConfig(refinement=args.refinement,
                                                             adaptive_window_max=None))
        results = []
        for k, name in enumerate(args.images):
            image = cv2.imread(name, cv2.IMREAD_COLOR) if Path(name).is_file() else None
            if image is None:
                raise DecodeError(f"image {name}: OpenCV cannot read it (missing or not an "
                                  "image)")
            if camera is not None and image.shape[:2] != (camera.height, camera.width):
                raise ConfigError(f"image {name} is {image.shape[1]}x{image.shape[0]} but the "
                                  f"camera file is for {camera.width}x{camera.height}")
            depth = load_depth(args.depth[k], args.depth_scale) if args.depth else None
            if depth is not None and depth.shape != image.shape[:2]:
                raise ConfigError(f"depth {args.depth[k]} is {depth.shape[::-1]} but image "
                                  f"{name} is {image.shape[1::-1]}")
            results.append({"image": name, "width": int(image.shape[1]),
                            "height": int(image.shape[0]),
                            "markers": detect_image(image, detector, camera,
                                                    args.marker_length, depth)})
    except (VisionRCError, OSError) as exc:
        print(f"vision-rc detect: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps({"images": results}, allow_nan=False))
    else:
        print(format_text(results))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
