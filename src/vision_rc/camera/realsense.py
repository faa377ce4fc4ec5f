"""``realsense`` / ``realsense:SERIAL`` / ``realsense-file:PATH``: an Intel RealSense
through ``pyrealsense2``, live or played back from a recording.

Both go through one ``rs.pipeline``: a live device is picked by serial number
(``rs.config.enable_device``), a recording by ``rs.config.enable_device_from_file``
(played frame by frame, not in real time, so none is dropped). From the pipeline's
profile: the colour stream's intrinsics, the depth sensor's depth scale
(``get_depth_scale()``, metres per z16 count). Depth is aligned to the colour image
with the SDK's ``rs.align(rs.stream.color)``, then scaled to metres (float32, 0 = no
return), so depth pixel ``(v, u)`` is the range at colour pixel ``(v, u)``.

One frame per colour frame: a frameset whose colour frame is not newer than the last one
given out (the pipeline's syncer repeats one while it waits for the other stream) is
skipped, and so is
one whose depth is more than half a frame period from its colour (counted in
``unpaired``). A frame's device stamp is its colour timestamp (ms on the device's
clock: the hardware clock, or the SDK's global time when the device has it).
"""

from __future__ import annotations

import contextlib
import logging
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from vision_rc.camera.source import CameraFrame, check_image_size
from vision_rc.errors import ConfigError, FaultError
from vision_rc.vision.intrinsics import CameraIntrinsics

__all__ = ["RealSenseSource", "intrinsics_from_rs"]

log = logging.getLogger(__name__)

#: a live camera that sends nothing for this long is a fault (s)
LIVE_TIMEOUT_S = 5.0
#: how long a recording may take to hand out its next frame before it counts as ended (ms)
FILE_WAIT_MS = 2000


def _import_rs() -> Any:
    try:
        import pyrealsense2 as rs
    except ImportError as exc:
        raise ConfigError(f"a realsense source needs pyrealsense2 (pip install pyrealsense2; "
                          f"on Linux it needs the system's libusb-1.0-0): {exc}") from exc
    return rs


def intrinsics_from_rs(rs: Any, intr: Any, name: str) -> CameraIntrinsics:
    """A stream profile's ``rs.intrinsics`` as :class:`CameraIntrinsics` (pixel centres at
    integers in both). Brown-Conrady coefficients are OpenCV's plumb_bob
    ``[k1, k2, p1, p2, k3]``; another model is taken only with zero coefficients."""
    coeffs = tuple(float(c) for c in intr.coeffs)
    plumb = intr.model in (rs.distortion.brown_conrady, rs.distortion.none)
    if not plumb and any(coeffs):
        raise ConfigError(f"{name}: the colour stream's distortion model {intr.model} with "
                          f"coefficients {coeffs} has no OpenCV equivalent here; give the "
                          "camera's calibration with --camera-info PATH")
    return CameraIntrinsics(int(intr.width), int(intr.height), float(intr.fx),
                            float(intr.fy), float(intr.ppx), float(intr.ppy),
                            distortion=coeffs[:5] if plumb else (0.0,) * 5, name=name)


_TO_RGB = {"bgr8": cv2.COLOR_BGR2RGB, "rgba8": cv2.COLOR_RGBA2RGB,
           "bgra8": cv2.COLOR_BGRA2RGB, "yuyv": cv2.COLOR_YUV2RGB_YUY2}


