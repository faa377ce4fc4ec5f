"""The rc's outlier gate: single jumps held back, lasting steps accepted."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from vision_rc.core.guard import StepEvent, StepPersistence
from vision_rc.wire.status import Verdict

__all__ = ["OutlierGate"]

FloatArray = NDArray[np.float64]


class OutlierGate:
    """Leave out what cannot be trusted: single jumps held back, lasting steps accepted.

    The prediction for the error of stream knot ``s`` (via-point ``i``) is the last
    trusted error of via-point ``i`` minus what the control points sent since have moved
    that via-point (``commanded(s) - commanded(s_ref)``): the learning's own effect is
    not a jump. The gate is ``position_m`` / ``rotation_rad`` plus ``relative`` times that
    predicted change (a large correction is predicted less exactly). A via-point with no
    trusted error yet (the first cycle) is predicted from the last two trusted errors along
    the path, extrapolated linearly (the errors are smooth along the path), with the gate
    ``spatial`` times the larger of the gate and the extrapolated change (a coarsely
    sampled path varies more from one via-point to the next); with fewer than two trusted
    errors, or none within ``reach`` via-points, it is taken as it is (there is nothing
    to compare it with).

    A jump beyond the gate (position and rotation scaled by their own gates, norm > 1) is
    held back. ``persist`` such jumps in a row, in the same direction (cosine >=
    ``min_alignment``), are a lasting step: the gate reports it, takes the mean jump as
    the new level for every via-point and accepts the confirming measurement; the ones
    before it stay left out. Missing measurements neither confirm nor break a run: the
    rule is :class:`vision_rc.core.guard.StepPersistence`, the one
    :class:`vision_rc.core.StepDetector` uses.
    """

    def __init__(self, position_m: float, rotation_rad: float, persist: int = 4,
                 min_alignment: float = 0.8, *, relative: float = 0.5, spatial: float = 3.0,
                 reach: int = 3) -> None:
        self.scale = np.array([position_m] * 3 + [rotation_rad] * 3)
        self.relative, self.spatial, self.reach = relative, spatial, reach
        self._ref: dict[int, tuple[FloatArray, FloatArray]] = {}  # via -> (error, commanded)
        self._trail: list[tuple[int, FloatArray]] = []  # (stream, error), last two trusted
        self._rule = StepPersistence(persist, min_alignment)

    @property
    def persist(self) -> int:
        return self._rule.persist

    @property
    def trail(self) -> list[tuple[int, FloatArray]]:
        """The last two trusted errors, ``[(stream, error), ...]``, oldest first."""
        return list(self._trail)

    def _gate(self, change: FloatArray) -> FloatArray:
        pos = np.linalg.norm(change[:3]) * self.relative
        rot = np.linalg.norm(change[3:]) * self.relative
        gate: FloatArray = self.scale + np.array([pos] * 3 + [rot] * 3)
        return gate

    def predict(self, via_index: int, commanded: FloatArray, stream: int
                ) -> tuple[FloatArray, FloatArray] | None:
        """``(predicted error, gate)`` of via-point ``via_index`` at ``stream`` from the
        trusted errors alone, or None when there is nothing to predict it from."""
        ref = self._ref.get(via_index)
        if ref is not None:
            change = commanded - ref[1]
            return ref[0] - change, self._gate(change)
        if len(self._trail) > 1 and stream - self._trail[-1][0] <= self.reach:
            (s0, e0), (s1, e1) = self._trail
            slope = (e1 - e0) / (s1 - s0)
            predicted = e1 + slope * (stream - s1)
            # as rough as the path is sampled: the gate opens with the last difference
            rough = np.abs(slope) * (stream - s1)
            trend = np.array([np.linalg.norm(rough[:3])] * 3 + [np.linalg.norm(rough[3:])] * 3)
            spread: FloatArray = self.spatial * np.maximum(self.scale, trend)
            return predicted, spread
        return None

    def check(self, cycle: int, via_index: int, error: FloatArray, commanded: FloatArray,
              stream: int | None = None) -> tuple[Verdict, StepEvent | None]:
        """``(verdict, step event or None)`` for one accepted measurement."""
        s = stream if stream is not None else via_index
        prediction = self.predict(via_index, commanded, s)
        if prediction is None:
            self._trust(via_index, error, commanded, s)
            return Verdict.USED, None
        predicted, gate = prediction
        jump = error - predicted
        scaled = jump / gate
        size = float(np.linalg.norm(scaled))
        if size <= 1.0:
            self._rule.clear()
            self._trust(via_index, error, commanded, s)
            return Verdict.USED, None
        confirmed = self._rule.push(cycle, via_index, jump, self.scale)
        if confirmed is None:
            return Verdict.HELD, None
        event = confirmed[0]
        self._ref = {k: (e + event.step, c) for k, (e, c) in self._ref.items()}
        self._trail = []
        self._trust(via_index, error, commanded, s)
        return Verdict.USED, event

    def _trust(self, via_index: int, error: FloatArray, commanded: FloatArray,
               stream: int) -> None:
        self._ref[via_index] = (error.copy(), commanded.copy())
        self._trail = [*self._trail[-1:], (stream, error.copy())]
