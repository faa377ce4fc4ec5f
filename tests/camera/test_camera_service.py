"""The camera service end to end over the in-memory transport: a RealSense recording of
the sim's frames comes out on camera/rgb, camera/depth and camera/info as the sim sends
them, decoded by the tracker's own decoders and paired by its own pairer."""

from __future__ import annotations

import dataclasses
import threading
from pathlib import Path

import numpy as np
import pytest

from vision_rc.config.launch import ServiceSpec, load_launch_file
from vision_rc.errors import ConfigError
from vision_rc.services import SERVICES
from vision_rc.services.camera import run
from vision_rc.wire import messages as m
from vision_rc.wire.transport import MemoryBus

DATA = Path(__file__).resolve().parents[1] / "data"


def _alone():
    launch = load_launch_file(DATA / "record.toml")
    return dataclasses.replace(launch, services=(ServiceSpec("camera"),))


def _capture(bus: MemoryBus) -> list[tuple[str, bytes]]:
    seen: list[tuple[str, bytes]] = []
    bus.transport().subscribe_cell(lambda name, payload: seen.append((name, payload)))
    return seen


def test_the_camera_service_is_a_service_of_the_cell():
    assert SERVICES["camera"] == "vision_rc.services.camera"


def test_a_recording_comes_out_as_the_sims_camera_messages(sim_frames, tmp_path):
    from vision_rc.camera.recording import DEPTH_UNIT_M, write_recording
    from vision_rc.services.tracker import FramePairer

    path = tmp_path / "sim.db3"
    write_recording(path, sim_frames)
    bus = MemoryBus()
    seen = _capture(bus)
    pairer = FramePairer(lambda _stamp: False, keep=len(sim_frames))
    tracker_side = bus.transport()
    tracker_side.subscribe(m.CAMERA_RGB, callback=pairer.on_rgb)
    tracker_side.subscribe(m.CAMERA_DEPTH, callback=pairer.on_depth)
    code = run(_alone(), bus.transport(), threading.Event(), source=f"realsense-file:{path}",
               pace=False)
    assert code == 0
    names = [name for name, _ in seen]
    assert names == [m.CAMERA_RGB, m.CAMERA_DEPTH, m.CAMERA_INFO] * len(sim_frames)
    decoded = [m.decode(name, payload) for name, payload in seen]
    rgbs, depths, infos = decoded[0::3], decoded[1::3], decoded[2::3]
    offsets = set()
    for original, rgb, depth, info in zip(sim_frames, rgbs, depths, infos, strict=True):
        assert isinstance(rgb, m.RgbImage) and isinstance(depth, m.DepthImage)
        assert isinstance(info, m.CameraInfo)
        assert rgb.frame_id == depth.frame_id == info.frame_id == "camera"
        assert rgb.stamp_ns == depth.stamp_ns == info.stamp_ns
        offsets.add(rgb.stamp_ns - original.device_stamp_ns)
        np.testing.assert_array_equal(rgb.pixels, original.rgb)
        close = np.abs(depth.depth_m - original.depth_m) <= DEPTH_UNIT_M / 2 + 1e-6
        assert close.mean() >= 0.999
        np.testing.assert_allclose(info.K, original.intrinsics.camera_matrix, atol=1e-4)
        assert (info.width, info.height) == (original.intrinsics.width,
                                             original.intrinsics.height)
    assert len(offsets) == 1  # one fixed offset, device clock -> cell clock
    # the tracker's pairer pairs every frame (the latest one waits in its ring of one)
    assert pairer.latest.dropped == len(sim_frames) - 1
    assert not pairer.refused


def test_an_rgb_only_source_publishes_no_depth_unless_asked_for_zeros(sim_frames, tmp_path):
    import cv2
    import yaml

    intr = sim_frames[0].intrinsics
    info = tmp_path / "camera.yaml"
    info.write_text(yaml.safe_dump(intr.to_camera_info()))
    cv2.imwrite(str(tmp_path / "0.png"), cv2.cvtColor(sim_frames[0].rgb, cv2.COLOR_RGB2BGR))
    for zero_depth, expected in ((False, [m.CAMERA_RGB, m.CAMERA_INFO]),
                                 (True, [m.CAMERA_RGB, m.CAMERA_DEPTH, m.CAMERA_INFO])):
        bus = MemoryBus()
        seen = _capture(bus)
        run(_alone(), bus.transport(), threading.Event(), source=f"images:{tmp_path}/*.png",
            camera_info=str(info), pace=False, zero_depth=zero_depth)
        assert [name for name, _ in seen] == expected
        if zero_depth:
            depth = m.DepthImage.decode(seen[1][1])
            assert not depth.depth_m.any()


def test_zero_depth_leaves_the_tracker_the_image_alone(sim_frames):
    """Without a depth plane the tracker decides on PnP alone: for this marker, facing
    the camera, PnP cannot tell its two flips apart, so it is refused as ambiguous where
    the same frame with its depth is measured."""
    from vision_rc.services.tracker import tracker_config
    from vision_rc.vision.frames import RGBDFrame
    from vision_rc.vision.tracker import RejectReason, Tracker

    frame = sim_frames[0]
    config = tracker_config(load_launch_file(DATA / "record.toml"))
    zeros = np.zeros(frame.rgb.shape[:2], np.float32)
    results = [Tracker(config).process(RGBDFrame(rgb=frame.rgb, depth=depth,
                                                 intrinsics=frame.intrinsics,
                                                 stamp_ns=frame.device_stamp_ns))
               for depth in (frame.depth_m, zeros)]
    assert results[0].accepted
    assert results[1].reason is RejectReason.AMBIGUOUS_FLIP


def test_max_frames_stops_the_service_early(sim_frames, tmp_path):
    import cv2
    import yaml

    info = tmp_path / "camera.yaml"
    info.write_text(yaml.safe_dump(sim_frames[0].intrinsics.to_camera_info()))
    for i, frame in enumerate(sim_frames):
        cv2.imwrite(str(tmp_path / f"{i}.png"), frame.rgb)
    bus = MemoryBus()
    seen = _capture(bus)
    run(_alone(), bus.transport(), threading.Event(), source=f"images:{tmp_path}/*.png",
        camera_info=str(info), pace=False, max_frames=2)
    assert [name for name, _ in seen].count(m.CAMERA_RGB) == 2


def test_a_bad_source_is_a_configuration_error_before_anything_is_published(tmp_path):
    bus = MemoryBus()
    seen = _capture(bus)
    with pytest.raises(ConfigError, match=r"x.yaml: cannot read it"):
        run(_alone(), bus.transport(), threading.Event(),
            source=f"images:{tmp_path}/*.png", camera_info=str(tmp_path / "x.yaml"))
    assert seen == []
