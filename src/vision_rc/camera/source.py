"""What every camera source yields: :class:`CameraFrame`, and the :class:`FrameSource`
protocol the camera service drives.

A frame's ``device_stamp_ns`` is on the source's own clock (a RealSense's hardware
clock, a video file's position, an image's index times the frame period); the service
maps it to the cell's clock with :class:`~vision_rc.camera.clock.ClockMap`.
"""

from __future__ import annotations

import enum
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from vision_rc.errors import ConfigError, ShapeError
from vision_rc.vision.intrinsics import CameraIntrinsics, load_camera

__all__ = ["CameraFrame", "FrameSource", "SourceKind", "check_image_size",
           "load_camera_info"]


class SourceKind(enum.StrEnum):
    """The kinds of ``--source`` (the text before the first ``:``)."""

    REALSENSE = "realsense"
    REALSENSE_FILE = "realsense-file"
    VIDEO = "video"
    IMAGES = "images"


@dataclass(frozen=True)
class CameraFrame:
    """One frame: ``rgb`` (H, W, 3) uint8, ``depth_m`` (H, W) float32 metres aligned to
    the colour image (0 = no return) or None for an RGB-only source, the ``intrinsics``
    of the colour image and the ``device_stamp_ns`` on the source's clock."""

    rgb: NDArray[np.uint8]
    depth_m: NDArray[np.float32] | None
    intrinsics: CameraIntrinsics
    device_stamp_ns: int

    def __post_init__(self) -> None:
        h, w = self.intrinsics.height, self.intrinsics.width
        if self.rgb.shape != (h, w, 3) or self.rgb.dtype != np.uint8:
            raise ShapeError(f"rgb must be uint8 of shape {(h, w, 3)} (the intrinsics' "
                             f"size), got {self.rgb.dtype} {self.rgb.shape}")
        if self.depth_m is not None and (self.depth_m.shape != (h, w)
                                         or self.depth_m.dtype != np.float32):
            raise ShapeError(f"depth must be float32 metres of shape {(h, w)} (aligned to "
                             f"the colour image), got {self.depth_m.dtype} "
                             f"{self.depth_m.shape}")


class FrameSource(Protocol):
    """A camera: ``frames()`` yields frames until the source ends (a file) or ``close()``
    is called (a live camera). ``has_depth`` says whether frames carry depth;
    ``paced`` whether the source itself runs at the camera's rate (a live device) or
    hands out recorded frames as fast as they are asked for (files)."""

    @property
    def description(self) -> str: ...

    @property
    def has_depth(self) -> bool: ...

    @property
    def paced(self) -> bool: ...

    def frames(self) -> Iterator[CameraFrame]: ...

    def close(self) -> None: ...


def load_camera_info(path: str | None, kind: SourceKind) -> CameraIntrinsics:
    """The intrinsics of a video or image source from ``--camera-info PATH`` (ROS
    ``camera_info`` YAML, the calib/camera_info.yaml layout, or OpenCV FileStorage)."""
    if path is None:
        raise ConfigError(f"a {kind.value}: source needs --camera-info PATH (a ROS "
                          "camera_info YAML like calib/camera_info.yaml): frames without "
                          "intrinsics cannot be measured")
    return load_camera(path)


def check_image_size(intrinsics: CameraIntrinsics, width: int, height: int,
                     what: str) -> None:
    """Refuse frames whose size is not the camera_info's."""
    if (width, height) != (intrinsics.width, intrinsics.height):
        raise ConfigError(f"{what} is {width}x{height} but the camera_info "
                          f"({intrinsics.name}) is for {intrinsics.width}x"
                          f"{intrinsics.height}; give the camera_info of the camera that "
                          "took these frames")
