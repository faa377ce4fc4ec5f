"""The learning law (20); its stability analysis (16)-(22) is :mod:`vision_rc.core.stability`.

After each cycle the control points move by ``Kp H(z_N)`` applied to the via-point
errors: ``p_{i,j} = p_{i,j-1} + Kp sum_l h(l) e_{i-l,j-1}``. Errors are keyed by
``(cycle, via_index)``: the error of via-point ``i`` in cycle ``j`` corrects the control
points around ``i`` for cycle ``j+1``, whenever it arrives within that cycle.

Two forms, one law:

* cycle form -- :meth:`BSplineRC.update` takes the ``(n, dim)`` errors of a cycle and
  returns the next control points;
* streaming form -- :meth:`BSplineRC.observe` takes one error as it arrives and
  :meth:`BSplineRC.next_control_point` hands out the control points in generator
  order. A correction whose target control point was already handed out (the error came
  late) is applied to that control point's next pass, never lost and never applied
  twice.

Where the window of ``H`` crosses the end of a cycle the two views differ, and
``seam`` chooses:

* ``seam="cycle"`` (default) wraps the window inside the cycle (the ILC view, eq. 21):
  the error of via-point ``k`` in cycle ``j`` corrects control point ``(k + l) mod n`` of
  cycle ``j + 1``. When every error of a cycle arrives before the next cycle's control
  points are taken, the streaming form gives exactly the control points of
  :meth:`BSplineRC.update`.
* ``seam="continuous"`` runs eq. (20) on the knot stream (the RC view, eq. 15): the
  error at stream knot ``s = j n + k`` corrects the control point at stream knot
  ``s + n + l``, so near the seam it lands in cycle ``j`` or ``j + 2``. This is a
  time-invariant loop on the stream, the one the stability analysis describes exactly,
  and the better choice on a robot that runs cycles back to back: with the generator's
  delay of ``m`` knots the last errors of a cycle arrive after the first control points
  of the next one have been sent, and the cycle view has to carry them a whole cycle.
"""

from __future__ import annotations

import numbers

import numpy as np
from numpy.typing import ArrayLike, NDArray

from vision_rc.core._validate import check_degree, check_finite, check_kp, check_r
from vision_rc.core.bspline import (
    interpolation_fir,
    periodic_control_points,
)
from vision_rc.errors import ShapeError

__all__ = ["BSplineRC"]

FloatArray = NDArray[np.float64]
ComplexArray = NDArray[np.complex128]

#: slots of the streaming form's ring of pending corrections (> the 5 cycles alive)
_RING = 8


def _as_points(values: ArrayLike, name: str) -> tuple[FloatArray, bool]:
    arr = np.asarray(values, dtype=float)
    if arr.ndim == 1:
        return arr[:, None], True
    if arr.ndim != 2:
        raise ShapeError(f"{name} must have shape (n,) or (n, dim), got {arr.shape}")
    return arr, False


def _correction_matrix(n: int, degree: int, r: int | None) -> FloatArray:
    """Circulant ``C`` with ``delta_p = C @ e`` (before ``Kp``)."""
    if r is None:
        return periodic_control_points(np.eye(n), degree)
    taps = interpolation_fir(degree, r)
    C = np.zeros((n, n))
    rows = np.arange(n)
    for lag, h in zip(range(-r, r + 1), taps, strict=True):
        np.add.at(C, (rows, (rows - lag) % n), h)
    return C


