"""The desired path at any instant: the periodic B-spline through the via-points, evaluated
at fractional samples, equals the dense sampled curve on the samples and is smooth between."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from vision_rc.config.launch import load_launch_file
from vision_rc.core.bspline import periodic_control_points, sample_periodic
from vision_rc.errors import ShapeError
from vision_rc.task.desired import DesiredPath
from vision_rc.task.path import fig15_positions

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize("degree", [1, 3, 5])
def test_on_the_integer_samples_it_is_the_sampled_periodic_spline(degree):
    vias = np.random.default_rng(degree).normal(size=(9, 6))
    N = 20
    path = DesiredPath(vias, degree, N)
    dense = sample_periodic(periodic_control_points(vias, degree), degree, N)
    on_samples = np.array([path.at_sample(k) for k in range(len(dense))])
    np.testing.assert_allclose(on_samples, dense, rtol=0, atol=1e-12)
    # and it passes through the via-points, periodically
    for i in range(9):
        np.testing.assert_allclose(path.at_via(i), vias[i], atol=1e-12)
        np.testing.assert_allclose(path.at_via(i + 9), vias[i], atol=1e-12)
        np.testing.assert_allclose(path.at_via(i - 9), vias[i], atol=1e-12)


def test_between_the_samples_it_interpolates_smoothly():
    """Fig. 15 at 1 ms samples: a quarter sample in, the value sits between its neighbours
    the way a C2 curve does (second-order close to their linear interpolation), and the
    finite-difference velocity is continuous across a via-point."""
    N = 100
    path = DesiredPath(fig15_positions(12), 3, N)
    dense = sample_periodic(path.control_points, 3, N)
    for k in (0, 37, 250, 599, 1199):
        a, b = dense[k], dense[(k + 1) % len(dense)]
        mid = path.at_sample(k + 0.25)
        np.testing.assert_allclose(mid, 0.75 * a + 0.25 * b, atol=1e-6)
        assert np.linalg.norm(mid - a) > 0.1 * np.linalg.norm(b - a)
    h = 1e-3  # samples
    for i in range(12):
        k = i * N
        before = (path.at_sample(k) - path.at_sample(k - h)) / h
        after = (path.at_sample(k + h) - path.at_sample(k)) / h
        np.testing.assert_allclose(before, after, atol=1e-6)


def test_the_rcs_6d_base_frame_path_passes_through_the_tasks_via_points():
    launch = load_launch_file(ROOT / "tests" / "data" / "record.toml")
    task = launch.task()
    cfg = launch.cell_config
    path = DesiredPath(task.base_vectors, cfg.degree, cfg.N)
    for i in range(cfg.n):
        np.testing.assert_allclose(task.pose_from_vector(path.at_via(i)),
                                   task.base_T_marker[i], atol=1e-12)
    # the same curve as the sim's, which interpolates the task-frame positions: the
    # base frame is an affine map of the task frame, and the spline commutes with it
    task_path = DesiredPath(task.task_T_marker[:, :3, 3], cfg.degree, cfg.N)
    base_T_task = task.base_T_camera @ task.camera_T_task
    for u in (0.3, 4.5, 11.9):
        p_task = task_path.at_knot(u)
        np.testing.assert_allclose(path.at_knot(u)[:3], base_T_task[:3, :3] @ p_task
                                   + base_T_task[:3, 3], atol=1e-12)


def test_bad_via_points_are_refused():
    with pytest.raises(ShapeError, match="shape"):
        DesiredPath(np.zeros((3, 2)), 3, 10)
    with pytest.raises(ShapeError, match="finite"):
        DesiredPath(np.full((6, 2), np.nan), 3, 10)
    with pytest.raises(ShapeError, match="finite number of knots"):
        DesiredPath(np.ones((6, 2)) * np.arange(6)[:, None], 3, 10).at_knot(float("inf"))
