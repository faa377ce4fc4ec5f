"""``images:RGB_GLOB[,depth=DEPTH_GLOB][,depth_scale=S][,fps=F]``: image files in name
order, with optional depth images paired by position in their own sorted list.

Colour images are anything ``cv2.imread`` reads. Depth images are 16-bit single-channel
(PNG, TIFF: metres = count x ``depth_scale``, default 0.001 m, the ROS ``16UC1``
millimetre convention) or 32-bit float (TIFF, EXR: metres already; ``depth_scale`` is
then not used). 0 = no return. Every image must have the camera_info's size. Device
stamps: image ``i`` is at ``i / fps`` (default 30 Hz).
"""

from __future__ import annotations

import glob
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np

from vision_rc.camera.source import CameraFrame, check_image_size
from vision_rc.errors import ConfigError
from vision_rc.vision.intrinsics import CameraIntrinsics

__all__ = ["DEFAULT_DEPTH_SCALE_M", "ImageSource"]

DEFAULT_DEPTH_SCALE_M = 0.001


def _matches(pattern: str, what: str) -> list[Path]:
    paths = sorted(Path(p) for p in glob.glob(pattern) if Path(p).is_file())
    if not paths:
        raise ConfigError(f"images: the {what} glob {pattern!r} matches no file; expected "
                          "a pattern such as rgb/*.png (relative to the working directory)")
    return paths


class ImageSource:
    """Image files (and depth images) as a :class:`FrameSource`."""

    def __init__(self, rgb_glob: str, intrinsics: CameraIntrinsics, *,
                 depth_glob: str | None = None,
                 depth_scale_m: float = DEFAULT_DEPTH_SCALE_M, fps: float = 30.0) -> None:
        self.rgb_paths = _matches(rgb_glob, "colour")
        self.depth_paths = _matches(depth_glob, "depth") if depth_glob is not None else None
        if self.depth_paths is not None and len(self.depth_paths) != len(self.rgb_paths):
            raise ConfigError(f"images: {len(self.rgb_paths)} colour images ({rgb_glob!r}) "
                              f"but {len(self.depth_paths)} depth images ({depth_glob!r}); "
                              "expected one depth image per colour image")
        if not (np.isfinite(depth_scale_m) and 0 < depth_scale_m <= 1.0):
            raise ConfigError(f"images: depth_scale={depth_scale_m}; expected metres per "
                              "count in (0, 1], e.g. 0.001 for millimetre PNGs")
        if not (np.isfinite(fps) and fps > 0):
            raise ConfigError(f"images: fps={fps}; expected a rate > 0 Hz")
        self.intrinsics = intrinsics
        self.depth_scale_m = depth_scale_m
        self.fps = fps
        self._where = f"images:{rgb_glob}"
        self._closed = False

    @property
    def description(self) -> str:
        return self._where

    @property
    def has_depth(self) -> bool:
        return self.depth_paths is not None

    @property
    def paced(self) -> bool:
        return False

    def _rgb(self, path: Path) -> np.ndarray:
        bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
        if bgr is None:
            raise ConfigError(f"images: {path} is not an image OpenCV can read")
        check_image_size(self.intrinsics, bgr.shape[1], bgr.shape[0], f"colour image {path}")
        return np.ascontiguousarray(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB))

    def _depth(self, path: Path) -> np.ndarray:
        raw = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        if raw is None:
            raise ConfigError(f"images: {path} is not an image OpenCV can read")
        if raw.ndim != 2:
            raise ConfigError(f"images: depth image {path} has {raw.shape[2]} channels; "
                              "expected one (16-bit counts or 32-bit float metres)")
        check_image_size(self.intrinsics, raw.shape[1], raw.shape[0], f"depth image {path}")
        if raw.dtype == np.uint16:
            return (raw.astype(np.float64) * self.depth_scale_m).astype(np.float32)
        if raw.dtype == np.float32:
            depth = np.where(np.isfinite(raw) & (raw > 0), raw, 0.0).astype(np.float32)
            return depth
        raise ConfigError(f"images: depth image {path} is {raw.dtype}; expected uint16 "
                          "counts of depth_scale or float32 metres")

    def frames(self) -> Iterator[CameraFrame]:
        for index, path in enumerate(self.rgb_paths):
            if self._closed:
                return
            depth = (self._depth(self.depth_paths[index]) if self.depth_paths is not None
                     else None)
            yield CameraFrame(self._rgb(path), depth, self.intrinsics,
                              round(index * 1e9 / self.fps))

    def close(self) -> None:
        self._closed = True
