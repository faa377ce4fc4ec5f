"""Simple linear plants for exercising the learning law without a robot.

:class:`LaggedPlant` is a position-controlled axis seen from outside: a second-order
closed loop (natural frequency ``f_n``, damping ``zeta``, static gain ``gain``)
discretised with a zero-order hold at ``Ts`` (``scipy.signal.cont2discrete``), plus an
optional load-like disturbance that depends on where the axis is (so it repeats with
the path). It streams: chunks in, chunks out, state kept between calls.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import signal

__all__ = ["LaggedPlant", "LaggedPlantConfig"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class LaggedPlantConfig:
    """Closed-loop axis: ``G(s) = gain w^2 / (s^2 + 2 zeta w s + w^2)``, ``w = 2 pi f_n``."""

    f_n: float = 6.0
    zeta: float = 0.7
    gain: float = 1.0
    Ts: float = 1e-3
    #: disturbance added to the output, a function of the output (vectorised, per axis)
    disturbance: Callable[[FloatArray], FloatArray] | None = field(default=None, compare=False)

    def __post_init__(self) -> None:
        for name in ("f_n", "zeta", "gain", "Ts"):
            value = getattr(self, name)
            if not np.isfinite(value) or value <= 0:
                raise ValueError(f"LaggedPlantConfig.{name} must be positive and finite, "
                                 f"got {value!r}")


class LaggedPlant:
    """Streaming simulation of :class:`LaggedPlantConfig` on ``dim`` independent axes."""

    def __init__(self, config: LaggedPlantConfig, dim: int, initial: ArrayLike | None = None):
        self.config = config
        self.dim = dim
        w = 2 * np.pi * config.f_n
        num, den = [config.gain * w * w], [1.0, 2 * config.zeta * w, w * w]
        bd, ad, _ = signal.cont2discrete((num, den), config.Ts, method="zoh")
        self._b = np.asarray(bd, dtype=float).ravel()
        self._a = np.asarray(ad, dtype=float).ravel()
        y0 = np.zeros(dim) if initial is None else np.asarray(initial, dtype=float)
        # start at rest at y0 (input held at y0 / gain)
        zi = signal.lfilter_zi(self._b, self._a)
        self._zi = zi[:, None] * (y0 / config.gain)[None, :]  # (order, dim)

    def step(self, u: ArrayLike) -> FloatArray:
        """Feed ``(K, dim)`` references, get ``(K, dim)`` positions."""
        U = np.asarray(u, dtype=float)
        y, self._zi = signal.lfilter(self._b, self._a, U, axis=0, zi=self._zi)
        y = np.asarray(y, dtype=float)
        if self.config.disturbance is not None:
            y = y + self.config.disturbance(y)
        return y
