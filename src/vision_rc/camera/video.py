"""``video:PATH`` / ``video:INDEX``: a video file or a capture device through
``cv2.VideoCapture``, colour only (frames carry no depth).

Intrinsics come from ``--camera-info``; the first frame's size must match them. Device
stamps: for a file, the frame's position in it (``CAP_PROP_POS_MSEC``, or frame index /
``CAP_PROP_FPS`` where the backend gives no position); for a capture device, the host's
monotonic clock when the frame was read (OpenCV gives no device clock portably).
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np

from vision_rc.camera.source import CameraFrame, check_image_size
from vision_rc.errors import ConfigError
from vision_rc.vision.intrinsics import CameraIntrinsics

__all__ = ["VideoSource"]


class VideoSource:
    """A ``cv2.VideoCapture`` as a :class:`FrameSource` (RGB only)."""

    def __init__(self, target: str, intrinsics: CameraIntrinsics) -> None:
        self.live = target.isdigit()
        self._where = f"video:{target}"
        if not self.live and not Path(target).is_file():
            raise ConfigError(f"{self._where}: no such file; expected a video file or a "
                              "capture device index (video:0)")
        self._cap = cv2.VideoCapture(int(target) if self.live else target)
        if not self._cap.isOpened():
            self._cap.release()
            raise ConfigError(f"{self._where}: OpenCV cannot open it as a "
                              f"{'capture device' if self.live else 'video file'}")
        self.intrinsics = intrinsics
        width = int(self._cap.get(cv2.CAP_PROP_FRAME_WIDTH))
        height = int(self._cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
        if width > 0 and height > 0:
            try:
                check_image_size(intrinsics, width, height, f"{self._where} frames")
            except ConfigError:
                self._cap.release()
                raise
        fps = float(self._cap.get(cv2.CAP_PROP_FPS))
        self.fps = fps if np.isfinite(fps) and fps > 0 else 30.0
        self._closed = False

    @property
    def description(self) -> str:
        return self._where

    @property
    def has_depth(self) -> bool:
        return False

    @property
    def paced(self) -> bool:
        return self.live

    def frames(self) -> Iterator[CameraFrame]:
        index, last_ns = 0, -1
        while not self._closed:
            ok, bgr = self._cap.read()
            if not ok or bgr is None:
                return
            if self.live:
                stamp = time.monotonic_ns()
            else:
                pos_ms = float(self._cap.get(cv2.CAP_PROP_POS_MSEC))
                stamp = round(pos_ms * 1e6)
                if not np.isfinite(pos_ms) or stamp <= last_ns:
                    stamp = round(index * 1e9 / self.fps)
            last_ns = stamp
            check_image_size(self.intrinsics, bgr.shape[1], bgr.shape[0],
                             f"{self._where} frame {index}")
            rgb = np.ascontiguousarray(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), dtype=np.uint8)
            yield CameraFrame(rgb, None, self.intrinsics, stamp)
            index += 1

    def close(self) -> None:
        self._closed = True
        self._cap.release()
