"""The asymptotic rate of the learning law on the knot stream, from recorded cycles.

Per axis a rational model ``G(z) = B(z) / A(z)`` of the robot (control points ->
via-points; up to four poles, ``B`` with the spline look-ahead and the plant's memory,
orders chosen by BIC) is fitted to the stream differences of the recorded cycles; the
roots of ``A (1 - z^-n) + Kp z^-n H B`` (eq. 15 with the generator's delay: the
continuous seam) give the slowest mode's per-cycle factor ``max |z|^n``. Its interval
comes from draws of the model parameters from their least-squares covariance, and
:class:`Excitation` says whether the recorded changes support the estimate. Used by
:func:`vision_rc.core.stability.stability_report`.
"""

from __future__ import annotations

import enum
import math
import numbers
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from vision_rc.core.bspline import interpolation_fir, periodic_control_points

__all__ = ["Excitation", "asymptotic_rate", "why_no_gain"]

FloatArray = NDArray[np.float64]
ComplexArray = NDArray[np.complex128]

#: largest number of poles of the rational model ``G = B / A`` tried (chosen by BIC)
_MAX_POLES = 4
#: Monte-Carlo draws of the model parameters for the rate interval
_DRAWS = 200
#: the interval's coverage (two-sided)
_COVERAGE = 0.95
#: equations per model parameter below which the recorded cycles are too few
_ROWS_PER_PARAMETER = 2
#: taps kept of the exact periodic inverse (``r=None``) in the stream model
_EXACT_TAPS = 16


class Excitation(enum.Enum):
    """How well the recorded changes of the control points support the rate estimate."""

    #: the changes excite enough frequencies, including the one of the slowest mode
    SUFFICIENT = "sufficient"
    #: fewer equations than twice the model's parameters: record more cycles
    FEW_CYCLES = "few_cycles"
    #: the changes excite fewer frequencies than the model has parameters (not
    #: persistently exciting): the fit is not unique
    NARROW = "narrow"
    #: the slowest mode lies at a frequency the changes did not excite: the rate there
    #: is the model's extrapolation
    DECIDER_UNEXCITED = "decider_unexcited"
    #: not assessed (a report saved before the rate existed)
    UNKNOWN = "unknown"




@dataclass(frozen=True)
class _AxisModel:
    """``dy[t] = sum_i a_i dy[t-i] + sum_u b_u dp[t-u]``, ``u = -lead .. memory``."""

    a: FloatArray
    b: FloatArray
    lead: int
    cov: FloatArray  # of theta = [a, b]
    rows: int

    @property
    def parameters(self) -> int:
        return self.a.size + self.b.size


@dataclass(frozen=True)
class _Rate:
    rate: float
    interval: tuple[float, float]
    frequency: float
    excitation: Excitation
    warnings: tuple[str, ...]


def _fit_axis(dp: FloatArray, dy: FloatArray, lead: int, memory: int) -> _AxisModel | None:
    """Least-squares ``B / A`` on one axis' stream differences, poles chosen by BIC."""
    total = dp.size
    start = max(_MAX_POLES, memory)
    rows = np.arange(start, total - lead)
    if rows.size == 0 or not np.any(dp):
        return None
    lags = np.arange(-lead, memory + 1)
    X_b = dp[rows[:, None] - lags[None, :]]
    target = dy[rows]
    scale = float(np.mean(target**2)) or 1.0
    best: tuple[float, _AxisModel] | None = None
    for poles in range(_MAX_POLES + 1):
        X_a = dy[rows[:, None] - np.arange(1, poles + 1)[None, :]]
        X = np.concatenate([X_a, X_b], axis=1)
        p = X.shape[1]
        if rows.size <= p:
            continue
        theta, *_ = np.linalg.lstsq(X, target, rcond=None)
        if poles and not _stable_poles(theta[:poles]):
            continue  # the robot's closed loop is stable: a fit with unstable poles is noise
        residual = target - X @ theta
        rss = float(residual @ residual)
        sigma2 = rss / (rows.size - p)
        # the floor keeps exact (noise-free) fits of different orders tied: the fewest
        # poles that reach it win
        bic = rows.size * math.log(max(rss / rows.size, 1e-20 * scale)) \
            + p * math.log(rows.size)
        cov = sigma2 * np.linalg.pinv(X.T @ X)
        model = _AxisModel(a=theta[:poles], b=theta[poles:], lead=lead, cov=cov,
                           rows=int(rows.size))
        if best is None or bic < best[0] - 1e-9:
            best = (bic, model)
    return None if best is None else best[1]


