"""The stability analysis of the learning law, eqs. (15)-(22), from recorded cycles.

The loop at the knot rate is ``H G``: the interpolation FIR ``H`` of eq. (20) times the
robot's response ``G`` from control points to measured via-points. Eq. (19) bounds the
stable gain and eq. (22) gives ``sup |1 - Kp H G|`` over the frequencies the recorded
cycles excited; :func:`stability_report` estimates both from two or more recorded cycles
(:class:`~vision_rc.core.rc.BSplineRC` is the law itself).

The per-bin sup is optimistic for choosing a gain: it sees only the excited bins and
treats each cycle as a circulant period. The report therefore also gives the
*asymptotic rate*: the per-cycle factor of the slowest mode of eq. (20) run on the knot
stream with the generator's delay (the continuous seam, the characteristic equation (15)
``A(z) (1 - z^-n) + Kp z^-n H(z) B(z) = 0`` of a rational model ``G = B / A`` fitted to the
stream), its interval from the fit's own residuals, and warnings, in sentences, when the
recorded changes of the control points do not excite the frequencies that decide it.
"""

from __future__ import annotations

import enum
import math
import numbers
import warnings as _warnings
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from vision_rc.core._validate import check_degree, check_finite, check_kp, check_r
from vision_rc.core.bspline import (
    interpolation_fir,
    periodic_control_points,
    via_point_weights,
)
from vision_rc.errors import ShapeError

__all__ = [
    "Excitation",
    "ExcitationWarning",
    "StabilityReport",
    "interpolation_response",
    "stability_report",
]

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


class ExcitationWarning(UserWarning):
    """:func:`stability_report` was fed cycles that do not support its estimate."""


def interpolation_response(n: int, degree: int = 3, r: int | None = 4) -> ComplexArray:
    """DFT of ``H`` on a period of ``n`` knots (``H(e^{j w T})`` at ``w_k = 2 pi k / n``)."""
    rr = check_r(r, n, degree)
    if rr is None:
        w = via_point_weights(degree)
        h = len(w) // 2
        kernel = np.zeros(n)
        for lag, value in zip(range(-h, h + 1), w, strict=True):
            kernel[lag % n] += value
        return np.asarray(1.0 / np.fft.fft(kernel), dtype=np.complex128)
    taps = interpolation_fir(degree, rr)
    kernel = np.zeros(n)
    for lag, value in zip(range(-rr, rr + 1), taps, strict=True):
        kernel[lag % n] += value
    return np.asarray(np.fft.fft(kernel), dtype=np.complex128)


@dataclass(frozen=True)
class StabilityReport:
    """Loop analysis at the knot rate, estimated from measured cycles.

    Attributes
    ----------
    kp_max:
        stable gain bound of eq. (19) over the excited bins. For a scalar ``kp``: the
        largest stable scalar gain. For a matrix ``kp``: the largest ``s`` such that
        ``s * kp`` is stable.
    contraction:
        ``sup |1 - kp H G|`` over the excited bins (eq. 22) for the given ``kp``. This is
        the per-bin view and can be optimistic: prefer :attr:`rate` and
        :attr:`rate_bound` to choose ``T`` and ``kp``.
    frequencies:
        knot-rate frequencies (rad per knot) that were excited and so estimated.
    response:
        the estimated loop response ``G`` (control points -> via-points) at those
        frequencies, ``(len(frequencies), dim)``, per axis.
    loop:
        ``H G`` at those frequencies, ``(len(frequencies), dim)``.
    rate:
        predicted asymptotic per-cycle error factor at ``kp``: ``|z|^n`` of the slowest
        root of the stream loop (eq. 15 on the continuous seam, with the generator's
        delay), from a rational model of ``G`` fitted to the knot stream. NaN in a report
        saved before it existed.
    rate_interval:
        ``(low, high)``: the 95 % interval of ``rate`` from the fit's residuals
        (parameter draws from the least-squares covariance).
    deciding_frequency:
        frequency (rad per knot, in ``[0, pi]``) of the slowest mode.
    excitation:
        whether the recorded changes support the estimate (:class:`Excitation`); the
        first problem found when there are several (``UNKNOWN`` in a report saved
        before it existed).
    warnings:
        every problem found, in sentences (empty when :attr:`excitation` is
        ``SUFFICIENT``).
    """

    kp_max: float
    contraction: float
    frequencies: FloatArray
    response: ComplexArray
    loop: ComplexArray
    rate: float = math.nan
    rate_interval: tuple[float, float] = (math.nan, math.nan)
    deciding_frequency: float = math.nan
    excitation: Excitation = Excitation.UNKNOWN
    warnings: tuple[str, ...] = field(default=())

    @property
    def stable(self) -> bool:
        """Predicted to converge: the rate's upper bound (else the contraction) below 1."""
        bound = self.rate_bound
        return bound < 1.0 if math.isfinite(bound) else self.contraction < 1.0

    @property
    def rate_bound(self) -> float:
        """The conservative per-cycle factor: the high end of :attr:`rate_interval`."""
        return float(self.rate_interval[1])

    @property
    def trustworthy(self) -> bool:
        """The recorded cycles excite what decides the rate and nothing else was found
        wrong (no warnings)."""
        return self.excitation is Excitation.SUFFICIENT and not self.warnings


