"""The RealSense path with the real SDK and no hardware: the sim's frames written into a
recording by a pyrealsense2 software device, played back through ``rs.pipeline`` and
``rs.align``, come out as the frames that went in (to the depth unit's rounding)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from vision_rc.camera.realsense import RealSenseSource
from vision_rc.camera.recording import DEPTH_UNIT_M, write_recording
from vision_rc.camera.spec import open_source
from vision_rc.config.launch import load_launch_file
from vision_rc.errors import ConfigError
from vision_rc.services.tracker import tracker_config
from vision_rc.transforms import pose_error
from vision_rc.vision.frames import RGBDFrame
from vision_rc.vision.tracker import Tracker

DATA = Path(__file__).resolve().parents[1] / "data"

#: rounding to the z16 unit moves a depth by at most half a unit
HALF_UNIT_M = DEPTH_UNIT_M / 2
#: rs.align splats each depth pixel onto its colour footprint with a z-test, so at a depth
#: edge a pixel may take its nearer neighbour's depth; this share of pixels at most
ALIGN_EDGE_SHARE = 1e-3
#: the pose tolerance from the rounding: the marker plane's offset moves by at most half
#: a unit (every pixel off by +-0.05 mm at worst), so the position by at most that times
#: |p|/z (< 1.1 here); twice that is the bound. The tilt moves by at most a half-unit
#: difference across the 150 mm marker, atan(0.05 mm / 75 mm) = 0.04 deg; 0.1 deg bound.
POSE_POS_TOL_M = 2 * HALF_UNIT_M
POSE_ROT_TOL_RAD = np.radians(0.1)


@pytest.fixture(scope="module")
def recording(sim_frames, tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("rs") / "sim.db3"
    assert write_recording(path, sim_frames) == len(sim_frames)
    return path


@pytest.fixture(scope="module")
def played(recording):
    source = open_source(f"realsense-file:{recording}")
    try:
        frames = list(source.frames())
    finally:
        source.close()
    return source, frames


def test_a_recording_plays_back_every_frame_with_its_stamp_intrinsics_and_depth_scale(
        sim_frames, played):
    source, frames = played
    assert isinstance(source, RealSenseSource)
    assert source.depth_scale_m == pytest.approx(DEPTH_UNIT_M, rel=1e-6)
    assert source.serial == "vision-rc-sim"
    intr, sim = source.intrinsics, sim_frames[0].intrinsics
    assert (intr.width, intr.height) == (sim.width, sim.height)
    np.testing.assert_allclose(intr.camera_matrix, sim.camera_matrix, atol=1e-4)
    assert [f.device_stamp_ns for f in frames] == [f.device_stamp_ns for f in sim_frames]
    assert source.unpaired == 0


def test_played_frames_are_the_originals_to_the_depth_units_rounding(sim_frames, played):
    _, frames = played
    for original, back in zip(sim_frames, frames, strict=True):
        np.testing.assert_array_equal(back.rgb, original.rgb)
        assert back.depth_m is not None and back.depth_m.dtype == np.float32
        off = np.abs(back.depth_m - original.depth_m) > HALF_UNIT_M + 1e-6
        assert off.mean() <= ALIGN_EDGE_SHARE


def test_the_tracker_measures_the_same_poses_on_played_frames_as_on_the_originals(
        sim_frames, played):
    _, frames = played
    config = tracker_config(load_launch_file(DATA / "record.toml"))
    on_original, on_played = Tracker(config), Tracker(config)
    for original, back in zip(sim_frames, frames, strict=True):
        a = on_original.process(RGBDFrame(rgb=original.rgb, depth=original.depth_m,
                                           intrinsics=original.intrinsics,
                                           stamp_ns=original.device_stamp_ns))
        b = on_played.process(RGBDFrame(rgb=back.rgb, depth=back.depth_m,
                                        intrinsics=back.intrinsics,
                                        stamp_ns=back.device_stamp_ns))
        assert a.accepted and b.accepted
        assert a.quality.as_dict()["fused"] and b.quality.as_dict()["fused"]
        err = pose_error(a.base_T_marker, b.base_T_marker)
        assert np.linalg.norm(err[:3]) <= POSE_POS_TOL_M
        assert np.linalg.norm(err[3:]) <= POSE_ROT_TOL_RAD


def test_a_missing_recording_is_refused_naming_the_file(tmp_path):
    with pytest.raises(ConfigError, match=r"no such file.*RealSense recording"):
        open_source(f"realsense-file:{tmp_path / 'nope.bag'}")


def test_a_file_that_is_not_a_recording_is_refused(tmp_path):
    junk = tmp_path / "junk.bag"
    junk.write_bytes(b"not a bag")
    with pytest.raises(ConfigError, match="does not start"):
        open_source(f"realsense-file:{junk}")


def test_a_camera_info_of_another_size_is_refused_for_a_recording(recording, tmp_path):
    import yaml

    from vision_rc.vision.intrinsics import CameraIntrinsics

    other = tmp_path / "small.yaml"
    other.write_text(yaml.safe_dump(CameraIntrinsics.from_fov(320, 240).to_camera_info()))
    with pytest.raises(ConfigError, match=r"640x480.*320x240"):
        open_source(f"realsense-file:{recording}", str(other))


#: rs.align splats each depth pixel onto its footprint in the colour image with a z-test, so
#: where footprints of a coarser depth stream overlap a colour pixel takes the nearer of
#: two neighbours: on a tilted surface depth is biased towards the camera by up to half
#: the depth step across one depth pixel. For the tilted marker at 1.26 m and depth at
#: half the colour's resolution that is 1.6-1.9 mm (measured), so the bounds are
DECIMATED_POS_TOL_M, DECIMATED_ROT_TOL_RAD = 2.5e-3, np.radians(0.5)


def test_depth_of_another_geometry_is_aligned_to_the_colour_image(sim_frames, tmp_path):
    """Depth recorded at half the resolution (its own intrinsics, as a RealSense's depth
    stream has) comes out at the colour image's size, through rs.align, and the tracker
    measures the marker on it within the aligner's own bias (nearer, never farther)."""
    path = tmp_path / "half.db3"
    write_recording(path, sim_frames, depth_decimation=2)
    source = open_source(f"realsense-file:{path}")
    try:
        frames = list(source.frames())
    finally:
        source.close()
    config = tracker_config(load_launch_file(DATA / "record.toml"))
    on_original, on_played = Tracker(config), Tracker(config)
    for original, back in zip(sim_frames, frames, strict=True):
        assert back.depth_m is not None and back.depth_m.shape == original.depth_m.shape
        a = on_original.process(RGBDFrame(rgb=original.rgb, depth=original.depth_m,
                                           intrinsics=original.intrinsics,
                                           stamp_ns=original.device_stamp_ns))
        b = on_played.process(RGBDFrame(rgb=back.rgb, depth=back.depth_m,
                                        intrinsics=back.intrinsics,
                                        stamp_ns=back.device_stamp_ns))
        assert b.accepted and b.quality.as_dict()["fused"]
        err = pose_error(a.base_T_marker, b.base_T_marker)
        assert np.linalg.norm(err[:3]) <= DECIMATED_POS_TOL_M
        assert np.linalg.norm(err[3:]) <= DECIMATED_ROT_TOL_RAD
        assert b.camera_T_marker[2, 3] < a.camera_T_marker[2, 3]  # the z-test's side
