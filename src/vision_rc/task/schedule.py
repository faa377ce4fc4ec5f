"""The run's clock: which sample is via-point ``i`` of cycle ``j``, and back.

One :class:`Schedule` is shared by the in-process runner, the sim, the tracker, the rc and
the report (docs/architecture.md §4, "Clocks and indices"). With control point ``k`` (stream
order, ``k = cycle n + via_index``) entering the generator at knot
``first_cyclic_knot + k``, the generator's output reaches that via-point ``m = (d + 1) / 2``
knots later.
"""

from __future__ import annotations

from dataclasses import dataclass

from vision_rc.errors import ShapeError

__all__ = ["Schedule"]


@dataclass(frozen=True)
class Schedule:
    """Sample bookkeeping shared by sim, tracker and rc (docs/architecture.md §4).

    Knot ``s`` covers samples ``[s N, (s+1) N)``. Knots ``0 .. lead_in_knots - 1`` bring
    the robot from home to the start of the path (a joint-space move, then a hold); the
    next ``warm_up_knots`` run the last control points of the nominal cycle so the
    start-up transient has died out before cycle 0 is measured. The rc pushes cyclic
    control point ``j`` at knot ``first_cyclic_knot + j`` and the generator reaches
    via-point ``i`` of cycle ``c`` (stream index ``j = c n + i``) ``m`` knots later, at
    sample :meth:`via_sample`. The in-process runs (``vision-rc run``, the lag demo) have
    no lead-in: :meth:`in_process`.
    """

    n: int
    N: int
    degree: int
    lead_in_knots: int
    Ts_ns: int
    warm_up_knots: int = 0

    def __post_init__(self) -> None:
        if self.degree < 1 or self.degree % 2 == 0:
            raise ShapeError(f"degree must be odd for via-points on knots, got {self.degree}")
        for name in ("n", "N", "Ts_ns"):
            if getattr(self, name) < 1:
                raise ShapeError(f"{name} must be >= 1, got {getattr(self, name)}")
        for name in ("lead_in_knots", "warm_up_knots"):
            if getattr(self, name) < 0:
                raise ShapeError(f"{name} must be >= 0, got {getattr(self, name)}")

    @classmethod
    def in_process(cls, n: int, N: int, degree: int, Ts_ns: int = 1) -> Schedule:
        """The clock of a run without lead-in: cyclic control point 0 enters the generator
        at sample 0 (and the generator starts on the periodic path)."""
        return cls(n, N, degree, lead_in_knots=0, Ts_ns=Ts_ns)

    @property
    def m(self) -> int:
        """Knots from a control point entering the generator to its via-point."""
        return (self.degree + 1) // 2

    @property
    def first_cyclic_knot(self) -> int:
        """The knot at which control point 0 of cycle 0 enters the generator."""
        return self.lead_in_knots + self.warm_up_knots

    @property
    def first_via_knot(self) -> int:
        """The knot at whose first sample via-point 0 of cycle 0 is reached."""
        return self.first_cyclic_knot + self.m

    def end_knot(self, cycles: int) -> int:
        """The knot at which via-point 0 of cycle ``cycles`` is reached: knots
        ``0 .. end_knot(cycles) - 1`` complete cycles ``0 .. cycles - 1``."""
        return self.first_via_knot + cycles * self.n

    def via_sample(self, cycle: int, via_index: int) -> int:
        """The sample at which via-point ``via_index`` of ``cycle`` is reached (any
        integers: the rc checks a received error's stamp against it)."""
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
        """``(cycle, via_index)`` if ``stamp_ns`` is exactly a via-point instant."""
        if stamp_ns % self.Ts_ns:
            return None
        return self.via_at(stamp_ns // self.Ts_ns)

    @property
    def knot_ns(self) -> int:
        """One knot span in ns: the time between two via-point instants."""
        return self.N * self.Ts_ns

    def via_stamp(self, cycle: int, via_index: int) -> int:
        """The instant (ns) of via-point ``via_index`` of ``cycle``."""
        return self.via_sample(cycle, via_index) * self.Ts_ns

    def nearest_via(self, stamp_ns: int, tolerance_ns: int) -> tuple[int, int, int] | None:
        """``(cycle, via_index, offset_ns)`` of the via-point instant nearest ``stamp_ns``
        if it is at most ``tolerance_ns`` away and of a cycle >= 0, else None.

        ``offset_ns = stamp_ns - instant`` (negative: the frame is early). A stamp exactly
        half-way between two instants goes to the earlier one. Integer arithmetic: a stamp
        on an instant has offset 0 exactly, and then this agrees with
        :meth:`via_at_stamp` (a free-running camera, docs/architecture.md §4).
        """
        if tolerance_ns < 0:
            raise ShapeError(f"tolerance_ns must be >= 0, got {tolerance_ns}")
        knot = self.knot_ns
        j, offset = divmod(stamp_ns - self.first_via_knot * knot, knot)
        if 2 * offset > knot:
            j, offset = j + 1, offset - knot
        if j < 0 or abs(offset) > tolerance_ns:
            return None
        cycle, via = divmod(j, self.n)
        return cycle, via, offset

    def path_phase(self, sample: int) -> int:
        """Where ``sample`` falls in one period of the desired path (``n N`` samples; 0 is
        via-point 0), also before cycle 0 (the generator is on the path from the start
        of an in-process run)."""
        return (sample - self.first_via_knot * self.N) % (self.n * self.N)

    def cycle_at(self, sample: int) -> tuple[int, int] | None:
        """``(cycle, path phase)`` of ``sample``, None before cycle 0."""
        offset = sample - self.first_via_knot * self.N
        if offset < 0:
            return None
        cycle, phase = divmod(offset, self.n * self.N)
        return cycle, phase

    def path_index(self, sample: int) -> int | None:
        """Index into one period of the desired path (``n N`` samples), None in the lead-in."""
        at = self.cycle_at(sample)
        return None if at is None else at[1]