def stability_report(
    control_points: ArrayLike,
    measured: ArrayLike,
    degree: int = 3,
    r: int | None = 4,
    kp: ArrayLike = 1.0,
    *,
    method: str = "stream",
    memory: int = 4,
    rtol: float = 1e-4,
    rng: np.random.Generator | None = None,
    warn: bool = True,
) -> StabilityReport:
    """Estimate ``kp_max``, the contraction and the asymptotic rate from recorded cycles.

    ``control_points`` (as applied) and ``measured`` (the via-point values measured in
    each cycle) have shape ``(cycles, n)`` or ``(cycles, n, dim)`` with ``cycles >= 2``.
    Differences between cycles cancel every periodic disturbance (payload, calibration,
    gravity); what is left is the loop's response.

    ``kp_max``, ``contraction``, ``response`` and ``loop`` are read off per DFT bin
    (eqs. 19 and 22); ``method`` says how the response is estimated:

    * ``"stream"`` (default): the cycles are laid end to end as the knot stream the
      robot really ran; a short FIR from control points to via-points (``h`` knots of
      spline look-ahead, ``memory`` knots of plant memory) is fitted by least squares to
      the stream differences and its DFT taken.
    * ``"circulant"``: each cycle difference is taken as one period of a circulant map
      and each bin estimated on its own (least squares over the differences); exact when
      the plant has no memory across cycles.

    Either way these cover only the frequencies the recorded changes excited: a bin
    whose control-point change carries less than ``rtol`` of its axis' strongest bin's
    power (1 % in amplitude by default) is left out (``frequencies`` lists the bins
    kept). An axis whose control points did not change at all is not used to choose
    the bins.

    ``rate`` is the slowest mode's per-cycle factor of the law on the knot stream: per
    axis a rational model ``G(z) = B(z) / A(z)`` (up to four poles, ``B`` with the spline
    look-ahead and ``memory`` knots, orders chosen by BIC) is fitted to the stream
    differences, and the roots of ``A (1 - z^-n) + Kp z^-n H B`` give the rate ``max |z|^n``
    (for a non-diagonal matrix ``kp``: the sup over a dense frequency grid of the
    spectral radius of ``I - diag(H G) kp``, the large-``n`` limit). Its interval comes
    from draws of the model parameters from their least-squares covariance (seeded by
    ``rng``, default ``np.random.default_rng(0)``: the same cycles give the same report).
    When the recorded changes do not support the estimate (too few cycles, too few
    frequencies excited, the slowest mode at a frequency not excited), ``excitation``
    and ``warnings`` say so, and with ``warn`` an :class:`ExcitationWarning` is issued.

    Only frequencies are axis-decoupled: the response is estimated per axis.
    """
    check_degree(degree)
    P = np.asarray(control_points, dtype=float)
    Y = np.asarray(measured, dtype=float)
    if P.ndim == 2:
        P = P[:, :, None]
    if Y.ndim == 2:
        Y = Y[:, :, None]
    if P.ndim != 3 or P.shape != Y.shape:
        raise ShapeError(
            f"control_points {np.shape(control_points)} and measured {np.shape(measured)} "
            "must have the same shape (cycles, n) or (cycles, n, dim)"
        )
    cycles, n, dim = P.shape
    if cycles < 2:
        raise ValueError(f"need at least 2 cycles to difference, got {cycles}")
    check_finite(P, "control_points")
    check_finite(Y, "measured")
    K = check_kp(kp, dim)
    rr = check_r(r, n, degree)
    if method == "stream":
        G = _stream_response(P, Y, degree, memory)
    elif method == "circulant":
        G = _circulant_response(P, Y)
    else:
        raise ValueError(f"method must be 'stream' or 'circulant', got {method!r}")
    use = _excited_bins(P, rtol)
    G = G[use]
    H = interpolation_response(n, degree, rr)[use]
    L = H[:, None] * G  # (bins, dim)
    freqs = np.asarray(2 * np.pi * np.fft.fftfreq(n)[use], dtype=np.float64)
    if isinstance(K, float):
        kp_max = _gain_margin(L)
        contraction = float(np.max(np.abs(1.0 - K * L)))
    else:
        eigenvalues = []
        contraction = 0.0
        eye = np.eye(dim)
        for Lk in L:
            M = np.diag(Lk) @ K
            eigenvalues.append(np.linalg.eigvals(M))
            contraction = max(contraction, float(np.linalg.norm(eye - M, 2)))
        kp_max = _gain_margin(np.array(eigenvalues))
    asym = _asymptotic_rate(P, Y, degree, rr, K, memory, rtol,
                            rng if rng is not None else np.random.default_rng(0))
    sentences = list(asym.warnings)
    if kp_max == 0.0:
        sentences.append(_why_no_gain(L, freqs, P, use))
    excitation = asym.excitation
    report = StabilityReport(
        kp_max=kp_max,
        contraction=contraction,
        frequencies=freqs,
        response=np.asarray(G, dtype=np.complex128),
        loop=np.asarray(L, dtype=np.complex128),
        rate=asym.rate,
        rate_interval=asym.interval,
        deciding_frequency=asym.frequency,
        excitation=excitation,
        warnings=tuple(sentences),
    )
    if warn and sentences:
        _warnings.warn("stability_report: " + " ".join(sentences), ExcitationWarning,
                       stacklevel=2)
    return report


