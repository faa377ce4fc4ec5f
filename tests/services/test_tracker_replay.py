"""Offline replay: the recorded frames of tests/data through the tracker service's own
code path, checked against the recorded truth and the recorded tracker output."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from vision_rc.config.launch import load_launch_file
from vision_rc.transforms import invert, pose_error
from vision_rc.wire import messages as m
from vision_rc.wire.transport import MemoryBus

DATA = Path(__file__).resolve().parents[1] / "data"
#: a tracker on these frames measures within this of the truth (camera frame)
POS_TOL_M, ROT_TOL_RAD = 3e-3, np.radians(1.5)
#: the tracker replayed on the recorded frames agrees with the recorded tracker output
AGREE_POS_M, AGREE_ROT_RAD = 5e-4, 5e-3


def replay_offline():
    from vision_rc.services.tracker import TrackerService

    launch = load_launch_file(DATA / "record.toml")
    bus = MemoryBus()
    service = TrackerService(launch, bus.transport())
    poses: dict[int, np.ndarray] = {}
    bus.transport().subscribe(m.TRACKER_POSE, callback=lambda p: poses.__setitem__(
        m.PoseStamped.decode(p).stamp_ns, m.PoseStamped.decode(p).T))
    errors = []
    with open(DATA / "cell_n12.mcap", "rb") as f:
        for _s, channel, message in make_reader(f).iter_messages(log_time_order=True):
            if channel.topic == "/camera/rgb":
                service.pairer.on_rgb(message.data)
            elif channel.topic == "/camera/depth":
                service.pairer.on_depth(message.data)
            while (item := service.pairer.knot_frames.try_recv()) is not None:
                errors.append(service.measure_knot(item))
    return launch, errors, poses


def check_against_truth(launch, errors, poses):
    expected = json.loads((DATA / "cell_n12.expected.json").read_text())
    task = launch.task()
    by_via = {e.via_index: e for e in errors}
    assert sorted(by_via) == list(range(expected["n"]))
    for row in expected["vias"]:
        e = by_via[row["via_index"]]
        assert e.cycle == 0 and e.accepted
        # the replayed tracker agrees with the one that ran in the cell (to within what a
        # retuned tracker may move; regenerate the recording if it moves more)
        np.testing.assert_allclose(e.error[:3], row["tracker_error"][:3], atol=AGREE_POS_M)
        np.testing.assert_allclose(e.error[3:], row["tracker_error"][3:], atol=AGREE_ROT_RAD)
        # and the pose it measured is the true one, seen through the nominal calibration
        camera_T_true = task.camera_T_task @ np.array(row["task_T_marker"])
        camera_T_meas = invert(task.base_T_camera) @ poses[row["stamp_ns"]]
        err = pose_error(camera_T_true, camera_T_meas)
        assert np.linalg.norm(err[:3]) < POS_TOL_M, (row["via_index"], err)
        assert np.linalg.norm(err[3:]) < ROT_TOL_RAD, (row["via_index"], err)
    # what the rc learns from: measured error ~ true error (both against the same via)
    meas = np.array([by_via[i].error[:3] for i in range(expected["n"])])
    rms = np.sqrt(np.mean(np.sum(meas**2, axis=1)))
    assert rms == pytest.approx(expected["true_knot_pos_rms"], rel=0.1)


def test_offline_replay_matches_truth():
    check_against_truth(*replay_offline())
