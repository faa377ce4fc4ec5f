"""Frames of the recorded cell (tests/data/cell_n12.mcap): what the sim's camera sent."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from vision_rc.camera.source import CameraFrame
from vision_rc.vision.intrinsics import CameraIntrinsics
from vision_rc.wire import messages as m

DATA = Path(__file__).resolve().parents[1] / "data"
CALIB = Path(__file__).resolve().parents[2] / "calib"


@pytest.fixture(scope="session")
def sim_frames() -> list[CameraFrame]:
    """The first four rgb + depth frames of the log, with the intrinsics it sent."""
    rgb, depth, info = {}, {}, None
    with open(DATA / "cell_n12.mcap", "rb") as f:
        reader = make_reader(f)
        for _s, channel, message in reader.iter_messages(
                topics=["/camera/rgb", "/camera/depth", "/camera/info"]):
            if channel.topic == "/camera/rgb":
                image = m.RgbImage.decode(message.data)
                rgb[image.stamp_ns] = image.pixels.copy()
            elif channel.topic == "/camera/depth":
                d = m.DepthImage.decode(message.data)
                depth[d.stamp_ns] = d.depth_m.copy()
            else:
                info = m.CameraInfo.decode(message.data)
    assert info is not None
    K = info.K
    intr = CameraIntrinsics(info.width, info.height, float(K[0, 0]), float(K[1, 1]),
                            float(K[0, 2]), float(K[1, 2]))
    stamps = sorted(set(rgb) & set(depth))[:4]
    return [CameraFrame(rgb[s], np.asarray(depth[s], dtype=np.float32), intr, s)
            for s in stamps]