class RealSenseSource:
    """A RealSense pipeline (live device or recording) as a :class:`FrameSource`."""

    def __init__(self, *, serial: str | None = None, file: str | Path | None = None,
                 intrinsics: CameraIntrinsics | None = None) -> None:
        rs = self._rs = _import_rs()
        self.unpaired = 0
        self._closed = False
        self._file = Path(file) if file is not None else None
        if self._file is not None and not self._file.is_file():
            raise ConfigError(f"realsense-file:{self._file}: no such file; expected a "
                              "RealSense recording (.bag or .db3)")
        config = rs.config()
        if self._file is not None:
            config.enable_device_from_file(str(self._file), repeat_playback=False)
            where = f"realsense-file:{self._file}"
        else:
            if serial:
                config.enable_device(serial)
            config.enable_stream(rs.stream.depth)
            config.enable_stream(rs.stream.color, rs.format.rgb8)
            where = f"realsense:{serial}" if serial else "realsense"
        self._where = where
        self._pipeline = rs.pipeline()
        try:
            playback = None
            if self._file is not None:
                # frame by frame from the first: the playback device the pipeline will
                # start is resolved first, told not to run in real time, and paused until
                # the pipeline has started all its sensors (a playback reads as soon as
                # one sensor starts, and a frame of a sensor not yet started is lost --
                # the pipeline then never gets the first frameset)
                resolved = config.resolve(rs.pipeline_wrapper(self._pipeline))
                playback = resolved.get_device().as_playback()
                playback.set_real_time(False)
                playback.pause()
            profile = self._pipeline.start(config)
            if playback is not None:
                profile.get_device().as_playback().resume()
        except RuntimeError as exc:
            raise ConfigError(f"{where}: the RealSense pipeline does not start ({exc}); "
                              "expected a connected camera with depth and colour streams, "
                              "or a readable recording of both") from exc
        try:
            self._setup(profile, intrinsics)
        except Exception:
            self._pipeline.stop()
            raise

    def _setup(self, profile: Any, intrinsics: CameraIntrinsics | None) -> None:
        rs = self._rs
        device = profile.get_device()
        self._playback = device.as_playback() if self._file is not None else None
        kinds = {s.stream_type() for s in profile.get_streams()}
        if not {rs.stream.depth, rs.stream.color} <= kinds:
            raise ConfigError(f"{self._where}: streams {sorted(str(k) for k in kinds)}; "
                              "expected both depth and color")
        self.serial = (device.get_info(rs.camera_info.serial_number)
                       if device.supports(rs.camera_info.serial_number) else "")
        try:
            self.depth_scale_m = float(device.first_depth_sensor().get_depth_scale())
        except RuntimeError as exc:
            raise ConfigError(f"{self._where}: no depth scale on the device ({exc})") from exc
        if not 0 < self.depth_scale_m <= 0.01:
            raise ConfigError(f"{self._where}: depth scale {self.depth_scale_m} m per count; "
                              "expected (0, 0.01]")
        color = profile.get_stream(rs.stream.color).as_video_stream_profile()
        self.color_fps = float(color.fps())
        sdk = intrinsics_from_rs(rs, color.get_intrinsics(), self._where)
        if intrinsics is not None:
            check_image_size(intrinsics, sdk.width, sdk.height, f"{self._where} colour stream")
        self.intrinsics = intrinsics or sdk
        self.color_format = str(color.format()).removeprefix("format.")
        if self.color_format != "rgb8" and self.color_format not in _TO_RGB:
            raise ConfigError(f"{self._where}: colour format {self.color_format}; expected "
                              f"rgb8, {', '.join(_TO_RGB)}")
        self._align = rs.align(rs.stream.color)
        log.info("%s: serial %s, colour %dx%d %s @ %g fps, depth scale %g m", self._where,
                 self.serial or "?", sdk.width, sdk.height, self.color_format,
                 self.color_fps, self.depth_scale_m)

    @property
    def description(self) -> str:
        return self._where

    @property
    def has_depth(self) -> bool:
        return True

    @property
    def paced(self) -> bool:
        return self._file is None

    def _rgb(self, color: Any) -> np.ndarray:
        pixels = np.asanyarray(color.get_data())
        code = _TO_RGB.get(self.color_format)
        # a copy: the SDK's frame goes back to its pool (a live camera drops frames while
        # its pool is held)
        return np.array(pixels if code is None else cv2.cvtColor(pixels, code), copy=True)

    def frames(self) -> Iterator[CameraFrame]:
        half_period_ms = 500.0 / self.color_fps if self.color_fps > 0 else 1e9
        last_color_ms: float | None = None
        waited_ms, wait_ms = 0, 100
        limit_ms = FILE_WAIT_MS if self._file is not None else 1000 * LIVE_TIMEOUT_S
        while not self._closed:
            ok, frames = self._pipeline.try_wait_for_frames(wait_ms)
            if not ok:
                if self._playback is not None and \
                        self._playback.current_status() == self._rs.playback_status.stopped:
                    return  # the recording has ended
                waited_ms += wait_ms
                if waited_ms < limit_ms:
                    continue
                if self._file is not None:
                    return
                raise FaultError(f"{self._where}: no frames for {LIVE_TIMEOUT_S:.0f} s")
            waited_ms = 0
            aligned = self._align.process(frames)
            color, depth = aligned.get_color_frame(), aligned.get_depth_frame()
            if not color or not depth:
                self.unpaired += 1
                continue
            color_ms = float(color.get_timestamp())
            if last_color_ms is not None and color_ms <= last_color_ms:
                continue  # given out already (the syncer repeats it while it waits)
            if abs(depth.get_timestamp() - color.get_timestamp()) > half_period_ms:
                self.unpaired += 1
                continue
            last_color_ms = color_ms
            z16 = np.asanyarray(depth.get_data())
            depth_m = (z16.astype(np.float32) * np.float32(self.depth_scale_m))
            yield CameraFrame(self._rgb(color), depth_m, self.intrinsics,
                              round(color.get_timestamp() * 1e6))

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            with contextlib.suppress(RuntimeError):
                self._pipeline.stop()
