"""The cell's camera: the marker faces the camera along the Fig. 15 path. (When frames are
rendered is the sim service's schedule: tests/services.)"""

from __future__ import annotations

import cv2
import numpy as np

from vision_rc.apps.run import joint_via_points
from vision_rc.config.cell import CellConfig
from vision_rc.sim import Cell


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
