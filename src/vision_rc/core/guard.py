"""Safety around the learning law: bounded corrections and a divergence guard.

What a plant engineer asks for before an outer loop may move a real robot:

* :class:`DeviationLimit` bounds how far any control point may move from its nominal
  value (for example 50 mm and 5 deg in the workspace). A correction that would go
  further is scaled back onto the limit, per group of coordinates, and reported.
* :class:`DivergenceGuard` watches one error figure per cycle. When it grows for
  ``patience`` cycles running, learning freezes and the best control points seen so far
  come back; the decision says so. It stays frozen until :meth:`DivergenceGuard.reset`.
* :class:`StepDetector` watches the via-point errors as they arrive and tells a lasting
  step (the camera was bumped, a fixture moved) from a single outlier: a step is
  ``persist`` consecutive via-points whose error jumped, against the same via-point one
  cycle earlier, by more than ``threshold`` in a consistent direction. The rule itself
  (``persist`` aligned jumps in a row) is :class:`StepPersistence`, which the rc
  service's outlier gate shares.

All are pure functions of their inputs and explicit state.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from vision_rc.core._validate import check_finite
from vision_rc.errors import ShapeError

__all__ = ["DeviationLimit", "DivergenceGuard", "GuardDecision", "StepDetector", "StepEvent",
           "StepPersistence"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class DeviationLimit:
    """Per-group bound on ``|p - p_nominal|`` (Euclidean norm inside each group).

    ``groups`` holds ``(start, stop, limit)``: coordinates ``start:stop`` of every
    control point may deviate by at most ``limit`` (their units).
    """

    groups: tuple[tuple[int, int, float], ...]

    def __post_init__(self) -> None:
        for start, stop, limit in self.groups:
            if not (0 <= start < stop) or not (math.isfinite(limit) and limit > 0):
                raise ValueError(
                    f"DeviationLimit group ({start}, {stop}, {limit}) must have "
                    "0 <= start < stop and a positive finite limit"
                )

    @classmethod
    def workspace(cls, position_m: float = 0.05, rotation_rad: float = math.radians(5.0)
                  ) -> DeviationLimit:
        """6-D pose control points ``[x, y, z, rx, ry, rz]``: position and rotation bound."""
        return cls(((0, 3, float(position_m)), (3, 6, float(rotation_rad))))

    @classmethod
    def per_axis(cls, limit: float, dim: int) -> DeviationLimit:
        """Each coordinate on its own (joint space: ``limit`` rad per joint)."""
        return cls(tuple((i, i + 1, float(limit)) for i in range(dim)))

    @property
    def dim(self) -> int:
        return max(stop for _, stop, _ in self.groups)

    def clamp(self, control_points: ArrayLike, nominal: ArrayLike
              ) -> tuple[FloatArray, NDArray[np.bool_]]:
        """``(bounded control points, which points were bounded)`` for ``(n, dim)`` input."""
        P = np.asarray(control_points, dtype=float)
        P0 = np.asarray(nominal, dtype=float)
        if P.ndim != 2 or P.shape != P0.shape or P.shape[1] < self.dim:
            raise ShapeError(
                f"control_points {P.shape} and nominal {P0.shape} must be equal (n, dim) "
                f"with dim >= {self.dim}"
            )
        check_finite(P, "control_points")
        out = P.copy()
        hit = np.zeros(P.shape[0], dtype=bool)
        for start, stop, limit in self.groups:
            delta = P[:, start:stop] - P0[:, start:stop]
            norm = np.linalg.norm(delta, axis=1)
            over = norm > limit
            if over.any():
                scale = limit / norm[over]
                out[over, start:stop] = P0[over, start:stop] + delta[over] * scale[:, None]
                hit |= over
        return out, hit


@dataclass(frozen=True)
class GuardDecision:
    """What the guard decided after a cycle."""

    frozen: bool
    restored: FloatArray | None  # control points to go back to, when it just froze
    reason: str


@dataclass
class DivergenceGuard:
    """Freeze learning when the error grows ``patience`` cycles running.

    Feed it once per completed cycle with that cycle's error figure (e.g. the RMS of the
    measured via-point errors) and the control points that produced it.
    """

    patience: int = 2
    #: relative growth that counts as growing (noise below it is ignored)
    tolerance: float = 0.05
    frozen: bool = False
    best_metric: float = math.inf
    best_control_points: FloatArray | None = None
    best_cycle: int = -1
    _last: float = field(default=math.inf, repr=False)
    _growing: int = field(default=0, repr=False)

    def __post_init__(self) -> None:
        if self.patience < 1:
            raise ValueError(f"patience must be >= 1 cycle, got {self.patience}")
        if not (0.0 <= self.tolerance < 1.0):
            raise ValueError(f"tolerance must be in [0, 1), got {self.tolerance}")

    def observe(self, cycle: int, metric: float, control_points: ArrayLike) -> GuardDecision:
        if not math.isfinite(metric) or metric < 0:
            raise ValueError(f"metric must be a finite non-negative number, got {metric!r}")
        P = np.asarray(control_points, dtype=float)
        check_finite(P, "control_points")
        if self.frozen:
            return GuardDecision(True, None, "learning frozen (divergence guard)")
        if metric < self.best_metric:
            self.best_metric = metric
            self.best_control_points = P.copy()
            self.best_cycle = cycle
        if metric > self._last * (1.0 + self.tolerance):
            self._growing += 1
        else:
            self._growing = 0
        self._last = metric
        if self._growing >= self.patience:
            self.frozen = True
            reason = (f"via-point error grew {self._growing} cycles running (now {metric:.3g}, "
                      f"best {self.best_metric:.3g} in cycle {self.best_cycle}): learning "
                      f"frozen, control points of cycle {self.best_cycle} restored")
            best = None if self.best_control_points is None else self.best_control_points.copy()
            return GuardDecision(True, best, reason)
        return GuardDecision(False, None, "ok")

    def reset(self) -> None:
        """Unfreeze (an operator's decision); the best-so-far record is kept."""
        self.frozen = False
        self._growing = 0
        self._last = math.inf


@dataclass(frozen=True)
class StepEvent:
    """A lasting step change in the measured via-point errors."""

    cycle: int
    via_index: int  # first via-point of the run that confirmed it
    step: FloatArray  # mean jump over the run (error units)


@dataclass
class StepPersistence:
    """The persistence rule that tells a lasting step from an outlier.

    Feed it every jump beyond its gate (:meth:`push`) and :meth:`clear` it on a
    measurement within the gate. ``persist`` jumps in a row, each in the direction of the
    run's mean jump so far (cosine >= ``min_alignment``, measured on ``jump / scale``), are
    a lasting step; a jump against the run starts a new one. Missing measurements neither
    confirm nor break a run (the caller does not feed them). Both
    :class:`StepDetector` and the rc service's outlier gate use it.
    """

    persist: int = 4
    #: cosine between a jump and the run's mean jump that still counts as the same step
    min_alignment: float = 0.8
    _run: list[tuple[int, int, FloatArray]] = field(default_factory=list, repr=False)

    def __post_init__(self) -> None:
        if self.persist < 1:
            raise ValueError(f"persist must be >= 1 jump, got {self.persist}")

    def clear(self) -> None:
        """A measurement within the gate: the run is broken."""
        self._run.clear()

    def push(self, cycle: int, via_index: int, jump: FloatArray,
             scale: FloatArray | None = None) -> tuple[StepEvent, frozenset[int]] | None:
        """One jump beyond the gate; ``(the step, via indices of the run)`` once it
        confirms a lasting step (the run is then cleared), else None.

        ``scale``: per-coordinate units in which the alignment is measured (None: as is).
        """
        if self._run:
            mean = np.mean([j for _, _, j in self._run], axis=0)
            unit = jump
            if scale is not None:
                mean, unit = mean / scale, jump / scale
            cos = float(unit @ mean) / (float(np.linalg.norm(unit))
                                        * float(np.linalg.norm(mean)) + 1e-300)
            if cos < self.min_alignment:
                self._run.clear()
        self._run.append((cycle, via_index, jump))
        if len(self._run) < self.persist:
            return None
        first_cycle, first_via, _ = self._run[0]
        step = np.mean([j for _, _, j in self._run], axis=0)
        vias = frozenset(k for _, k, _ in self._run)
        self._run.clear()
        return StepEvent(first_cycle, first_via, step), vias


@dataclass
class StepDetector:
    """Detect a lasting step in the via-point errors, ignore isolated outliers.

    ``threshold`` is in error units (per coordinate group norm is not needed: the whole
    vector's norm is used); ``persist`` is how many consecutive measured via-points must
    agree (the rule of :class:`StepPersistence`). Missing via-points neither confirm nor
    break a run.
    """

    threshold: float
    persist: int = 4
    #: cosine between a jump and the run's mean jump that still counts as the same step
    min_alignment: float = 0.8
    _previous: dict[int, FloatArray] = field(default_factory=dict, repr=False)
    _rule: StepPersistence = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.threshold) and self.threshold > 0):
            raise ValueError(f"threshold must be positive and finite, got {self.threshold!r}")
        if self.persist < 2:
            raise ValueError(f"persist must be >= 2 via-points, got {self.persist}")
        self._rule = StepPersistence(self.persist, self.min_alignment)

    def observe(self, cycle: int, via_index: int, error: ArrayLike,
                correction: ArrayLike | None = None) -> StepEvent | None:
        """Take one measured via-point error; return a :class:`StepEvent` once confirmed.

        While learning, pass ``correction``: how much the control-point update applied
        since this via-point's last measurement should have moved it, in error units
        (e.g. the via-point weights applied to the control-point change). The jump is then
        measured against the error that update predicts, not against the old error.
        """
        e = np.asarray(error, dtype=float).reshape(-1)
        check_finite(e, "error")
        before = self._previous.get(via_index)
        self._previous[via_index] = e.copy()
        if before is None:
            return None
        if correction is not None:
            c = np.asarray(correction, dtype=float).reshape(-1)
            check_finite(c, "correction")
            before = before - c
        jump = e - before
        if float(np.linalg.norm(jump)) <= self.threshold:
            self._rule.clear()
            return None
        confirmed = self._rule.push(cycle, via_index, jump)
        if confirmed is None:
            return None
        event, stepped = confirmed
        # the new level is now the reference: via-points not yet seen since the step
        # are expected to carry it too, so the same step is reported once
        for k in self._previous:
            if k not in stepped:
                self._previous[k] = self._previous[k] + event.step
        return event
