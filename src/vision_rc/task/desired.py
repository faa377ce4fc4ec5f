"""Where the marker should be at any instant: the desired path between the via-points.

The desired path is the periodic interpolating B-spline through the via-points -- the
curve the generator runs when the control points are the nominal ones, and the one the
sim scores against (:func:`vision_rc.services.sim.desired_task_path`). The sampled curve
(:func:`~vision_rc.core.bspline.sample_periodic`) gives it on the controller's samples;
:class:`DesiredPath` evaluates the same spline at any fractional sample with the
cardinal B-spline basis, for a frame that a free-running camera took between two samples
or a few ms off a via-point instant (docs/architecture.md §4).

For the rc's 6-D base-frame via-points (:attr:`vision_rc.task.path.Task.base_vectors`)
:meth:`~vision_rc.task.path.Task.pose_from_vector` turns the vector back into
``base_T_marker``. Pure numpy.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from vision_rc.core.bspline import cardinal_bspline, periodic_control_points
from vision_rc.errors import ShapeError

__all__ = ["DesiredPath"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class DesiredPath:
    """The periodic B-spline of ``degree`` through ``via_points`` (``(n, dim)``), one via-point
    per knot span of ``N`` samples; phase 0 is via-point 0.

    ``at_knot(u)`` is the path ``u`` knots after via-point 0 (any real ``u``, periodic in
    ``n``); ``at_sample(k)`` the same at sample ``k`` (``u = k / N``), equal to
    ``sample_periodic(periodic_control_points(via_points, degree), degree, N)[k]`` on the
    integer samples and smooth (``degree - 1`` times continuously differentiable) between.
    """

    via_points: FloatArray
    degree: int
    N: int
    control_points: FloatArray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        vias = np.asarray(self.via_points, dtype=float)
        if vias.ndim != 2 or len(vias) <= self.degree:
            raise ShapeError(f"via_points must have shape (n, dim) with n > degree "
                             f"{self.degree}, got {vias.shape}")
        if not np.all(np.isfinite(vias)):
            raise ShapeError("via_points must be finite")
        object.__setattr__(self, "via_points", vias)
        object.__setattr__(self, "control_points", periodic_control_points(vias, self.degree))

    @property
    def n(self) -> int:
        return int(self.via_points.shape[0])

    @property
    def m(self) -> int:
        """Knots from a control point to its via-point, ``(degree + 1) / 2``."""
        return (self.degree + 1) // 2

    def at_knot(self, u: float) -> FloatArray:
        """The path ``u`` knots after via-point 0: ``sum_i P_i beta_d(u + m - i)``."""
        if not math.isfinite(u):
            raise ShapeError(f"the phase must be a finite number of knots, got {u}")
        x = u + self.m
        # beta_d(x - i) is nonzero for x - d - 1 < i <= x: d + 1 control points
        top = math.floor(x)
        idx = np.arange(top - self.degree, top + 1)
        weights = cardinal_bspline(x - idx, self.degree)
        out: FloatArray = weights @ self.control_points[idx % self.n]
        return out

    def at_sample(self, k: float) -> FloatArray:
        """The path at (fractional) sample ``k`` of the period (``k = 0``: via-point 0)."""
        return self.at_knot(k / self.N)

    def at_via(self, via_index: int, offset_knots: float = 0.0) -> FloatArray:
        """The path ``offset_knots`` after via-point ``via_index``; at offset 0 that is the
        via-point itself (to rounding: use ``via_points[via_index]`` for the exact one)."""
        return self.at_knot(via_index + offset_knots)
