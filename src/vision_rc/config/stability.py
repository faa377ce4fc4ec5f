"""A robot's recorded stability report: saved, loaded, and used to check a gain.

A report recorded on the robot (:func:`~vision_rc.core.stability.stability_report`) is saved with
:func:`save_stability_report` and named in the cell file (``[rc] stability_report``), so a
gain that robot would not take is refused at start (:func:`check_kp`).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from vision_rc.config.validate import check_required, finite, get_field
from vision_rc.core.stability import Excitation, StabilityReport
from vision_rc.errors import ConfigError

__all__ = [
    "STABILITY_FORMAT",
    "RecordedStability",
    "check_kp",
    "load_stability_report",
    "save_stability_report",
]

if TYPE_CHECKING:
    from vision_rc.config.cell import CellConfig



# ------------------------------------------------------------------ a robot's recorded loop

#: format tag of a saved stability report. The asymptotic-rate fields (``rate``,
#: ``rate_interval``, ``deciding_frequency``, ``excitation``, ``warnings``) are optional:
#: a file written before they existed loads with a NaN rate and ``Excitation.UNKNOWN``.
STABILITY_FORMAT = "vision_rc.stability_report/1"


@dataclass(frozen=True)
class RecordedStability:
    """A :class:`~vision_rc.core.stability.StabilityReport` with what it was measured on.

    The loop ``H G`` depends on the spline degree, the FIR half-length ``r``, the number
    of via-points ``n`` (the frequency bins) and the knot span ``T`` (the plant's
    response per knot), so a report applies to a cell only when all four match.
    """

    report: StabilityReport
    degree: int
    r: int | None
    n: int
    T: float
    kp: float  #: the gain the recorded cycles ran with
    path: Path | None = None
    metadata: dict[str, Any] = field(default_factory=dict)

    def check_matches(self, cfg: CellConfig, where: str) -> None:
        """Raise :class:`ConfigError` unless ``cfg`` runs the loop this report measured."""
        source = f"recorded in {self.path}" if self.path else "recorded"
        for name, mine, theirs in (("degree", self.degree, cfg.degree), ("r", self.r, cfg.r),
                                   ("n", self.n, cfg.n)):
            if mine != theirs:
                raise ConfigError(f"{where}: {source} with {name} = {mine}, but the cell runs "
                                  f"{name} = {theirs}; record the robot again with this cell's "
                                  "settings or set them back")
        if not math.isclose(self.T, cfg.T, rel_tol=1e-9):
            raise ConfigError(f"{where}: {source} with T = {self.T} s, but the cell runs "
                              f"T = {cfg.T} s; the loop depends on T: record again")


def _complex_pairs(a: Any) -> list[Any]:
    arr = np.asarray(a)
    pairs: list[Any] = np.stack([arr.real, arr.imag], axis=-1).tolist()
    return pairs


def _number(value: float) -> float | None:
    """JSON has no NaN or inf: a value not estimated is written as null."""
    return float(value) if math.isfinite(value) else None


def _optional_number(doc: dict[str, Any], key: str, where: str) -> float:
    value = doc.get(key)
    if value is None:
        return math.nan
    if isinstance(value, bool) or not isinstance(value, (int, float)) \
            or not math.isfinite(value):
        raise ConfigError(f"{where}: {key} must be a finite number or null, got {value!r}")
    return float(value)


def _rate_fields(doc: dict[str, Any], where: str) -> dict[str, Any]:
    """The optional asymptotic-rate fields of a saved report (defaults for an old file)."""
    interval = doc.get("rate_interval", [None, None])
    if not isinstance(interval, list) or len(interval) != 2:
        raise ConfigError(f"{where}: rate_interval must be [low, high], got {interval!r}")
    pair = {"low": interval[0], "high": interval[1]}
    try:
        excitation = Excitation(doc.get("excitation", Excitation.UNKNOWN.value))
    except ValueError as exc:
        raise ConfigError(f"{where}: excitation must be one of "
                          f"{[e.value for e in Excitation]}, got {doc['excitation']!r}") from exc
    sentences = doc.get("warnings", [])
    if not isinstance(sentences, list) or not all(isinstance(t, str) for t in sentences):
        raise ConfigError(f"{where}: warnings must be a list of sentences")
    return {"rate": _optional_number(doc, "rate", where),
            "rate_interval": (_optional_number(pair, "low", f"{where} rate_interval"),
                              _optional_number(pair, "high", f"{where} rate_interval")),
            "deciding_frequency": _optional_number(doc, "deciding_frequency", where),
            "excitation": excitation, "warnings": tuple(sentences)}


def save_stability_report(path: str | Path, report: StabilityReport, *, degree: int,
                          r: int | None, n: int, T: float, kp: float,
                          metadata: dict[str, Any] | None = None) -> None:
    """Write ``report`` (from cycles run at ``kp``) as JSON, with what it was measured on."""
    doc = {"format": STABILITY_FORMAT, "degree": degree, "r": r, "n": n, "T": T, "kp": kp,
           "kp_max": float(report.kp_max), "contraction": float(report.contraction),
           "frequencies": np.asarray(report.frequencies, dtype=float).tolist(),
           "response": _complex_pairs(report.response), "loop": _complex_pairs(report.loop),
           "rate": _number(report.rate),
           "rate_interval": [_number(v) for v in report.rate_interval],
           "deciding_frequency": _number(report.deciding_frequency),
           "excitation": report.excitation.value, "warnings": list(report.warnings),
           "metadata": metadata or {}}
    Path(path).write_text(json.dumps(doc, indent=1) + "\n")


def load_stability_report(path: str | Path) -> RecordedStability:
    """Read a file :func:`save_stability_report` wrote."""
    p = Path(path)
    where = str(p)
    try:
        doc = json.loads(p.read_text())
    except OSError as exc:
        raise ConfigError(f"{where}: cannot read the stability report: "
                          f"{exc.strerror or exc}") from exc
    except json.JSONDecodeError as exc:
        raise ConfigError(f"{where}: not valid JSON: {exc}") from exc
    if not isinstance(doc, dict) or doc.get("format") != STABILITY_FORMAT:
        raise ConfigError(f"{where}: not a stability report (field 'format' must be "
                          f"{STABILITY_FORMAT!r}; write it with save_stability_report)")
    check_required(doc, ("degree", "r", "n", "T", "kp", "kp_max", "contraction",
                         "frequencies", "response", "loop"), where)

    def pairs(name: str) -> NDArray[np.complex128]:
        try:
            arr = np.asarray(doc[name], dtype=float)
        except (TypeError, ValueError) as exc:
            raise ConfigError(f"{where}: {name} must be [re, im] pairs") from exc
        if arr.ndim != 3 or arr.shape[-1] != 2 or not np.all(np.isfinite(arr)):
            raise ConfigError(f"{where}: {name} must be finite [re, im] pairs of shape "
                              f"(frequencies, dim, 2), got {arr.shape}")
        return arr[..., 0] + 1j * arr[..., 1]

    loop, response = pairs("loop"), pairs("response")
    freqs = np.asarray(doc["frequencies"], dtype=float)
    if freqs.ndim != 1 or loop.shape[0] != freqs.size or response.shape != loop.shape:
        raise ConfigError(f"{where}: frequencies {freqs.shape}, response {response.shape} and "
                          f"loop {loop.shape} do not agree")
    for key in ("kp_max", "contraction", "T", "kp"):
        finite(doc, key, where)
    for key in ("degree", "n"):
        get_field(doc, key, int, where)
    get_field(doc, "r", (int, type(None)), where)
    report = StabilityReport(kp_max=float(doc["kp_max"]), contraction=float(doc["contraction"]),
                             frequencies=freqs, response=response, loop=loop,
                             **_rate_fields(doc, where))
    meta = doc.get("metadata", {})
    return RecordedStability(report, doc["degree"], doc["r"], doc["n"], float(doc["T"]),
                             float(doc["kp"]), p, meta if isinstance(meta, dict) else {})


def check_kp(kp: float, report: StabilityReport | RecordedStability | float,
             where: str = "") -> float:
    """Refuse a scalar learning gain the recorded loop of a robot would not take.

    ``report`` is the robot's :class:`~vision_rc.core.stability.StabilityReport` (from
    :func:`~vision_rc.core.stability.stability_report` on recorded cycles), a
    :class:`RecordedStability` read back from disk, or just its ``kp_max``. With a
    report the predicted per-cycle error factor at ``kp`` is ``max |1 - kp H G|`` over
    the excited frequencies (eq. 22); it must be below 1. Returns that factor (or
    ``kp / kp_max`` when only the bound is known).
    """
    prefix = f"{where}: " if where else ""
    if isinstance(report, RecordedStability):
        report = report.report
    if isinstance(kp, bool) or not isinstance(kp, (int, float, np.floating)) \
            or not math.isfinite(kp):
        raise ConfigError(f"{prefix}kp must be a finite number, got {kp!r}")
    kp = float(kp)
    kp_max = float(report.kp_max if isinstance(report, StabilityReport) else report)
    if not (math.isfinite(kp_max) and kp_max > 0):
        raise ConfigError(f"{prefix}the recorded kp_max = {kp_max} is not a positive bound: "
                          "the recorded loop is unstable at every gain; record again with "
                          "learning on at a small kp")
    if not isinstance(report, StabilityReport):
        if not 0.0 < kp < kp_max:
            raise ConfigError(f"{prefix}kp = {kp:g} is outside this robot's stable range "
                              f"0 < kp < {kp_max:.4g} (kp_max of its stability_report); use "
                              f"kp = {0.5 * kp_max:.3g}, half the bound")
        return kp / kp_max
    loop = np.asarray(report.loop)
    if loop.size == 0:
        raise ConfigError(f"{prefix}the stability report excited no frequency; record cycles "
                          "in which the control points changed")
    contraction = float(np.max(np.abs(1.0 - kp * loop)))
    if not 0.0 < kp < kp_max or contraction >= 1.0:
        gains = np.linspace(0.0, kp_max, 201)[1:-1]
        factors = np.max(np.abs(1.0 - gains[:, None, None] * loop[None]), axis=(1, 2))
        best = int(np.argmin(factors))
        raise ConfigError(
            f"{prefix}kp = {kp:g} is outside this robot's stable range 0 < kp < "
            f"{kp_max:.4g} (stability_report of its recorded cycles): the error would change "
            f"by a factor up to {contraction:.3g} per cycle (>= 1 grows). Use kp = "
            f"{gains[best]:.3g} (fastest predicted decay, factor {factors[best]:.3g} per "
            "cycle) or any kp below the bound")
    return contraction
