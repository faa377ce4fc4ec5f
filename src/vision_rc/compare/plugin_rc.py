"""Plug-in repetitive controller at the sampling rate (Tomizuka's discrete form).

The paper's Fig. 12(a): a correction added to the setpoint of the unmodified servo,

    u_rc(k) = Q(z) [ u_rc(k - P) + k_r e(k - P + lead) ],      P = samples per period,

with ``e`` the tracking error (desired path minus measured position), ``z^lead`` a phase
lead that cancels the servo's low-frequency lag, ``k_r`` the learning gain (the paper's
``L(z)`` is "a simple gain equal to K_p") and ``Q`` a zero-phase low-pass FIR (a
symmetric FIR applied centred, ``Q(z) = sum_{j=-q..q} q_j z^j``). Both are non-causal
only by less than a period, so everything on the right-hand side is at least
``P - lead - q`` samples old: the law is computed sample by sample (``outputs(1)``) as a
drive would run it at ``Ts``, or for a block of up to ``P - lead - q`` samples in one
call, with the same numbers.

The internal-model term ``u_rc(k - P)`` drives the error to zero at every harmonic
where ``Q = 1`` exactly; wherever ``Q`` departs from 1 the error settles at a level set
by ``1 - Q`` (the paper: "the final level of the error is influenced by the choice of
the filter Q(z)"). The loop is stable when
``|Q(e^{jw}) (1 - k_r e^{j w lead Ts} G(e^{jw}))| < 1`` at every frequency
(:func:`plugin_stability`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.signal
from numpy.typing import ArrayLike, NDArray

from vision_rc.errors import ConfigError, ShapeError
from vision_rc.plants.servo import ServoDrive

__all__ = ["PluginRC", "PluginRCDesign", "design_plugin_rc", "plugin_stability"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class PluginRCDesign:
    """Parameters of a :class:`PluginRC` and where they come from."""

    gain: float  #: k_r
    lead: int  #: samples
    q_taps: FloatArray  #: symmetric FIR, length 2q+1, applied centred (zero phase)
    q_cutoff_hz: float
    learnable_band_hz: float  #: where |1 - k_r z^lead G| < 1 (before Q)
    stability: float  #: max over frequency of |Q (1 - k_r z^lead G)| (< 1: stable)


def _zero_phase_response(taps: FloatArray, omega_ts: FloatArray) -> NDArray[np.complex128]:
    q = (taps.size - 1) // 2
    lags = np.arange(-q, q + 1)
    # Q(e^{jw}) = sum_j q_j e^{j w j}: real for symmetric taps
    return np.asarray(np.exp(1j * np.outer(omega_ts, lags)) @ taps, dtype=np.complex128)


def plugin_stability(
    drive: ServoDrive, gain: float, lead: int, q_taps: ArrayLike, points: int = 4000
) -> float:
    """``max_w |Q (1 - k_r e^{j w lead Ts} G)|`` on ``(0, pi/Ts]``; below 1 is stable."""
    taps = np.asarray(q_taps, dtype=float)
    w = np.linspace(np.pi / drive.Ts / points, np.pi / drive.Ts, points)
    G = drive.frequency_response(w)
    Q = _zero_phase_response(taps, w * drive.Ts)
    return float(np.max(np.abs(Q * (1.0 - gain * np.exp(1j * w * lead * drive.Ts) * G))))


def design_plugin_rc(
    drive: ServoDrive,
    gain: float = 0.5,
    *,
    q_half_length: int = 10,
    cutoff_hz: float | None = None,
    max_lead: int = 100,
    points: int = 4000,
) -> PluginRCDesign:
    """The textbook design from the drive's setpoint -> position response ``G``.

    * ``lead``: the integer in ``[0, max_lead]`` that keeps ``|1 - k_r z^lead G| < 1`` up to
      the highest frequency (phase cancellation, Tomizuka);
    * ``Q``: a Hamming-window FIR of ``2 q + 1`` taps (scipy ``firwin``, unit DC gain)
      with its cutoff at half of that learnable band (or ``cutoff_hz``), applied centred
      (zero phase). Raises :class:`ConfigError` if the result is not stable.
    """
    if not (math.isfinite(gain) and gain > 0.0):
        raise ConfigError(f"gain must be a positive number, got {gain!r}")
    if q_half_length < 1:
        raise ConfigError(f"q_half_length must be >= 1, got {q_half_length!r}")
    w = np.linspace(np.pi / drive.Ts / points, np.pi / drive.Ts, points)
    G = drive.frequency_response(w)
    best_lead, best_band = 0, 0.0
    for lead in range(max_lead + 1):
        contracts = np.abs(1.0 - gain * np.exp(1j * w * lead * drive.Ts) * G) < 1.0
        band = float(w[-1]) if contracts.all() else float(w[np.argmin(contracts)])
        if band > best_band:
            best_lead, best_band = lead, band
    nyquist_hz = 0.5 / drive.Ts
    band_hz = best_band / (2.0 * np.pi)
    if cutoff_hz is None:
        cutoff_hz = min(0.5 * band_hz, 0.9 * nyquist_hz)
    elif not (math.isfinite(cutoff_hz) and 0.0 < cutoff_hz < nyquist_hz):
        raise ConfigError(f"cutoff_hz must be in (0, {nyquist_hz:g}) Hz, got {cutoff_hz!r}")
    taps = scipy.signal.firwin(2 * q_half_length + 1, cutoff_hz, fs=1.0 / drive.Ts)
    taps = np.asarray(taps, dtype=float)
    taps.setflags(write=False)
    margin = plugin_stability(drive, gain, best_lead, taps, points)
    if margin >= 1.0:
        raise ConfigError(
            f"plug-in RC with k_r={gain:g}, lead={best_lead}, {taps.size}-tap Q at "
            f"{cutoff_hz:g} Hz is unstable on this drive (max |Q(1 - k_r z^L G)| = "
            f"{margin:.3f}); lower the Q cutoff or the gain"
        )
    return PluginRCDesign(gain, best_lead, taps, cutoff_hz, band_hz, margin)


class _History:
    """Samples indexed by absolute sample number; keeps at least the last ``keep``."""

    def __init__(self, keep: int) -> None:
        self._keep = keep
        self._data = np.zeros(4 * keep)
        self._first = 0  # absolute sample number of _data[0]
        self._size = 0

    @property
    def end(self) -> int:
        return self._first + self._size

    def append(self, values: FloatArray) -> None:
        count = values.shape[0]
        if self._size + count > self._data.shape[0]:
            kept = min(self._size, self._keep)
            drop = self._size - kept
            self._data[:kept] = self._data[drop : self._size].copy()
            self._first += drop
            self._size = kept
            if self._size + count > self._data.shape[0]:
                grown = np.zeros(2 * (self._size + count))
                grown[: self._size] = self._data[: self._size]
                self._data = grown
        self._data[self._size : self._size + count] = values
        self._size += count

    def window(self, start: int, stop: int) -> FloatArray:
        """Samples ``start .. stop-1``; samples before number 0 read as zero."""
        if stop > self.end:
            raise ValueError(f"samples up to {stop - 1} requested, only {self.end - 1} recorded")
        if start >= self._first:
            return self._data[start - self._first : stop - self._first]
        if self._first > 0:
            raise ValueError(f"sample {start} was already discarded")
        if stop <= 0:
            return np.zeros(stop - start)
        return np.concatenate([np.zeros(-start), self._data[:stop]])


class PluginRC:
    """The plug-in RC law, streaming: :meth:`outputs` then :meth:`record`, in order.

    Sample numbers start at 0. ``start`` is the first sample whose output may be
    nonzero (before it the controller only listens); errors before sample 0 and
    outputs before ``start`` count as zero.
    """

    def __init__(self, period: int, design: PluginRCDesign, start: int = 0) -> None:
        taps = np.asarray(design.q_taps, dtype=float)
        if taps.ndim != 1 or taps.size % 2 == 0:
            raise ShapeError(f"q_taps must be a 1-D array of odd length, got {taps.shape}")
        if not np.allclose(taps, taps[::-1]):
            raise ConfigError("q_taps must be symmetric (zero-phase Q)")
        self.q = (taps.size - 1) // 2
        if design.lead < 0:
            raise ConfigError(f"lead must be >= 0 samples, got {design.lead}")
        self.max_block = period - design.lead - self.q
        if self.max_block < 1:
            raise ConfigError(
                f"period {period} is too short for lead {design.lead} and a Q of "
                f"{taps.size} taps: need period > lead + q"
            )
        self.period = period
        self.design = design
        self._taps = taps
        self._gain = design.gain
        self._lead = design.lead
        self.start = start
        keep = period + self.q + self.max_block + 1
        self._u = _History(keep)
        self._e = _History(keep)

    def outputs(self, count: int) -> FloatArray:
        """``u_rc`` for the next ``count`` samples (``count <= period - lead - q``)."""
        if count < 1 or count > self.max_block:
            raise ValueError(f"count must be in [1, {self.max_block}], got {count}")
        k0 = self._u.end
        last_error_needed = k0 + count - 1 - self.period + self._lead + self.q
        if last_error_needed >= self._e.end:
            raise ValueError(
                f"outputs from sample {k0} need errors up to sample {last_error_needed}; "
                f"only {self._e.end - 1} recorded: call record() first"
            )
        q = self.q
        lo = k0 - self.period - q
        u_past = self._u.window(lo, lo + count + 2 * q)
        e_past = self._e.window(lo + self._lead, lo + self._lead + count + 2 * q)
        x = u_past + self._gain * e_past
        if count == 1:
            out = np.array([float(self._taps @ x)])
        else:
            out = np.convolve(x, self._taps, mode="valid")
        # before start the controller is off
        if k0 < self.start:
            out[: min(count, self.start - k0)] = 0.0
        self._u.append(out)
        return out

    def step(self, error: float) -> float:
        """One sample at ``Ts``: record the next error, return the next output.

        The drive's per-sample form of :meth:`record` + :meth:`outputs`; the error may lag
        the output by up to ``period - lead - q`` samples.
        """
        if not math.isfinite(error):
            raise ValueError("error is NaN or inf; a plug-in RC must not learn it")
        self._e.append(np.array([error]))
        return float(self.outputs(1)[0])

    def record(self, errors: ArrayLike) -> None:
        """Tracking errors (desired minus measured) of the next samples, in order."""
        e = np.asarray(errors, dtype=float).reshape(-1)
        if not np.isfinite(e).all():
            raise ValueError("errors contain NaN or inf; a plug-in RC must not learn them")
        self._e.append(e)