class BSplineRC:
    """B-spline repetitive controller: via-point errors in, control points out.

    Parameters
    ----------
    via_points:
        ``(n,)`` or ``(n, dim)`` desired via-points, one per knot, periodic.
    degree:
        odd spline degree (3 default, 5 supported, any odd ``d``).
    kp:
        learning gain: a positive scalar or a ``(dim, dim)`` matrix (paper: ``Kp = I6``).
    r:
        half-length of the FIR ``H`` (eq. 10; ``r = 4`` in the paper), or ``None`` for the
        exact periodic inverse (eq. 8).
    seam:
        how the streaming form treats the window of ``H`` across the end of a cycle:
        ``"cycle"`` (same control points as :meth:`update`) or ``"continuous"`` (eq. 20 on
        the knot stream); see the module docstring.
    """

    def __init__(
        self,
        via_points: ArrayLike,
        degree: int = 3,
        kp: ArrayLike = 1.0,
        r: int | None = 4,
        *,
        seam: str = "cycle",
    ) -> None:
        check_degree(degree)
        if seam not in ("cycle", "continuous"):
            raise ValueError(f"seam must be 'cycle' or 'continuous', got {seam!r}")
        self.seam = seam
        Q, self._squeeze = _as_points(via_points, "via_points")
        n, dim = Q.shape
        check_finite(Q, "via_points")
        if n < degree + 1:
            raise ValueError(
                f"via_points has {n} points; degree {degree} needs at least {degree + 1}"
            )
        self.degree = degree
        self.r = check_r(r, n, degree)
        self.kp = check_kp(kp, dim)
        self.n = n
        self.dim = dim
        self.via_points = Q.copy()
        self.via_points.setflags(write=False)
        self.nominal_control_points = periodic_control_points(Q, degree)
        self.nominal_control_points.setflags(write=False)
        self._points = self.nominal_control_points.copy()
        self._C = _correction_matrix(n, degree, self.r)
        # streaming: for each via index, where its error goes -- (cycle offset, rows,
        # weights) per target cycle, worked out once
        self._scatter = [self._scatter_plan(k) for k in range(n)]
        self.cycle = 0
        # streaming state
        self._next_index = 0
        self._next_cycle = 0
        # corrections waiting for their control point, by target cycle modulo _RING:
        # targets alive at once lie in [next_cycle - 2, next_cycle + 2]
        self._due = np.zeros((_RING, n, dim))
        self._seen: set[tuple[int, int]] = set()

    # ------------------------------------------------------------------ cycle form

    @property
    def control_points(self) -> FloatArray:
        """Current control points (a copy), in the shape the via-points were given."""
        out = self._points.copy()
        return out[:, 0] if self._squeeze else out

    def correction(self, errors: ArrayLike, valid: ArrayLike | None = None) -> FloatArray:
        """``Kp H e``: the control-point change one cycle of ``errors`` asks for."""
        E = self._errors(errors, valid)
        delta = self._C @ E
        if isinstance(self.kp, float):
            delta *= self.kp
        else:
            delta = delta @ self.kp.T
        return delta

    def update(self, errors: ArrayLike, valid: ArrayLike | None = None) -> FloatArray:
        """One cycle of eq. (20). ``errors`` = via-point minus measured, ``(n, dim)``.

        Entries whose ``valid`` flag is False are left out of the update (they may hold
        NaN); they are not zero errors. Returns the new control points. Nothing changes
        if the input is refused.
        """
        delta = self.correction(errors, valid)
        self._points = self._points + delta
        self.cycle += 1
        return self.control_points

    def _errors(self, errors: ArrayLike, valid: ArrayLike | None) -> FloatArray:
        E = np.asarray(errors, dtype=float)
        if self._squeeze and E.ndim == 1:
            E = E[:, None]
        if E.shape != (self.n, self.dim):
            want = f"({self.n},)" if self._squeeze else f"({self.n}, {self.dim})"
            raise ShapeError(f"errors must have shape {want}, got {np.shape(errors)}")
        if valid is None:
            check_finite(E, "errors")
            return E
        mask = np.asarray(valid)
        if mask.shape != (self.n,) or mask.dtype != np.bool_:
            raise ShapeError(
                f"valid must be a boolean array of shape ({self.n},), got "
                f"{mask.dtype} {mask.shape}"
            )
        check_finite(E[mask], "errors[valid]")
        return np.where(mask[:, None], E, 0.0)

    def set_control_point(self, via_index: int, point: ArrayLike) -> None:
        """Overwrite one control point (a safety layer bounding it, without wind-up).

        Corrections already waiting for it still apply on its next pass.
        """
        if not 0 <= int(via_index) < self.n:
            raise ValueError(f"via_index must be in [0, {self.n}), got {via_index!r}")
        p = np.asarray(point, dtype=float).reshape(-1)
        if p.shape != (self.dim,):
            raise ShapeError(f"point must have shape ({self.dim},), got {np.shape(point)}")
        check_finite(p, "point")
        self._points[int(via_index)] = p

    def replace_control_points(self, control_points: ArrayLike) -> None:
        """Go to ``control_points`` (restored after divergence, or loaded after training).

        Corrections not yet applied are dropped: they were computed for the old points.
        """
        P, _ = _as_points(control_points, "control_points")
        if P.shape != (self.n, self.dim):
            raise ShapeError(f"control_points must have shape ({self.n}, {self.dim}), got "
                             f"{np.shape(control_points)}")
        check_finite(P, "control_points")
        self._points = P.copy()
        self._due[:] = 0.0

    # -------------------------------------------------------------- streaming form

    @property
    def next_index(self) -> int:
        """Via index of the control point :meth:`next_control_point` returns next."""
        return self._next_index

    @property
    def next_cycle(self) -> int:
        """Cycle of the control point :meth:`next_control_point` returns next."""
        return self._next_cycle

    def observe(self, cycle: int, via_index: int, error: ArrayLike) -> None:
        """Take the error of via-point ``via_index`` measured in ``cycle``.

        It corrects the control points of ``cycle + 1``. Refused (``ValueError``, nothing
        changes) for an index out of range, a repeated ``(cycle, via_index)``, a cycle
        whose control points have not been handed out yet, or one more than a cycle old.
        """
        if type(cycle) is bool or not isinstance(cycle, numbers.Integral):
            raise ValueError(f"cycle must be an integer, got {cycle!r}")
        if (type(via_index) is bool or not isinstance(via_index, numbers.Integral)
                or not 0 <= via_index < self.n):
            raise ValueError(f"via_index must be an integer in [0, {self.n}), got {via_index!r}")
        cycle, via_index = int(cycle), int(via_index)
        e = np.asarray(error, dtype=float).reshape(-1)
        if e.shape != (self.dim,):
            raise ShapeError(f"error must have shape ({self.dim},), got {np.shape(error)}")
        if not np.isfinite(e).all():
            check_finite(e, "error")  # raises with the index
        ahead = cycle == self._next_cycle and via_index >= self._next_index
        if cycle > self._next_cycle or ahead:
            raise ValueError(
                f"error for (cycle {cycle}, via {via_index}) is from the future: control "
                f"point (cycle {self._next_cycle}, via {self._next_index}) is the next to be "
                "handed out"
            )
        if cycle < self._next_cycle - 1:
            raise ValueError(
                f"error for cycle {cycle} is stale: cycle {self._next_cycle} is running, "
                f"errors older than cycle {self._next_cycle - 1} are not applied"
            )
        key = (cycle, via_index)
        if key in self._seen:
            raise ValueError(f"error for (cycle {cycle}, via {via_index}) was already observed")
        self._seen.add(key)
        self._scatter_error(cycle, via_index, e)

    def revise(self, cycle: int, via_index: int, change: ArrayLike) -> None:
        """Add ``change`` to the error of via-point ``via_index`` observed in ``cycle``: the
        same as if the error had been that much larger when it was observed, for the
        control points not handed out yet. Those already out do not get it (unlike a
        late :meth:`observe`, nothing rolls forward): the next cycle measures what they
        left and learns it from there, which a rolled-forward share would count twice.
        For a term that was filled in and later turned out measurable (a held-back error
        that a confirmed step shows was real). Refused (``ValueError``) for an error not
        observed, or one more than a cycle old."""
        key = (int(cycle), int(via_index))
        if key not in self._seen:
            raise ValueError(f"no error of (cycle {cycle}, via {via_index}) was observed to "
                             "revise (observe it instead)")
        if key[0] < self._next_cycle - 1:
            raise ValueError(f"error for cycle {cycle} is stale: cycle {self._next_cycle} is "
                             f"running, errors older than cycle {self._next_cycle - 1} are not "
                             "applied")
        d = np.asarray(change, dtype=float).reshape(-1)
        if d.shape != (self.dim,):
            raise ShapeError(f"change must have shape ({self.dim},), got {np.shape(change)}")
        check_finite(d, "change")
        self._scatter_error(*key, d, pending_only=True)

    def _scatter_error(self, cycle: int, via_index: int, e: FloatArray,
                       pending_only: bool = False) -> None:
        """Eq. (20)'s share of ``e`` onto every control point it corrects (``pending_only``:
        onto those not handed out yet)."""
        gained = e * self.kp if isinstance(self.kp, float) else self.kp @ e
        due = self._due
        for offset, rows, weights in self._scatter[via_index]:
            target = cycle + offset
            if pending_only:
                if target < self._next_cycle:
                    continue
                if target == self._next_cycle:  # rows before next_index are out already
                    start = max(rows.start, self._next_index)
                    if start >= rows.stop:
                        continue
                    weights = weights[start - rows.start:]
                    rows = slice(start, rows.stop)
            due[target % _RING, rows] += weights * gained

    def _scatter_plan(self, via_index: int) -> list[tuple[int, slice, FloatArray]]:
        # (cycle offset, contiguous rows, weights) for every control point this via
        # index's error corrects
        column = self._C[:, via_index]
        targets = np.flatnonzero(column)
        if self.seam == "cycle":
            offsets = np.ones(targets.shape, dtype=int)
        else:
            lag = (targets - via_index + self.n // 2) % self.n - self.n // 2
            offsets = 1 + (via_index + lag) // self.n
        plan = []
        for off in np.unique(offsets):
            rows = targets[offsets == off]
            breaks = np.flatnonzero(np.diff(rows) != 1) + 1
            for run in np.split(rows, breaks):
                sl = slice(int(run[0]), int(run[-1]) + 1)
                plan.append((int(off), sl, column[sl][:, None].copy()))
        return plan

    def next_control_point(self) -> FloatArray:
        """The next control point in generator order, with every correction due to it."""
        i, c = self._next_index, self._next_cycle
        due = self._due
        point = self._points[i]
        for target in (c - 2, c - 1, c):  # late ones roll forward onto this pass
            slot = due[target % _RING, i]
            point += slot
            slot[:] = 0.0
        out = self._points[i].copy()
        self._next_index += 1
        if self._next_index == self.n:
            self._next_index = 0
            self._next_cycle += 1
            self._seen = {k for k in self._seen if k[0] >= self._next_cycle - 1}
        result: FloatArray = out[:1] if self._squeeze else out
        return result
