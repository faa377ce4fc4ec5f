"""The ``camera`` service: a real camera (or a recording of one) on the cell's keys.

Publishes ``camera/rgb``, ``camera/depth`` and ``camera/info`` exactly as the sim does
(the same encoders of :mod:`vision_rc.wire.messages`, the same keys, ``frame_id``
``"camera"``, depth as float32 metres aligned to the colour image, 0 = no return), so
the tracker cannot tell it from the sim's camera. Per frame, in this order: rgb, depth,
info (``camera/info`` carries the frame's stamp). Run it in place of the sim's camera
with ``vision-rc service camera --source SOURCE``; the sources and their syntax are in
:mod:`vision_rc.camera.spec` and ``--help``.

An RGB-only source (``video:``) publishes no ``camera/depth``: there is none to give.
The tracker service pairs colour with depth, so for it ``--zero-depth`` publishes an
all-zero depth image (every pixel "no return") with each colour frame; the tracker then
finds no depth plane and measures with the image alone (PnP), which cannot tell the two
flips of a marker facing the camera apart (it refuses those as ``ambiguous_flip``).

Stamps: the device's clock, mapped to the cell's with a fixed offset measured at the
first frame (:class:`vision_rc.camera.clock.ClockMap`): ``stamp = device_ns + offset``,
``offset = wall_ns(first frame) - device_ns(first frame)``. The sim stamps integer ns of
simulation time; a real cell's clock is wall time (``time.time_ns()``). Recordings,
video files and images have no pace of their own; they are played at their recorded
rate (the wall clock waits for each frame's device time) unless ``--no-pace`` hands
them out as fast as they are read (their stamps keep the recorded spacing either way).
The service stops when a recording ends, after ``--frames N`` frames, or on SIGINT.
"""

from __future__ import annotations

import argparse
import logging
import threading
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from vision_rc.camera.clock import ClockMap
from vision_rc.camera.source import CameraFrame, FrameSource
from vision_rc.camera.spec import SOURCE_HELP, open_source
from vision_rc.config.launch import LaunchFile
from vision_rc.errors import FaultError
from vision_rc.services.base import base_parser, serve
from vision_rc.wire import messages as msg
from vision_rc.wire.transport import Publisher, Transport

__all__ = ["CONSUMED_BY", "CameraService", "main", "run"]

log = logging.getLogger(__name__)

#: the services that read the camera's keys (waited for when they are in the launch set)
CONSUMED_BY = ("tracker", "recorder")


class CameraService:
    """Frames of a :class:`FrameSource` onto a transport (no zenoh in here)."""

    def __init__(self, transport: Transport, source: FrameSource, *,
                 zero_depth: bool = False, now_ns: Callable[[], int] = time.time_ns) -> None:
        self.source = source
        self.zero_depth = zero_depth and not source.has_depth
        names = [msg.CAMERA_RGB, msg.CAMERA_INFO]
        if source.has_depth or self.zero_depth:
            names.append(msg.CAMERA_DEPTH)
        self.pub: dict[str, Publisher] = {n: transport.publisher(n) for n in names}
        self.clock = ClockMap(now_ns)
        self.frames = 0
        self._info: tuple[Any, bytes] | None = None

    def publish(self, frame: CameraFrame) -> int:
        """Publish one frame; returns its stamp on the cell's clock."""
        stamp = self.clock(frame.device_stamp_ns)
        self.pub[msg.CAMERA_RGB].put(msg.RgbImage(stamp, frame.rgb).encode())
        depth = frame.depth_m
        if depth is None and self.zero_depth:
            depth = np.zeros(frame.rgb.shape[:2], dtype=np.float32)
        if depth is not None:
            self.pub[msg.CAMERA_DEPTH].put(msg.DepthImage(stamp, depth).encode())
        intr = frame.intrinsics
        self.pub[msg.CAMERA_INFO].put(msg.CameraInfo(
            stamp, intr.width, intr.height, intr.camera_matrix, intr.dist_coeffs).encode())
        self.frames += 1
        return stamp


