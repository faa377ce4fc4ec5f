"""The cell's camera hook: frames at triggers and at the free-running rate, the marker
facing the camera along the Fig. 15 path."""

from __future__ import annotations

import cv2
import numpy as np

from vision_rc.apps.run import joint_via_points
from vision_rc.config.cell import CellConfig
from vision_rc.sim import Cell
from vision_rc.sim.camera import CameraNoise


def test_frames_come_at_triggers_and_at_the_free_running_rate(make_config) -> None:
    config = make_config(camera_rate_hz=25.0)  # one frame every 40 samples
    frames = []
    with Cell(config, np.random.default_rng(0), camera_noise=CameraNoise()) as cell:
        cell.set_frame_sink(frames.append)
        cell.trigger_at(15, cycle=3, via_index=7)
        cell.push_setpoints(0, np.tile(cell.home, (81, 1)))
        cell.run(81)
        intrinsics = cell.camera_intrinsics
    stamps = [f.stamp_ns for f in frames]
    assert stamps == [0, 15_000_000, 40_000_000, 80_000_000]
    tagged = frames[1]
    assert (tagged.cycle, tagged.via_index) == (3, 7)
    assert frames[0].cycle is None
    assert tagged.rgb.shape == (intrinsics.height, intrinsics.width, 3)
    assert tagged.depth.dtype == np.float32


def test_the_marker_faces_the_camera_along_the_path(default_config: CellConfig) -> None:
    vias = joint_via_points(default_config, 60)
    dictionary = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_6X6_250)
    detector = cv2.aruco.ArucoDetector(dictionary)
    with Cell(default_config, np.random.default_rng(0)) as cell:
        for i in (0, 15, 30, 45):  # the extremes of the curve
            cell.reset(vias[i])
            frame = cell.render(cycle=0, via_index=i)
            _, ids, _ = detector.detectMarkers(cv2.cvtColor(frame.rgb, cv2.COLOR_RGB2GRAY))
            assert ids is not None and 42 in ids.ravel(), f"marker not seen at via {i}"
            # depth at the marker's centre is about the camera distance of the path
            assert 1.0 < float(np.median(frame.depth[frame.depth > 0])) < 3.0