# ----------------------------------------------------------------- asymptotic rate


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


def _asymptotic_rate(P: FloatArray, Y: FloatArray, degree: int, r: int | None,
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


def _why_no_gain(L: ComplexArray, freqs: FloatArray, P: FloatArray,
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


# ------------------------------------------------------------------ per-bin response


def _excited_bins(P: FloatArray, rtol: float) -> NDArray[np.bool_]:
    power = np.sum(np.abs(np.fft.fft(np.diff(P, axis=0), axis=1)) ** 2, axis=0)  # (n, dim)
    peak = power.max(axis=0)
    moving = peak > 0
    if not moving.any():
        raise ValueError("control_points did not change between cycles; nothing to estimate")
    use = np.all(power[:, moving] > rtol * peak[moving], axis=1)
    if not use.any():
        raise ValueError("no frequency was excited on every moving axis above rtol; record "
                         "cycles where all axes' control points change, or lower rtol")
    return np.asarray(use, dtype=bool)


def _circulant_response(P: FloatArray, Y: FloatArray) -> ComplexArray:
    dP = np.fft.fft(np.diff(P, axis=0), axis=1)  # (cycles-1, n, dim)
    dY = np.fft.fft(np.diff(Y, axis=0), axis=1)
    power = np.sum(np.abs(dP) ** 2, axis=0)  # (n, dim)
    if not np.any(power > 0):
        raise ValueError("control_points did not change between cycles; nothing to estimate")
    with np.errstate(invalid="ignore", divide="ignore"):
        G = np.sum(np.conj(dP) * dY, axis=0) / power
    return np.asarray(np.nan_to_num(G), dtype=np.complex128)


def _stream_response(P: FloatArray, Y: FloatArray, degree: int, memory: int) -> ComplexArray:
    cycles, n, dim = P.shape
    if isinstance(memory, bool) or not isinstance(memory, numbers.Integral) or memory < 0:
        raise ValueError(f"memory must be a non-negative integer (knots), got {memory!r}")
    lead = (degree - 1) // 2 + 1  # spline look-ahead (+1 for even degrees' half knot)
    lags = np.arange(-lead, int(memory) + 1)
    Ps = P.reshape(cycles * n, dim)
    Ys = Y.reshape(cycles * n, dim)
    dP = Ps[n:] - Ps[:-n]
    dY = Ys[n:] - Ys[:-n]
    if not np.any(dP):
        raise ValueError("control_points did not change between cycles; nothing to estimate")
    rows = np.arange(int(memory), dP.shape[0] - lead)
    if rows.size < lags.size:
        raise ValueError(
            f"{cycles} cycles of {n} via-points give {rows.size} equations for "
            f"{lags.size} response taps; record more cycles or lower memory={memory}"
        )
    G = np.empty((n, dim), dtype=np.complex128)
    for axis in range(dim):
        A = dP[rows[:, None] - lags[None, :], axis]
        taps, *_ = np.linalg.lstsq(A, dY[rows, axis], rcond=None)
        kernel = np.zeros(n)
        np.add.at(kernel, lags % n, taps)
        G[:, axis] = np.fft.fft(kernel)
    return G


def _gain_margin(eigenvalues: ComplexArray) -> float:
    # |1 - s lam| < 1  <=>  0 < s < 2 Re(lam) / |lam|^2  (eq. 19)
    lam = np.asarray(eigenvalues).ravel()
    lam = lam[np.abs(lam) > 0]
    if lam.size == 0 or np.any(lam.real <= 0):
        return 0.0
    return float(np.min(2.0 * lam.real / np.abs(lam) ** 2))
