"""The camera service in place of the sim's camera: a launch file says so (``[sim] camera =
false`` and a ``camera`` service), the example real cell loads, and a set of recorder, sim
and camera service records the camera service's frames -- the sim's camera stays dark."""

from __future__ import annotations

import threading
import time
from collections import defaultdict
from pathlib import Path

import cv2
import numpy as np
import pytest
from mcap.reader import make_reader

from vision_rc.config.launch import STOP_ORDER, load_launch_file
from vision_rc.errors import ConfigError
from vision_rc.services import camera, recorder, sim
from vision_rc.wire import messages as m
from vision_rc.wire.transport import MemoryBus

ROOT = Path(__file__).resolve().parents[2]
DATA = ROOT / "tests" / "data"


def _set(*names: str) -> list[dict[str, object]]:
    return [{"name": n, "args": ["--source", "images:x/*.png"]} if n == "camera"
            else {"name": n} for n in names]


def test_the_real_cell_example_loads_with_a_remote_robot_and_a_realsense():
    launch = load_launch_file(ROOT / "services" / "real-cell.toml")
    assert [s.name for s in launch.services] == ["recorder", "sim", "camera", "tracker", "rc"]
    by_name = {s.name: s for s in launch.services}
    assert by_name["sim"].remote and not by_name["camera"].remote
    assert by_name["camera"].args == ("--source", "realsense")
    assert launch.sim_camera is False


def test_the_default_cell_keeps_the_sims_camera_and_its_four_services():
    launch = load_launch_file(ROOT / "services" / "cell.toml")
    assert launch.sim_camera is True
    assert [s.name for s in launch.services] == ["recorder", "sim", "tracker", "rc"]
    assert STOP_ORDER.index("camera") < STOP_ORDER.index("recorder")


def test_two_cameras_in_one_cell_are_refused():
    with pytest.raises(ConfigError, match="both would publish camera"):
        load_launch_file(DATA / "record.toml",
                         {"service": _set("recorder", "sim", "camera", "tracker", "rc")})


def test_a_sim_without_camera_and_no_camera_service_is_refused():
    with pytest.raises(ConfigError, match="tracker would get no frames"):
        load_launch_file(DATA / "record.toml", {"sim.camera": False})


@pytest.fixture()
def png_frames(tmp_path):
    """The first three rgb + depth frames the sim rendered (tests/data/cell_n12.mcap), as
    PNG files: colour, and depth in 16-bit millimetres."""
    rgb: dict[int, np.ndarray] = {}
    depth: dict[int, np.ndarray] = {}
    with open(DATA / "cell_n12.mcap", "rb") as f:
        for _s, channel, message in make_reader(f).iter_messages(
                topics=["/camera/rgb", "/camera/depth"]):
            if channel.topic == "/camera/rgb":
                image = m.RgbImage.decode(message.data)
                rgb[image.stamp_ns] = image.pixels.copy()
            else:
                d = m.DepthImage.decode(message.data)
                depth[d.stamp_ns] = d.depth_m.copy()
    stamps = sorted(set(rgb) & set(depth))[:3]
    (tmp_path / "rgb").mkdir()
    (tmp_path / "depth").mkdir()
    frames = []
    for i, s in enumerate(stamps):
        mm = np.round(np.asarray(depth[s], dtype=np.float64) * 1000).astype(np.uint16)
        cv2.imwrite(str(tmp_path / "rgb" / f"{i:03d}.png"), cv2.cvtColor(rgb[s], cv2.COLOR_RGB2BGR))
        cv2.imwrite(str(tmp_path / "depth" / f"{i:03d}.png"), mm)
        frames.append((rgb[s], mm.astype(np.float64) / 1000))
    return tmp_path, frames


@pytest.mark.slow
def test_a_set_with_the_camera_service_records_its_frames(png_frames, tmp_path):
    folder, frames = png_frames
    launch = load_launch_file(DATA / "record.toml", {
        "sim.camera": False, "service": _set("recorder", "sim", "camera")})
    bus = MemoryBus()
    stop = threading.Event()
    scenes = []
    bus.transport().subscribe(m.SCENE, callback=scenes.append)
    results: dict[str, int] = {}
    source = f"images:{folder}/rgb/*.png,depth={folder}/depth/*.png,depth_scale=0.001"
    runs = {
        "recorder": (recorder.run, {"out": tmp_path / "run.mcap"}),
        "sim": (sim.run, {}),
        "camera": (camera.run, {"source": source, "pace": False,
                                "camera_info": str(ROOT / "calib" / "camera_info.yaml")}),
    }

    def service(name):
        fn, kw = runs[name]
        results[name] = fn(launch, bus.transport(), stop, **kw)

    threads = {name: threading.Thread(target=service, args=(name,), daemon=True)
               for name in runs}
    for t in threads.values():
        t.start()
    threads["camera"].join(120)  # it ends with its images
    deadline = time.monotonic() + 120
    while len(scenes) < 2 and time.monotonic() < deadline:  # the sim's start is out
        time.sleep(0.05)
    stop.set()
    for t in threads.values():
        t.join(60)
    assert results == {"recorder": 0, "sim": 0, "camera": 0}

    log: dict[str, list] = defaultdict(list)
    with open(tmp_path / "run.mcap", "rb") as f:
        for _s, channel, message in make_reader(f).iter_messages(log_time_order=True):
            name = channel.topic.lstrip("/")
            log[name].append(m.decode(name, message.data))
    assert len(log[m.CAMERA_RGB]) == len(frames)  # the camera service's, none of the sim's
    for (rgb, depth), image, d in zip(frames, log[m.CAMERA_RGB], log[m.CAMERA_DEPTH],
                                      strict=True):
        np.testing.assert_array_equal(image.pixels, rgb)
        np.testing.assert_allclose(d.depth_m, depth, atol=1e-6)
    assert [i.stamp_ns for i in log[m.CAMERA_INFO]] == [i.stamp_ns for i in log[m.CAMERA_RGB]]
    assert log[m.TF] and len(log[m.SCENE]) == 2  # the sim still draws the arm