def _wait_for_consumers(launch: LaunchFile, transport: Transport, stop: threading.Event,
                        publisher: Publisher) -> bool:
    """As :func:`vision_rc.services.base.wait_for_consumers`: the readers of the camera's
    keys that are in the launch set are alive and subscribed (False: stopped first)."""
    present = {s.name for s in launch.services}
    wanted = {c for c in CONSUMED_BY if c in present}
    if not wanted:
        return True
    log.info("waiting for %s", ", ".join(sorted(wanted)))
    missing = transport.watch_alive().wait_for(wanted, launch.startup_timeout_s, stop)
    if stop.is_set():
        return False
    if missing:
        raise FaultError(f"camera: {', '.join(sorted(missing))} not alive after "
                         f"{launch.startup_timeout_s:.0f} s")
    if not publisher.wait_matched(launch.startup_timeout_s, stop):
        if stop.is_set():
            return False
        raise FaultError(f"camera: nobody subscribes to {msg.CAMERA_RGB} after "
                         f"{launch.startup_timeout_s:.0f} s")
    return True


def run(launch: LaunchFile, transport: Transport, stop: threading.Event, *,
        source: FrameSource | str, camera_info: str | None = None, pace: bool = True,
        zero_depth: bool = False, max_frames: int | None = None) -> int:
    """Publish ``source``'s frames until it ends, ``max_frames`` or ``stop``."""
    src = open_source(source, camera_info) if isinstance(source, str) else source
    try:
        service = CameraService(transport, src, zero_depth=zero_depth)
        transport.declare_alive("camera")
        if not _wait_for_consumers(launch, transport, stop, service.pub[msg.CAMERA_RGB]):
            return 0
        log.info("camera ready: %s (%s)", src.description,
                 "rgb + depth" if src.has_depth else
                 "rgb, all-zero depth" if service.zero_depth else "rgb only, no camera/depth")
        hold = pace and not src.paced
        first: tuple[int, int] | None = None  # (wall, device) ns at the first frame
        for frame in src.frames():
            if stop.is_set():
                break
            if hold:
                if first is None:
                    first = (time.monotonic_ns(), frame.device_stamp_ns)
                due = first[0] + frame.device_stamp_ns - first[1]
                if stop.wait(max(0.0, (due - time.monotonic_ns()) / 1e9)):
                    break
            service.publish(frame)
            if max_frames is not None and service.frames >= max_frames:
                break
        log.info("camera stopped: %d frames from %s (clock offset %s ns)", service.frames,
                 src.description, service.clock.offset_ns)
    finally:
        src.close()
    return 0


def _options(args: argparse.Namespace) -> dict[str, Any]:
    return {"source": args.source, "camera_info": args.camera_info, "pace": not args.no_pace,
            "zero_depth": args.zero_depth, "max_frames": args.frames}


def main(argv: Sequence[str] | None = None) -> int:
    parser = base_parser("camera", __doc__.splitlines()[0])
    parser.add_argument("--source", required=True, help=SOURCE_HELP)
    parser.add_argument("--camera-info", help="ROS camera_info YAML of the colour camera "
                        "(calib/camera_info.yaml layout); required for video: and images:, "
                        "replaces a RealSense's own intrinsics; its size must be the frames'")
    parser.add_argument("--no-pace", action="store_true",
                        help="recordings, files and images: publish as fast as frames are "
                             "read instead of at their recorded rate")
    parser.add_argument("--zero-depth", action="store_true",
                        help="RGB-only source: publish an all-zero camera/depth (no return) "
                             "with each frame, so the tracker pairs it and uses PnP alone "
                             "(a marker facing the camera is then ambiguous)")
    parser.add_argument("--frames", type=int, help="stop after this many frames")
    return serve("camera", argv, parser, run, _options)
