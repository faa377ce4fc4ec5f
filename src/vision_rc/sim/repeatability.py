"""ISO 9283 pose repeatability of the simulated robot.

ISO 9283 (section 7.2.1): the robot approaches one commanded pose ``30`` times, always
from the same direction; ``x_j`` is the attained position of approach ``j``, ``x_bar``
their barycentre, ``l_j = |x_j - x_bar|`` the distances from it, and

    RP = l_bar + 3 S_l,   S_l = sqrt(sum (l_j - l_bar)^2 / (n - 1)).

:func:`pose_repeatability` is that formula; :func:`measure_pose_repeatability` runs the
approaches on a :class:`~vision_rc.sim.cell.Cell` (away pose, back to the pose, settle,
read the true marker position) and returns both.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from vision_rc.errors import ShapeError

if TYPE_CHECKING:
    from vision_rc.sim.cell import Cell

__all__ = ["ISO_APPROACHES", "PoseRepeatability", "measure_pose_repeatability",
           "pose_repeatability"]

FloatArray = NDArray[np.float64]

#: approaches of the pose in the standard's repeatability test
ISO_APPROACHES = 30


@dataclass(frozen=True)
class PoseRepeatability:
    """RP of one pose (m) with the numbers it comes from."""

    rp: float  #: ``l_bar + 3 S_l``
    l_bar: float  #: mean distance from the barycentre
    s_l: float  #: sample standard deviation of those distances
    positions: FloatArray  #: ``(n, 3)`` attained positions
    barycentre: FloatArray


def pose_repeatability(positions: ArrayLike) -> PoseRepeatability:
    """RP of ``(n, 3)`` attained positions (n >= 2), the ISO 9283 way."""
    X = np.asarray(positions, dtype=float)
    if X.ndim != 2 or X.shape[1] != 3 or X.shape[0] < 2:
        raise ShapeError(f"positions must have shape (n >= 2, 3), got {X.shape}")
    centre = X.mean(axis=0)
    distances = np.linalg.norm(X - centre, axis=1)
    l_bar = float(distances.mean())
    s_l = float(distances.std(ddof=1))
    return PoseRepeatability(l_bar + 3.0 * s_l, l_bar, s_l, X, centre)


def measure_pose_repeatability(cell: Cell, pose: ArrayLike, *, away_rad: float = 0.1,
                               approaches: int = ISO_APPROACHES, settle_s: float = 0.5,
                               dwell_s: float = 0.2, speed_scale: float = 0.25
                               ) -> PoseRepeatability:
    """Approach joint configuration ``pose`` ``approaches`` times from the same side.

    Each approach: a smooth move to ``pose - away_rad`` on every joint, ``dwell_s`` there,
    a smooth move back to ``pose`` (the fastest joint at ``speed_scale`` of its velocity
    limit), ``settle_s`` of holding it; then the true marker position (task frame) is
    read. The cell must be in lockstep mode.
    """
    q = np.asarray(pose, dtype=float)
    away = q - away_rad
    hold = np.ones((1, cell.nq))
    positions = []
    for _ in range(approaches):
        for target, wait_s in ((away, dwell_s), (q, settle_s)):
            move = cell.move_chunk(target, speed_scale)
            rest = hold * target[None, :]
            chunk = np.vstack([move, np.repeat(rest, max(1, round(wait_s / cell.Ts)), axis=0)])
            cell.push_setpoints(cell.next_setpoint_sample, chunk)
            cell.run(cell.buffered_until)
        positions.append(cell.truth().task_T_marker[:3, 3].copy())
    return pose_repeatability(np.array(positions))
