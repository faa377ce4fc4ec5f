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

import math
import numbers
import warnings as _warnings
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from vision_rc.core._validate import check_degree, check_finite, check_kp, check_r
from vision_rc.core.bspline import (
    interpolation_fir,
    via_point_weights,
)
from vision_rc.core.stability_rate import Excitation, asymptotic_rate, why_no_gain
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
    asym = asymptotic_rate(P, Y, degree, rr, K, memory, rtol,
                            rng if rng is not None else np.random.default_rng(0))
    sentences = list(asym.warnings)
    if kp_max == 0.0:
        sentences.append(why_no_gain(L, freqs, P, use))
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
