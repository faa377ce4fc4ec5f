"""The run's clock: which sample is via-point ``i`` of cycle ``j``, and back.

One :class:`Schedule` is shared by the in-process runner, the sim, the tracker, the rc and
the report (docs/architecture.md, "Clocks and indices"). With control point ``k`` (stream
order, ``k = cycle n + via_index``) entering the generator at knot
``first_cyclic_knot + k``, the generator's output reaches that via-point ``m = (d + 1) / 2``
knots later.
"""

from __future__ import annotations

from dataclasses import dataclass

from vision_rc.errors import ShapeError

__all__ = ["Schedule", "via_sample"]


@dataclass(frozen=True)
class Schedule:
    """Sample bookkeeping shared by sim, tracker and rc (DESIGN §4).

    Knot ``s`` covers samples ``[s N, (s+1) N)``. Knots ``0 .. lead_in_knots - 1`` bring
    the robot from home to the start of the path (a joint-space move, then a hold); the
    next ``warm_up_knots`` run the last control points of the nominal cycle so the
    start-up transient has died out before cycle 0 is measured. The rc pushes cyclic
    control point ``j`` at knot ``first_cyclic_knot + j`` and the generator reaches
    via-point ``i`` of cycle ``c`` (stream index ``j = c n + i``) ``m`` knots later, at
    sample :meth:`via_sample`.
    """

    n: int
    N: int
    degree: int
    lead_in_knots: int
    Ts_ns: int
    warm_up_knots: int = 0

    @property
    def m(self) -> int:
        return (self.degree + 1) // 2

    @property
    def first_cyclic_knot(self) -> int:
        """The knot at which control point 0 of cycle 0 enters the generator."""
        return self.lead_in_knots + self.warm_up_knots

    @property
    def first_via_knot(self) -> int:
        """The knot at whose first sample via-point 0 of cycle 0 is reached."""
        return self.first_cyclic_knot + self.m

    def via_sample(self, cycle: int, via_index: int) -> int:
        return (self.first_via_knot + cycle * self.n + via_index) * self.N

    def via_at(self, sample: int) -> tuple[int, int] | None:
        """``(cycle, via_index)`` if ``sample`` is a via-point instant of a cycle >= 0."""
        if sample % self.N:
            return None
        j = sample // self.N - self.first_via_knot
        if j < 0:
            return None
        cycle, via = divmod(j, self.n)
        return cycle, via

    def via_at_stamp(self, stamp_ns: int) -> tuple[int, int] | None:
        if stamp_ns % self.Ts_ns:
            return None
        return self.via_at(stamp_ns // self.Ts_ns)

    def path_index(self, sample: int) -> int | None:
        """Index into one period of the desired path (``n N`` samples), None in the lead-in."""
        offset = sample - self.first_via_knot * self.N
        return None if offset < 0 else offset % (self.n * self.N)


def via_sample(cycle: int, via_index: int, n: int, N: int, degree: int = 3) -> int:
    """The sample at which via-point ``via_index`` of ``cycle`` is reached, when cyclic
    control point 0 enters the generator at sample 0 (no lead-in): the in-process runner's
    clock, the same :class:`Schedule` with ``lead_in_knots = 0``.
    """
    if degree < 1 or degree % 2 == 0:
        raise ShapeError(f"degree must be odd for via-points on knots, got {degree}")
    if not 0 <= via_index < n:
        raise ShapeError(f"via_index must be in [0, {n}), got {via_index}")
    if cycle < 0:
        raise ShapeError(f"cycle must be >= 0, got {cycle}")
    return Schedule(n, N, degree, lead_in_knots=0, Ts_ns=1).via_sample(cycle, via_index)
