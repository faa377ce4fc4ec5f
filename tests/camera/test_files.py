"""The video and images sources, on files written here, and what bad input is told."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

from vision_rc.camera.spec import open_source
from vision_rc.errors import ConfigError
from vision_rc.vision.intrinsics import CameraIntrinsics

W, H, FPS = 160, 120, 10.0


@pytest.fixture()
def camera_info(tmp_path) -> Path:
    path = tmp_path / "camera.yaml"
    path.write_text(yaml.safe_dump(CameraIntrinsics.from_fov(W, H).to_camera_info()))
    return path


def _pictures(n: int) -> list[np.ndarray]:
    """Smooth colour ramps that a lossy codec keeps close."""
    u, v = np.meshgrid(np.arange(W), np.arange(H))
    return [np.dstack([(u + 20 * i) % 256, (v + 10 * i) % 256, np.full_like(u, 40 * i)])
            .astype(np.uint8) for i in range(n)]


def test_a_video_file_gives_rgb_frames_without_depth_at_its_frame_rate(tmp_path, camera_info):
    path = tmp_path / "clip.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), FPS, (W, H))
    pictures = _pictures(5)
    for rgb in pictures:
        writer.write(cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    writer.release()
    source = open_source(f"video:{path}", str(camera_info))
    frames = list(source.frames())
    source.close()
    assert not source.has_depth and not source.paced
    assert len(frames) == len(pictures)
    for frame, rgb in zip(frames, pictures, strict=True):
        assert frame.depth_m is None and frame.rgb.shape == (H, W, 3)
        assert np.abs(frame.rgb.astype(int) - rgb).mean() < 3  # MJPG is lossy
    steps = np.diff([f.device_stamp_ns for f in frames])
    np.testing.assert_allclose(steps, 1e9 / FPS, rtol=1e-3)


def test_images_with_depth_pngs_give_metric_depth_and_stamps_at_fps(tmp_path, camera_info):
    (tmp_path / "rgb").mkdir()
    (tmp_path / "depth").mkdir()
    rng = np.random.default_rng(1)
    counts = [rng.integers(0, 5000, (H, W), dtype=np.uint16) for _ in range(3)]
    for i, (rgb, c) in enumerate(zip(_pictures(3), counts, strict=True)):
        cv2.imwrite(str(tmp_path / "rgb" / f"{i:03d}.png"), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
        cv2.imwrite(str(tmp_path / "depth" / f"{i:03d}.png"), c)
    spec = (f"images:{tmp_path}/rgb/*.png,depth={tmp_path}/depth/*.png,"
            "depth_scale=0.0002,fps=5")
    source = open_source(spec, str(camera_info))
    frames = list(source.frames())
    assert source.has_depth and len(frames) == 3
    for frame, rgb, c in zip(frames, _pictures(3), counts, strict=True):
        np.testing.assert_array_equal(frame.rgb, rgb)  # PNG is lossless
        assert frame.depth_m is not None and frame.depth_m.dtype == np.float32
        np.testing.assert_allclose(frame.depth_m, c * 0.0002, rtol=1e-6)
    assert [f.device_stamp_ns for f in frames] == [0, 200_000_000, 400_000_000]


def test_images_without_depth_give_rgb_only(tmp_path, camera_info):
    cv2.imwrite(str(tmp_path / "a.png"), _pictures(1)[0])
    source = open_source(f"images:{tmp_path}/*.png", str(camera_info))
    (frame,) = list(source.frames())
    assert not source.has_depth and frame.depth_m is None


def test_an_unknown_source_kind_is_refused_with_the_kinds_there_are():
    with pytest.raises(ConfigError, match=r"unknown source kind 'kinect'.*realsense, "
                                          r"realsense-file, video, images"):
        open_source("kinect:0")


def test_a_missing_video_file_is_refused_naming_it(tmp_path, camera_info):
    with pytest.raises(ConfigError, match=r"video:.*nope.mp4: no such file"):
        open_source(f"video:{tmp_path / 'nope.mp4'}", str(camera_info))


def test_video_and_images_without_camera_info_are_refused(tmp_path):
    cv2.imwrite(str(tmp_path / "a.png"), _pictures(1)[0])
    with pytest.raises(ConfigError, match="needs --camera-info"):
        open_source(f"images:{tmp_path}/*.png")
    with pytest.raises(ConfigError, match="needs --camera-info"):
        open_source("video:0")


def test_a_glob_that_matches_nothing_is_refused_naming_it(tmp_path, camera_info):
    with pytest.raises(ConfigError, match=r"colour glob .*\*.jpg' matches no file"):
        open_source(f"images:{tmp_path}/*.jpg", str(camera_info))


def test_images_of_another_size_than_the_camera_info_are_refused(tmp_path, camera_info):
    cv2.imwrite(str(tmp_path / "big.png"), np.zeros((H * 2, W * 2, 3), np.uint8))
    source = open_source(f"images:{tmp_path}/*.png", str(camera_info))
    with pytest.raises(ConfigError, match=rf"big.png is {2 * W}x{2 * H} but the camera_info"
                                          rf".* is for {W}x{H}"):
        list(source.frames())


def test_a_video_of_another_size_than_the_camera_info_is_refused(tmp_path, camera_info):
    path = tmp_path / "big.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), FPS, (2 * W, 2 * H))
    writer.write(np.zeros((2 * H, 2 * W, 3), np.uint8))
    writer.release()
    with pytest.raises(ConfigError, match=rf"is {2 * W}x{2 * H} but the camera_info"):
        open_source(f"video:{path}", str(camera_info))


def test_unequal_numbers_of_colour_and_depth_images_are_refused(tmp_path, camera_info):
    for i in range(2):
        cv2.imwrite(str(tmp_path / f"c{i}.png"), _pictures(1)[0])
    cv2.imwrite(str(tmp_path / "d0.png"), np.zeros((H, W), np.uint16))
    with pytest.raises(ConfigError, match=r"2 colour images .* but 1 depth images"):
        open_source(f"images:{tmp_path}/c*.png,depth={tmp_path}/d*.png", str(camera_info))


def test_an_unknown_images_option_is_refused_with_the_options_there_are(tmp_path,
                                                                        camera_info):
    with pytest.raises(ConfigError, match=r"option 'scale=2'; expected one of depth=..., "
                                          r"depth_scale=..., fps=..."):
        open_source(f"images:{tmp_path}/*.png,scale=2", str(camera_info))
