"""The section III-C test case: trajectory, load disturbance and time base.

``Ts = 0.1 ms``, ``T = 10 ms`` (``N = 100``), ``n = 50`` via-points, ``Ttot = 0.5 s``, as
in the paper. The trajectory of [20] is not published in a form that can be copied, so
the bench uses a smooth periodic motion of the same kind, a sum of three harmonics of
the 2 Hz cycle (-1.35 .. +0.85 rad, peak speed 22 rad/s), sampled into the 50 via-points;
the reference every controller is asked to follow is the periodic cubic B-spline
through them (the curve the paper's generator produces).

The load is a periodic torque of the driven mechanism, a sum of harmonics 1, 2, 3 and 20
of the cycle (10 mNm scale, a third of the motor's rated torque; the 20th harmonic,
40 Hz, lies between the knot rate's harmonics that a 10 ms knot span can still shape).

Time base (shared by all controllers): global sample ``k``, knot span ``kappa = k // N``.
The generator delay is ``m = 2`` knots, so via-point ``i`` of cycle ``j`` is due at
sample ``(j n + i + m) N`` and cycle ``j`` is the window of samples
``[(j n + m) N, ((j+1) n + m) N)``. The run starts at sample 0 on the periodic steady
state of the nominal setpoint and load, ``m`` knot spans before cycle 0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from vision_rc.core import knot_delay, periodic_control_points, sample_periodic
from vision_rc.errors import ConfigError
from vision_rc.plants.servo import LiftedServo, ServoDrive

__all__ = ["ServoScenario", "paper_scenario"]

FloatArray = NDArray[np.float64]

#: (harmonic, amplitude rad, phase rad) of the motion
TRAJECTORY_HARMONICS = ((1, 1.0, 0.0), (2, 0.3, 0.8), (3, 0.1, 2.0))
#: (harmonic, amplitude N m, phase rad) of the load torque
LOAD_HARMONICS = ((1, 6e-3, 0.3), (2, 2.5e-3, 1.4), (3, 1e-3, 2.2), (20, 0.5e-3, 0.7))


@dataclass(frozen=True)
class ServoScenario:
    """One servo, one periodic trajectory and load; everything a run needs to start."""

    drive: ServoDrive
    via_points: FloatArray  #: (n,) rad
    N: int
    degree: int
    load_torque: FloatArray  #: (n*N,) N m over one cycle window, sample s of the window
    nominal_control_points: FloatArray = field(init=False)
    path: FloatArray = field(init=False)  #: (n*N,) the B-spline through the via-points
    lifted: LiftedServo = field(init=False, repr=False)
    initial_state: FloatArray = field(init=False, repr=False)
    _span_setpoints: FloatArray = field(init=False, repr=False)
    _span_torques: FloatArray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        n = self.via_points.shape[0]
        if self.via_points.ndim != 1 or n < self.degree + 1:
            raise ConfigError(f"via_points must have shape (n,) with n > degree, got "
                              f"{self.via_points.shape}")
        if self.load_torque.shape != (n * self.N,):
            raise ConfigError(f"load_torque must have shape ({n * self.N},), got "
                              f"{self.load_torque.shape}")
        m = knot_delay(self.degree)
        if m != int(m):
            raise ConfigError(f"the bench needs an odd degree (integer delay), got {self.degree}")
        P = periodic_control_points(self.via_points, self.degree)
        path = sample_periodic(P, self.degree, self.N)
        object.__setattr__(self, "nominal_control_points", P)
        object.__setattr__(self, "path", path)
        object.__setattr__(self, "lifted", self.drive.lifted(self.N))
        # periodic steady state at sample 0, i.e. m knot spans before the cycle-0 window
        inputs = np.stack([self.setpoint_window(0, n * self.N), self.torque_window(0, n * self.N)],
                          axis=1)
        object.__setattr__(self, "initial_state", self.drive.periodic_state(inputs))
        # one row per knot span of the cycle window (read-only views, no copies per call)
        spans = path.reshape(n, self.N).copy()
        torques = self.load_torque.reshape(n, self.N).copy()
        spans.setflags(write=False)
        torques.setflags(write=False)
        object.__setattr__(self, "_span_setpoints", spans)
        object.__setattr__(self, "_span_torques", torques)

    @property
    def n(self) -> int:
        return int(self.via_points.shape[0])

    @property
    def m(self) -> int:
        return int(knot_delay(self.degree))

    @property
    def Ts(self) -> float:
        return self.drive.Ts

    @property
    def T(self) -> float:
        return self.N * self.drive.Ts

    @property
    def period_samples(self) -> int:
        return self.n * self.N

    @property
    def Ttot(self) -> float:
        return self.period_samples * self.drive.Ts

    def _phase(self, start: int, stop: int) -> NDArray[np.int64]:
        return (np.arange(start, stop) - self.m * self.N) % self.period_samples

    def setpoint_window(self, start: int, stop: int) -> FloatArray:
        """Nominal setpoint (the B-spline path) for global samples ``start .. stop-1``."""
        return np.asarray(self.path[self._phase(start, stop)], dtype=float)

    def torque_window(self, start: int, stop: int) -> FloatArray:
        return np.asarray(self.load_torque[self._phase(start, stop)], dtype=float)

    def span_setpoints(self, span: int) -> FloatArray:
        """Nominal setpoints of knot span ``span`` (``setpoint_window`` of its samples)."""
        out: FloatArray = self._span_setpoints[(span - self.m) % self.n]
        return out

    def span_torques(self, span: int) -> FloatArray:
        out: FloatArray = self._span_torques[(span - self.m) % self.n]
        return out


def _harmonics(t: NDArray[np.floating], period: float,
               terms: tuple[tuple[int, float, float], ...]) -> FloatArray:
    out = np.zeros_like(t)
    for h, amplitude, phase in terms:
        out += amplitude * np.sin(2.0 * math.pi * h * t / period + phase)
    return out


def paper_scenario(drive: ServoDrive | None = None, *, n: int = 50, N: int = 100,
                   degree: int = 3) -> ServoScenario:
    """The bench's case: ``n = 50``, ``N = 100`` at ``Ts = 0.1 ms`` (``Ttot = 0.5 s``)."""
    drive = ServoDrive.standard() if drive is None else drive
    Ttot = n * N * drive.Ts
    t_via = np.arange(n) * (N * drive.Ts)
    via = _harmonics(t_via, Ttot, TRAJECTORY_HARMONICS)
    t = np.arange(n * N) * drive.Ts
    torque = _harmonics(t, Ttot, LOAD_HARMONICS)
    return ServoScenario(drive, via, N, degree, torque)