def _stable_poles(a: FloatArray) -> bool:
    """The roots of ``A(z) = 1 - sum_i a_i z^-i`` lie inside the unit circle."""
    return a.size == 0 or bool(np.max(np.abs(np.roots(np.concatenate([[1.0], -a])))) < 1.0)


def _h_taps(n: int, degree: int, r: int | None) -> tuple[FloatArray, int]:
    """Taps of ``H`` at lags ``-R .. R`` and ``R``."""
    if r is not None:
        return interpolation_fir(degree, r), r
    R = min(_EXACT_TAPS, (n - 1) // 2)
    column = periodic_control_points(np.eye(n), degree)[:, 0]  # lag l at row l mod n
    lags = np.arange(-R, R + 1)
    return np.asarray(column[lags % n], dtype=float), R


def _characteristic(a: FloatArray, c: FloatArray, low: int, n: int, k: float) -> FloatArray:
    """Coefficients (highest power first) of ``z^(n+D) [A (1 - z^-n) + k z^-n C]``.

    ``C(z) = sum_u c_u z^-u`` over ``u = -low .. len(c) - 1 - low``.
    """
    high = c.size - 1 - low
    D = max(a.size, high)
    if n <= low:
        raise ValueError(f"the loop reaches {low} knots ahead; the path needs n > {low} "
                         f"via-points, got {n}")
    coef = np.zeros(n + D + 1)  # coef[e]: coefficient of z^e
    alpha = np.concatenate([[1.0], -a])
    for i, ai in enumerate(alpha):
        coef[n + D - i] += ai
        coef[D - i] -= ai
    for j, cj in enumerate(c):
        coef[D - (j - low)] += k * cj
    out: FloatArray = coef[::-1]
    return out


def _slowest_root(a: FloatArray, b: FloatArray, lead: int, h: FloatArray, R: int, n: int,
                  k: float) -> tuple[float, float]:
    """``(|z|^n, |arg z|)`` of the largest root of the stream loop of one axis."""
    c = np.convolve(h, b)  # lags -(R + lead) ..
    roots = np.roots(_characteristic(a, c, R + lead, n, k))
    i = int(np.argmax(np.abs(roots)))
    return float(np.abs(roots[i]) ** n), float(abs(np.angle(roots[i])))


def _grid_rate(models: list[_AxisModel], thetas: list[FloatArray], h: FloatArray, R: int,
               n: int, K: FloatArray) -> tuple[float, float]:
    """Sup over a dense grid of the spectral radius of ``I - diag(H G) K`` (coupled gain)."""
    w = np.linspace(0.0, np.pi, 8 * n + 1)
    zinv = np.exp(-1j * w)
    Hw = np.polyval(h[::-1], zinv) * np.exp(1j * w * R)
    Lw = np.empty((w.size, len(models)), dtype=np.complex128)
    for axis, (model, theta) in enumerate(zip(models, thetas, strict=True)):
        na = model.a.size
        a, b = theta[:na], theta[na:]
        B = np.polyval(b[::-1], zinv) * np.exp(1j * w * model.lead)
        A = 1.0 - np.polyval(np.concatenate([[0.0], a])[::-1], zinv)
        Lw[:, axis] = Hw * B / A
    radius = np.array([np.max(np.abs(np.linalg.eigvals(np.eye(len(models)) - np.diag(L) @ K)))
                       for L in Lw])
    i = int(np.argmax(radius))
    return float(radius[i]), float(w[i])


def asymptotic_rate(P: FloatArray, Y: FloatArray, degree: int, r: int | None,
                     K: FloatArray | float, memory: int, rtol: float,
                     rng: np.random.Generator) -> _Rate:
    cycles, n, dim = P.shape
    if isinstance(memory, bool) or not isinstance(memory, numbers.Integral) or memory < 0:
        raise ValueError(f"memory must be a non-negative integer (knots), got {memory!r}")
    lead = (degree - 1) // 2 + 1
    Ps = P.reshape(cycles * n, dim)
    Ys = Y.reshape(cycles * n, dim)
    dP = Ps[n:] - Ps[:-n]
    dY = Ys[n:] - Ys[:-n]
    h, R = _h_taps(n, degree, r)
    if n <= R + lead:
        return _Rate(math.nan, (math.nan, math.nan), math.nan, Excitation.FEW_CYCLES,
                     (f"The path's {n} via-points are too few for the stream analysis: the "
                      f"correction reaches {R + lead} knots ahead; use n > {R + lead}.",))
    if isinstance(K, float):
        gains = np.full(dim, K)
        coupled = False
    else:
        gains = np.diag(K).copy()
        coupled = bool(np.any(K - np.diag(gains)))
    moving = [axis for axis in range(dim) if np.any(dP[:, axis])]
    models: dict[int, _AxisModel] = {}
    for axis in moving:
        model = _fit_axis(dP[:, axis], dY[:, axis], lead, int(memory))
        if model is not None:
            models[axis] = model
    if not models:
        return _Rate(math.nan, (math.nan, math.nan), math.nan, Excitation.FEW_CYCLES,
                     (f"{cycles} cycles of {n} via-points are too few to fit the loop's "
                      "response on the knot stream; record more cycles.",))
    axes = sorted(models)

    def rate_of(thetas: dict[int, FloatArray]) -> tuple[float, float, int]:
        if coupled and len(axes) == dim:
            value, freq = _grid_rate([models[x] for x in axes], [thetas[x] for x in axes],
                                     h, R, n, np.asarray(K))
            return value, freq, axes[0]
        worst = (-1.0, 0.0, axes[0])
        for x in axes:
            na = models[x].a.size
            value, freq = _slowest_root(thetas[x][:na], thetas[x][na:], lead, h, R, n,
                                        float(gains[x]))
            if value > worst[0]:
                worst = (value, freq, x)
        return worst

    point = {x: np.concatenate([models[x].a, models[x].b]) for x in axes}
    rate, frequency, axis = rate_of(point)
    draws = []
    factors = {}
    for x in axes:
        cov = 0.5 * (models[x].cov + models[x].cov.T)
        values, vectors = np.linalg.eigh(cov)
        factors[x] = vectors * np.sqrt(np.clip(values, 0.0, None))[None, :]
    for _ in range(_DRAWS):
        theta = {x: point[x] + factors[x] @ rng.standard_normal(point[x].size) for x in axes}
        if all(_stable_poles(theta[x][:models[x].a.size]) for x in axes):
            draws.append(rate_of(theta)[0])  # (a robot with unstable poles is not drawn)
    if not draws:
        draws = [math.inf]
    tail = 0.5 * (1.0 - _COVERAGE)
    low, high = np.quantile(np.array(draws), [tail, 1.0 - tail])
    interval = (float(min(low, rate)), float(max(high, rate)))
    excitation, sentences = _check_excitation(dP, models, axis, frequency, cycles, n, rtol)
    return _Rate(rate, interval, frequency, excitation, sentences)


def _relative_excitation(changes: FloatArray) -> FloatArray:
    """``(n, dim)``: per bin, the largest share of any one change's strongest bin.

    Each change (cycle difference) is judged against its own strongest frequency, so a
    broadband later correction counts even when the first, large one was smooth. Changes
    below ``1e-8`` of the control points' size are rounding, not excitation.
    """
    spectra = np.abs(np.fft.fft(changes, axis=1))  # (changes, n, dim)
    peaks = spectra.max(axis=1)  # (changes, dim)
    size = np.sqrt(np.mean(changes**2, axis=1))  # (changes, dim)
    floor = 1e-8 * max(float(np.max(np.abs(changes))), 1e-300)
    real = (size > floor) & (peaks > 0)
    with np.errstate(invalid="ignore", divide="ignore"):
        share = np.where(real[:, None, :], spectra / peaks[:, None, :], 0.0)
    out: FloatArray = share.max(axis=0)
    return out


def _check_excitation(dP: FloatArray, models: dict[int, _AxisModel], axis: int,
                      frequency: float, cycles: int, n: int,
                      rtol: float) -> tuple[Excitation, tuple[str, ...]]:
    found: list[tuple[Excitation, str]] = []
    amplitude = _relative_excitation(dP.reshape(cycles - 1, n, -1))
    for x, model in models.items():
        peak = float(amplitude[:, x].max())
        excited = int(np.sum(amplitude[:, x] > math.sqrt(rtol) * peak))
        if excited < model.parameters:
            found.append((Excitation.NARROW,
                          f"Axis {x}: the changes of the control points between cycles "
                          f"excite only {excited} of {n} frequencies (above "
                          f"{100 * math.sqrt(rtol):.3g} % of a change's strongest), fewer "
                          "than the "
                          f"{model.parameters} parameters of the loop model: they are not "
                          "persistently exciting (a smooth correction is not enough); "
                          "record cycles whose control points change at many frequencies, "
                          "e.g. with a small random dither added to the via-points."))
        if model.rows < _ROWS_PER_PARAMETER * model.parameters:
            found.append((Excitation.FEW_CYCLES,
                          f"Axis {x}: {cycles} cycles give {model.rows} equations for "
                          f"{model.parameters} model parameters (fewer than "
                          f"{_ROWS_PER_PARAMETER} per parameter): the interval is not "
                          "reliable; record more cycles."))
    k = round(frequency * n / (2 * np.pi)) % n
    peak = float(amplitude[:, axis].max())
    share = float(amplitude[k, axis]) / peak if peak > 0 else 0.0
    if share <= math.sqrt(rtol):
        found.append((Excitation.DECIDER_UNEXCITED,
                      f"The slowest mode (axis {axis}) lies at {frequency:.3f} rad per knot "
                      f"(bin {min(k, n - k)} of {n}), where the changes of the control points "
                      f"carry only {100 * share:.2g} % of their strongest frequency's "
                      "amplitude: the rate there is the model's extrapolation, not a "
                      "measurement; record cycles that excite it (a dither on the "
                      "via-points, or more cycles with learning on)."))
    order = [Excitation.NARROW, Excitation.DECIDER_UNEXCITED, Excitation.FEW_CYCLES]
    found.sort(key=lambda item: order.index(item[0]))
    if not found:
        return Excitation.SUFFICIENT, ()
    return found[0][0], tuple(sentence for _, sentence in found)


def why_no_gain(L: ComplexArray, freqs: FloatArray, P: FloatArray,
                 use: NDArray[np.bool_]) -> str:
    bins = np.flatnonzero(use)
    k, axis = np.unravel_index(int(np.argmin(L.real)), L.shape)
    power = np.sum(np.abs(np.fft.fft(np.diff(P, axis=0), axis=1)) ** 2, axis=0)
    peak = float(power[:, axis].max())
    share = math.sqrt(float(power[bins[k], axis]) / peak) if peak > 0 else 0.0
    return (f"kp_max is 0: the estimated loop H G of axis {int(axis)} has a phase beyond "
            f"+-90 degrees at {abs(float(freqs[k])):.3f} rad per knot (Re H G = "
            f"{float(L[k, axis].real):.3g}), so eq. (19) admits no gain; that frequency "
            f"carries {100 * share:.2g} % of the strongest change of the control points, "
            "so a weakly excited bin may be the cause rather than the robot.")


