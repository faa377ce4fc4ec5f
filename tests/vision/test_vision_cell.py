"""The tracker on frames the cell renders (robot, flange marker, true camera pose)."""

from __future__ import annotations

import numpy as np
import pytest

cell_config = pytest.importorskip("vision_rc.config.cell",
                                  reason="the cell config loader is not in this build")
calib = pytest.importorskip("vision_rc.config.calib",
                            reason="the calib file loader is not in this build")
cell_module = pytest.importorskip("vision_rc.sim.cell", reason="the cell is not in this build")

from vision_rc.transforms import pose_error  # noqa: E402
from vision_rc.vision import Tracker, TrackerConfig  # noqa: E402


def test_tracker_measures_the_cell_marker_against_truth():
    cfg = cell_config.load_cell_config(cell_config.DEFAULT_CELL_FILE)
    cell = cell_module.Cell(cfg, np.random.default_rng(0))
    try:
        camera_T_task = calib.load_transform(cfg.camera_T_task, "camera", "task")
        tracker = Tracker(TrackerConfig.from_calib(cell_config.DEFAULT_CELL_FILE.parent))
        assert cell.camera_intrinsics == tracker.config.intrinsics  # what it renders with
        rng = np.random.default_rng(1)
        home = np.asarray(cfg.home, dtype=float)
        for k in range(4):
            q = home + (0.0 if k == 0 else rng.uniform(-0.12, 0.12, size=home.shape))
            cell.reset(q)
            tracker.reset()  # the robot was teleported: no motion history
            frame = cell.render(cycle=0, via_index=k)
            truth = camera_T_task @ cell.truth().task_T_marker
            result = tracker.process(frame)
            assert result.accepted, result.reason
            e = pose_error(truth, result.camera_T_marker)
            assert np.linalg.norm(e[:3]) < 1.5e-3, e
            assert np.degrees(np.linalg.norm(e[3:])) < 0.6, e
    finally:
        cell.close()
