"""Particle swarm based repetitive spline compensator (Basinski, Ufnalski, Grzesiak 2017).

The paper's Fig. 12(b) and ref. [20]: a signal added to the setpoint of the unmodified
servo, one period long, given by a periodic cubic spline through ``D`` equally spaced
node values. A particle swarm searches the node values online: a real plant can try
only one candidate signal per period, so in every cycle one particle's spline is
applied, the cycle's cost is measured, and that particle moves (asynchronous PSO, each
particle in turn). Cost of a cycle:

    J = mean(e^2) + effort_weight * mean(u_c^2)

(``e`` the tracking error over every sample of the cycle, ``u_c`` the compensating
signal: tracking error and control effort, as in [20]).

The search space changes when the disturbance does, so stored memories must fade:
*evaporation*. Before every evaluation all personal-best costs are inflated by
``1 + rate`` (an old best has to keep proving itself), and the rate *grows* (doubling,
up to ``max_rate``) while freshly measured costs are far above what the swarm remembers
(a sign that the plant or the load changed), and decays back to ``base_rate`` otherwise
(the "evaporation rate growth mechanism" of [20]).

This is a reconstruction from the published description, not a copy of the authors'
MATLAB code (ref. [39], not available here). Parameters (:class:`PSOParameters`): 10
nodes, 10 particles, Clerc-Kennedy constriction (inertia 0.7298, acceleration
1.49618 each), velocity clamp at the search half-width, search half-width 1.5 times the
largest error of cycle 0, effort weight 1e-3, evaporation 0.01 base, 0.2 max, growth
when a fresh cost exceeds the remembered best by 50 %. Particle 0 starts at zero (no
compensation) and is the one evaluated in cycle 0; the others start uniformly in half the
search range. Randomness comes from an ``np.random.Generator``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.interpolate import CubicSpline

from vision_rc.errors import ConfigError

__all__ = ["PSOParameters", "PSORepetitiveSplineCompensator"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class PSOParameters:
    nodes: int = 10
    particles: int = 10
    inertia: float = 0.7298
    cognitive: float = 1.49618
    social: float = 1.49618
    range_factor: float = 1.5  #: search half-width / largest |error| of cycle 0
    effort_weight: float = 1e-3
    base_evaporation: float = 0.01
    max_evaporation: float = 0.2
    growth_threshold: float = 1.5  #: fresh cost / remembered best above which rate grows

    def __post_init__(self) -> None:
        if self.nodes < 3:
            raise ConfigError(f"nodes must be >= 3 for a periodic cubic spline, got {self.nodes}")
        if self.particles < 2:
            raise ConfigError(f"particles must be >= 2, got {self.particles}")
        for name in ("inertia", "cognitive", "social", "range_factor", "growth_threshold"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ConfigError(f"PSOParameters.{name} must be positive, got {value!r}")
        if not (0.0 <= self.base_evaporation <= self.max_evaporation):
            raise ConfigError("need 0 <= base_evaporation <= max_evaporation, got "
                              f"{self.base_evaporation} and {self.max_evaporation}")


class PSORepetitiveSplineCompensator:
    """Online PSO over spline node values, one particle evaluated per cycle.

    Use: :meth:`signal` gives the ``(period,)`` compensation for the coming cycle;
    after the cycle, :meth:`finish_cycle` takes its tracking errors and applied signal.
    Cycle 0 applies particle 0 (zero); the search range is set from its errors.
    """

    def __init__(self, period: int, rng: np.random.Generator,
                 parameters: PSOParameters | None = None) -> None:
        self.p = PSOParameters() if parameters is None else parameters
        if period < self.p.nodes:
            raise ConfigError(f"period ({period} samples) must be >= nodes ({self.p.nodes})")
        self.period = period
        self.rng = rng
        D, S = self.p.nodes, self.p.particles
        self._node_t = np.arange(D + 1) * (period / D)  # closed (periodic) node grid
        self._t = np.arange(period, dtype=float)
        self.x = np.zeros((S, D))
        self.v = np.zeros((S, D))
        self.pbest = np.zeros((S, D))
        self.pbest_cost = np.full(S, np.inf)
        self.gbest = np.zeros(D)
        self.gbest_cost = math.inf
        self.evaporation = self.p.base_evaporation
        self.half_width = 0.0
        self.cycle = 0
        self.current = 0  # particle applied in the running cycle
        self._initialised = False

    def spline(self, nodes: ArrayLike) -> FloatArray:
        """The periodic cubic spline through ``nodes`` sampled over one period."""
        values = np.asarray(nodes, dtype=float)
        closed = np.append(values, values[0])
        return np.asarray(CubicSpline(self._node_t, closed, bc_type="periodic")(self._t))

    def signal(self) -> FloatArray:
        """Compensation for the coming cycle (the current particle's spline)."""
        if not self._initialised:
            return np.zeros(self.period)
        return self.spline(self.x[self.current])

    def finish_cycle(self, errors: ArrayLike, applied: ArrayLike) -> float:
        """Score the cycle just run, move the swarm, pick the next particle. Returns J."""
        e = np.asarray(errors, dtype=float)
        u = np.asarray(applied, dtype=float)
        if e.shape != (self.period,) or u.shape != (self.period,):
            raise ValueError(f"errors and applied must have shape ({self.period},), got "
                             f"{e.shape} and {u.shape}")
        if not (np.isfinite(e).all() and np.isfinite(u).all()):
            raise ValueError("errors or applied contain NaN or inf; the swarm must not learn them")
        cost = float(np.mean(e * e) + self.p.effort_weight * np.mean(u * u))
        if not self._initialised:
            self._initialise(float(np.max(np.abs(e))))
        s = self.current
        # evaporation: remembered costs lose credibility before the fresh one is compared
        self.pbest_cost *= 1.0 + self.evaporation
        if np.isfinite(self.pbest_cost[s]) and cost > self.p.growth_threshold * self.pbest_cost[s]:
            self.evaporation = min(2.0 * self.evaporation if self.evaporation > 0 else
                                   self.p.base_evaporation, self.p.max_evaporation)
        else:
            self.evaporation = max(0.5 * self.evaporation, self.p.base_evaporation)
        if cost < self.pbest_cost[s]:
            self.pbest_cost[s] = cost
            self.pbest[s] = self.x[s]
        best = int(np.argmin(self.pbest_cost))
        self.gbest_cost = float(self.pbest_cost[best])
        self.gbest = self.pbest[best].copy()
        # next particle in turn moves with the current memories, then is tried
        self.current = (s + 1) % self.p.particles
        if np.isfinite(self.pbest_cost[self.current]):
            self._move(self.current)
        self.cycle += 1
        return cost

    def _initialise(self, largest_error: float) -> None:
        S, D = self.p.particles, self.p.nodes
        self.half_width = self.p.range_factor * max(largest_error, 1e-12)
        self.x = self.rng.uniform(-0.5, 0.5, size=(S, D)) * self.half_width
        self.x[0] = 0.0
        self.v = self.rng.uniform(-0.1, 0.1, size=(S, D)) * self.half_width
        self.v[0] = 0.0
        self._initialised = True

    def _move(self, s: int) -> None:
        D = self.p.nodes
        r1 = self.rng.random(D)
        r2 = self.rng.random(D)
        v = (self.p.inertia * self.v[s]
             + self.p.cognitive * r1 * (self.pbest[s] - self.x[s])
             + self.p.social * r2 * (self.gbest - self.x[s]))
        np.clip(v, -self.half_width, self.half_width, out=v)
        self.v[s] = v
        self.x[s] = np.clip(self.x[s] + v, -self.half_width, self.half_width)
