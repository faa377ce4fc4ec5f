"""A learning gain that falls as the error settles into noise, and rises when it changes.

At ``Kp = 1`` the learning law (20) puts each cycle's measurement noise into the next
cycle's control points: once the periodic error is learned, the error left is about one
frame's noise. Stochastic ILC's answer is a decreasing gain: with ``k_j = 1 / (j - j0 +
1)`` the correction is the running mean of the errors measured since ``j0``, and the
error's variance falls as ``sigma^2 / (j - j0)`` -- for a scalar plant ``e_{j+1} = (1 -
k_j) e_j - k_j v_j`` with noise ``v`` of variance ``sigma^2``, exactly.

:class:`DecreasingGain` keeps one such schedule per via-point:

* **fast** -- ``k = 1`` (the paper's fast first cycles) while the error is still being
  learned: as long as it contracts, ``|e_j| <= fast_ratio |e_{j-1}|``;
* **averaging** -- once it stops contracting (it is noise now), or lies within the noise
  (``|e / sigma| <= noise_z``, once ``sigma`` is known), ``k = 1, 1/2, 1/3, ...``, never
  below ``floor`` (a slow drift -- a warming link, a friction level -- is still followed;
  the error's variance tends to ``floor / (2 - floor) sigma^2``);
* **restart** -- a lasting change (a bumped camera, a new payload) sends every via-point
  back to fast: either the caller says so (:meth:`DecreasingGain.restart`, e.g. on the
  rc's outlier-gate step) or the schedule sees it itself: ``change_persist`` via-points in
  a row, in the averaging phase, with errors beyond ``change_z`` noise deviations in a
  consistent direction (the persistence rule of :class:`vision_rc.core.guard.StepPersistence`).

The noise ``sigma`` (per coordinate) is pooled over the via-points from the errors that
start or continue an average (``e^2 m / (m + 1)``: after ``m`` averaged cycles -- or one
cycle at ``k = 1``, ``m = 1`` -- the learned error's own variance is ``sigma^2 / m``),
robustly (median), over the last ``n`` of them.

The schedule returns a gain per error; scaling the error by it before
:meth:`vision_rc.core.BSplineRC.observe` is the same as a diagonal, per-via-point ``Kp``.
:class:`ConstantGain` is the paper's law (``k = 1`` always), for the same call sites.
Pure numpy, explicit state, no I/O.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from enum import StrEnum

import numpy as np
from numpy.typing import ArrayLike, NDArray

from vision_rc.core._validate import check_finite, check_positive_int
from vision_rc.core.guard import StepPersistence
from vision_rc.errors import ShapeError

__all__ = ["ConstantGain", "DecreasingGain", "GainPhase", "GainSchedule", "gain_schedule"]

FloatArray = NDArray[np.float64]

#: median of a chi-square variable with one degree of freedom (robust variance from a median)
_CHI2_1_MEDIAN = 0.454936423119572


class GainSchedule(StrEnum):
    """Which schedule the learning gain follows (the launch file's ``[rc] gain_schedule``)."""

    CONSTANT = "constant"  #: ``k = 1``: the paper's law
    DECREASING = "decreasing"  #: :class:`DecreasingGain`


class GainPhase(StrEnum):
    """Where one via-point's schedule is."""

    FAST = "fast"  #: ``k = 1`` while the error contracts
    AVERAGING = "averaging"  #: ``k = 1/m`` (at least ``floor``)


@dataclass
class ConstantGain:
    """``k = 1`` for every error: the paper's learning law, unchanged."""

    n: int
    dim: int
    restarts: int = 0  #: always 0: nothing falls, nothing restarts

    def gain(self, via_index: int) -> float:
        return 1.0

    def observe(self, cycle: int, via_index: int, error: ArrayLike) -> float:
        return 1.0

    def restart(self) -> None:
        """Nothing to restart."""


@dataclass
class DecreasingGain:
    """Per-via-point decreasing learning gain with change detection (see the module doc).

    ``scale``: per-coordinate units for comparing errors before the noise is known (e.g.
    the outlier gate's position and rotation), ``None`` for ones.
    """

    n: int
    dim: int
    scale: FloatArray | None = None
    #: the error still contracts (is being learned) while ``|e_j| <= fast_ratio |e_{j-1}|``
    fast_ratio: float = 0.5
    #: the gain never falls below this (slow drifts are still followed)
    floor: float = 0.1
    #: an error within this many noise deviations (norm over the coordinates, per
    #: ``sqrt(dim)``) is noise: averaging starts
    noise_z: float = 2.0
    #: an error beyond this many noise deviations (same norm) counts towards a change
    change_z: float = 4.0
    #: that many such via-points in a row, aligned, are a lasting change
    change_persist: int = 3
    restarts: int = 0
    _count: NDArray[np.int64] = field(init=False, repr=False)
    _previous: list[FloatArray | None] = field(init=False, repr=False)
    _noise: deque[FloatArray] = field(init=False, repr=False)
    _rule: StepPersistence = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self.n = check_positive_int(self.n, "n")
        self.dim = check_positive_int(self.dim, "dim")
        if self.scale is None:
            self.scale = np.ones(self.dim)
        self.scale = np.asarray(self.scale, dtype=float).reshape(-1)
        if self.scale.shape != (self.dim,) or not np.all(self.scale > 0):
            raise ShapeError(f"scale must be {self.dim} positive numbers, got {self.scale}")
        if not 0.0 < self.fast_ratio < 1.0:
            raise ValueError(f"fast_ratio must be in (0, 1), got {self.fast_ratio}")
        if not 0.0 < self.floor <= 1.0:
            raise ValueError(f"floor must be in (0, 1], got {self.floor}")
        if not 0.0 < self.noise_z < self.change_z:
            raise ValueError(f"need 0 < noise_z < change_z, got {self.noise_z}, "
                             f"{self.change_z}")
        self._rule = StepPersistence(check_positive_int(self.change_persist,
                                                        "change_persist"))
        self._count = np.zeros(self.n, dtype=np.int64)  # 0: fast; m: m errors averaged
        self._previous = [None] * self.n
        self._noise = deque(maxlen=self.n)

    # ------------------------------------------------------------------ reading

    def phase(self, via_index: int) -> GainPhase:
        return GainPhase.AVERAGING if self._count[via_index] > 0 else GainPhase.FAST

    def gain(self, via_index: int) -> float:
        """The gain the next error of ``via_index`` gets (without taking one)."""
        m = int(self._count[via_index])
        return 1.0 if m == 0 else max(self.floor, 1.0 / (m + 1))

    @property
    def noise(self) -> FloatArray | None:
        """The pooled noise deviation per coordinate, or None while too few errors are in."""
        if len(self._noise) < max(2, self.n // 2):
            return None
        squares = np.array(self._noise)
        sigma: FloatArray = np.sqrt(np.median(squares, axis=0) / _CHI2_1_MEDIAN)
        return sigma

    # ------------------------------------------------------------------ the schedule

    def restart(self) -> None:
        """A lasting change: every via-point back to the fast phase (``k = 1``)."""
        self._count[:] = 0
        self._previous = [None] * self.n
        self._rule.clear()
        self.restarts += 1

    def observe(self, cycle: int, via_index: int, error: ArrayLike) -> float:
        """Take the measured error of ``via_index``; return the gain it is learned with."""
        if not 0 <= int(via_index) < self.n:
            raise ValueError(f"via_index must be in [0, {self.n}), got {via_index!r}")
        i = int(via_index)
        e = np.asarray(error, dtype=float).reshape(-1)
        if e.shape != (self.dim,):
            raise ShapeError(f"error must have shape ({self.dim},), got {np.shape(error)}")
        check_finite(e, "error")
        sigma = self.noise
        unit: FloatArray = (np.asarray(self.scale, dtype=float) if sigma is None
                            else np.maximum(sigma, 1e-300))
        size = float(np.linalg.norm(e / unit)) / math.sqrt(self.dim)
        m = int(self._count[i])
        if m > 0 and sigma is not None:
            if size > self.change_z:
                if self._rule.push(cycle, i, e, unit) is not None:
                    self.restart()
                    m = 0
            else:
                self._rule.clear()
        previous = self._previous[i]
        self._previous[i] = e.copy()
        if m == 0:
            contracting = previous is None or (
                float(np.linalg.norm(e / unit)) <= self.fast_ratio
                * float(np.linalg.norm(previous / unit)))
            within_noise = sigma is not None and size <= self.noise_z
            if contracting and not within_noise:
                return 1.0
            self._count[i] = 1  # this error starts the average: its gain is 1/1
            if previous is not None:  # learned at k = 1 last cycle: noise of 2 sigma^2
                self._noise.append(e * e / 2)
            return 1.0
        self._noise.append(e * e * m / (m + 1))
        k = max(self.floor, 1.0 / (m + 1))
        self._count[i] = m + 1
        return k


def gain_schedule(kind: GainSchedule | str, n: int, dim: int,
                  scale: ArrayLike | None = None) -> ConstantGain | DecreasingGain:
    """The schedule ``kind`` for ``n`` via-points of ``dim`` coordinates."""
    try:
        which = GainSchedule(kind)
    except ValueError:
        raise ValueError(f"gain schedule {kind!r}; expected one of "
                         f"{', '.join(GainSchedule)}") from None
    if which == GainSchedule.CONSTANT:
        return ConstantGain(n, dim)
    return DecreasingGain(n, dim, None if scale is None else np.asarray(scale, dtype=float))
