"""Write RGB-D frames into a RealSense recording, through the SDK's own recorder.

:func:`write_recording` makes a ``pyrealsense2`` software device with a depth sensor
(``z16``, the given depth unit as its read-only ``depth_units`` option, so
``get_depth_scale()`` on playback returns it) and a colour sensor (``rgb8``), both with
the frames' intrinsics and an identity depth -> colour extrinsic, records it with
``rs.recorder`` and feeds it the frames with ``on_video_frame``. The file plays back
through ``rs.pipeline`` with ``rs.config.enable_device_from_file`` like one recorded from
a camera, so ``--source realsense-file:PATH`` can be tested with the real SDK and no
hardware, and rendered or recorded frames of the cell can be handed to RealSense tools.

librealsense 2.59 and later record ROS 2 bags (the file name must end in ``.db3``);
earlier versions write ROS 1 ``.bag`` files. Both play back.
"""

from __future__ import annotations

import gc
import time
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np

from vision_rc.camera.source import CameraFrame
from vision_rc.errors import ConfigError
from vision_rc.vision.intrinsics import CameraIntrinsics

__all__ = ["DEPTH_UNIT_M", "write_recording"]

#: a D400's finest depth unit (the default there is 1 mm); 6.5535 m of range in z16
DEPTH_UNIT_M = 1e-4


def _rs_intrinsics(rs: Any, intr: CameraIntrinsics) -> Any:
    out = rs.intrinsics()
    out.width, out.height = intr.width, intr.height
    out.fx, out.fy, out.ppx, out.ppy = intr.fx, intr.fy, intr.cx, intr.cy
    out.model = rs.distortion.brown_conrady
    coeffs = list(intr.distortion[:5]) + [0.0] * (5 - len(intr.distortion[:5]))
    out.coeffs = [float(c) for c in coeffs]
    return out


def _stream(rs: Any, kind: Any, uid: int, intr: CameraIntrinsics, fps: int, bpp: int,
            fmt: Any) -> Any:
    vs = rs.video_stream()
    vs.type, vs.index, vs.uid = kind, 0, uid
    vs.width, vs.height, vs.fps, vs.bpp, vs.fmt = intr.width, intr.height, fps, bpp, fmt
    vs.intrinsics = _rs_intrinsics(rs, intr)
    return vs


def depth_to_z16(depth_m: np.ndarray, depth_unit_m: float) -> np.ndarray:
    """Metres -> z16 counts of ``depth_unit_m`` (rounded; beyond the range = 0, no return)."""
    counts = np.rint(np.asarray(depth_m, dtype=np.float64) / depth_unit_m)
    counts[(counts > np.iinfo(np.uint16).max) | ~np.isfinite(counts)] = 0
    return counts.astype(np.uint16)


def _decimated(intr: CameraIntrinsics, k: int) -> CameraIntrinsics:
    """The intrinsics of every ``k``-th pixel (pixel ``u' = u / k`` for ``u = 0, k, ...``)."""
    return CameraIntrinsics(-(-intr.width // k), -(-intr.height // k), intr.fx / k,
                            intr.fy / k, intr.cx / k, intr.cy / k, intr.distortion,
                            f"{intr.name}/depth")


def write_recording(path: str | Path, frames: Iterable[CameraFrame],
                    depth_unit_m: float = DEPTH_UNIT_M, fps: int = 30,
                    serial: str = "vision-rc-sim", depth_decimation: int = 1) -> int:
    """Record ``frames`` (all with depth, one size) to ``path``; returns the frame count.

    Stamps: each frame's ``device_stamp_ns`` becomes its hardware-clock timestamp (ms).
    ``depth_decimation`` k > 1 records every k-th depth pixel of each row and column as a
    depth stream of its own, smaller, geometry (as a RealSense's depth stream differs from
    its colour stream), so playback has to align it to colour to use it.
    """
    import pyrealsense2 as rs

    path = Path(path)
    items = list(frames)
    if not items:
        raise ConfigError(f"{path}: no frames to record")
    intr = items[0].intrinsics
    if any(f.depth_m is None or f.intrinsics != intr for f in items):
        raise ConfigError(f"{path}: every frame to record needs depth and the intrinsics "
                          "of the first")
    if depth_decimation < 1:
        raise ConfigError(f"depth decimation {depth_decimation}; expected a whole number >= 1")
    k = depth_decimation
    depth_intr = intr if k == 1 else _decimated(intr, k)
    if not 0 < depth_unit_m <= 0.01:
        raise ConfigError(f"depth unit {depth_unit_m} m; expected (0, 0.01] m")
    device = rs.software_device()
    device.register_info(rs.camera_info.name, "vision_rc software camera")
    device.register_info(rs.camera_info.serial_number, serial)
    depth_sensor = device.add_sensor("Stereo Module")
    color_sensor = device.add_sensor("RGB Camera")
    depth_profile = depth_sensor.add_video_stream(
        _stream(rs, rs.stream.depth, 0, depth_intr, fps, 2, rs.format.z16))
    color_profile = color_sensor.add_video_stream(
        _stream(rs, rs.stream.color, 1, intr, fps, 3, rs.format.rgb8))
    depth_sensor.add_read_only_option(rs.option.depth_units, float(depth_unit_m))
    identity = rs.extrinsics()
    identity.rotation = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
    identity.translation = [0.0, 0.0, 0.0]
    depth_profile.register_extrinsics_to(color_profile, identity)
    device.create_matcher(rs.matchers.default)
    recorder = rs.recorder(str(path), device)
    sink = rs.frame_queue(len(items) * 2 + 2)
    depth_sensor.open(depth_profile)
    color_sensor.open(color_profile)
    depth_sensor.start(sink)
    color_sensor.start(sink)
    keep = []  # the SDK reads the pixel buffers after on_video_frame returns
    for number, frame in enumerate(items):
        stamp_ms = frame.device_stamp_ns / 1e6
        assert frame.depth_m is not None
        for sensor, profile, pixels, bpp in (
                (depth_sensor, depth_profile,
                 np.ascontiguousarray(depth_to_z16(frame.depth_m[::k, ::k], depth_unit_m)), 2),
                (color_sensor, color_profile, np.ascontiguousarray(frame.rgb), 3)):
            sw = rs.software_video_frame()
            sw.pixels = pixels
            sw.stride, sw.bpp = pixels.shape[1] * bpp, bpp
            sw.timestamp, sw.domain = stamp_ms, rs.timestamp_domain.hardware_clock
            sw.frame_number = number
            sw.profile = profile.as_video_stream_profile()
            if bpp == 2:
                sw.depth_units = float(depth_unit_m)
            keep.append(pixels)
            sensor.on_video_frame(sw)
    # the recorder writes from the sensors' dispatch threads: wait until it has them all
    deadline = time.monotonic() + 10.0
    while sink.size() < 2 * len(items) and time.monotonic() < deadline:
        time.sleep(0.01)
    for sensor in (depth_sensor, color_sensor):
        sensor.stop()
        sensor.close()
    while sink.poll_for_frame():  # frames hold the device; the recorder closes with it
        pass
    recorder.pause()
    del recorder, sink, keep, depth_profile, color_profile, depth_sensor, color_sensor, device
    gc.collect()
    return len(items)
