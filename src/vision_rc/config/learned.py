"""Learned control points on disk (paper section V: train once, then replay).

After training, the control points ``p^r`` that absorb the plant's periodic errors can
be applied without adaptation in lieu of the geometric ``p^*``. This module saves them
with what they were learned for, and loads them back only onto the same path: the same
via-points, degree and knot span, refusing anything else with the field that differs.

Format: JSON (readable, diffable), SI units, arrays as nested lists.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from vision_rc.errors import ConfigError

__all__ = ["LearnedControlPoints", "load_learned", "save_learned"]

FORMAT = "vision_rc.learned_control_points/1"


def _digest(via_points: NDArray[np.float64]) -> str:
    # rounded to 1e-9 so that a re-read of the same text file hashes the same
    rounded = np.round(np.asarray(via_points, dtype=float), 9) + 0.0
    return hashlib.sha256(rounded.tobytes()).hexdigest()[:16]


@dataclass(frozen=True)
class LearnedControlPoints:
    control_points: NDArray[np.float64]
    via_points: NDArray[np.float64]
    degree: int
    T: float
    space: str  # "joint" or "workspace"
    cycles_trained: int
    metadata: dict[str, Any]

    def check_matches(self, via_points: ArrayLike, degree: int, T: float, source: str = "") -> None:
        """Raise :class:`ConfigError` unless this was learned for that path."""
        via = np.asarray(via_points, dtype=float)
        where = f"{source}: " if source else ""
        if via.shape != self.via_points.shape:
            raise ConfigError(f"{where}via_points: learned for shape {self.via_points.shape}, "
                              f"this path has {via.shape}")
        if _digest(via) != _digest(self.via_points):
            raise ConfigError(f"{where}via_points: learned for a different path "
                              "(same shape, other values); retrain for this path")
        if degree != self.degree:
            raise ConfigError(f"{where}degree: learned with {self.degree}, asked for {degree}")
        if not math.isclose(T, self.T, rel_tol=1e-9):
            raise ConfigError(f"{where}T: learned with T={self.T} s, asked for T={T} s")


def save_learned(path: Path | str, learned: LearnedControlPoints) -> None:
    """Write atomically (temporary file, then rename): a crash never leaves half a file."""
    path = Path(path)
    doc = {
        "format": FORMAT,
        "space": learned.space,
        "degree": learned.degree,
        "T": learned.T,
        "cycles_trained": learned.cycles_trained,
        "via_points_sha": _digest(learned.via_points),
        "via_points": np.asarray(learned.via_points).tolist(),
        "control_points": np.asarray(learned.control_points).tolist(),
        "metadata": learned.metadata,
    }
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(doc, indent=1) + "\n")
    tmp.replace(path)


def load_learned(path: Path | str) -> LearnedControlPoints:
    path = Path(path)
    try:
        doc = json.loads(path.read_text())
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such file") from None
    except json.JSONDecodeError as exc:
        raise ConfigError(f"{path}: not JSON ({exc})") from None
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        raise ConfigError(f"{path}: format must be {FORMAT!r}, got "
                          f"{doc.get('format') if isinstance(doc, dict) else type(doc).__name__!r}")
    for key in ("space", "degree", "T", "cycles_trained", "via_points", "control_points"):
        if key not in doc:
            raise ConfigError(f"{path}: field {key!r} is missing")
    try:
        P = np.asarray(doc["control_points"], dtype=float)
        Q = np.asarray(doc["via_points"], dtype=float)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{path}: control_points/via_points must be numeric arrays ({exc})"
                          ) from None
    if P.ndim != 2 or P.shape != Q.shape:
        raise ConfigError(f"{path}: control_points {P.shape} and via_points {Q.shape} must be "
                          "equal (n, dim) arrays")
    if not (np.isfinite(P).all() and np.isfinite(Q).all()):
        raise ConfigError(f"{path}: control_points/via_points contain NaN or inf")
    if doc["space"] not in ("joint", "workspace"):
        raise ConfigError(f"{path}: space must be 'joint' or 'workspace', got {doc['space']!r}")
    learned = LearnedControlPoints(
        control_points=P, via_points=Q, degree=int(doc["degree"]), T=float(doc["T"]),
        space=str(doc["space"]), cycles_trained=int(doc["cycles_trained"]),
        metadata=dict(doc.get("metadata", {})),
    )
    if doc.get("via_points_sha") not in (None, _digest(Q)):
        raise ConfigError(f"{path}: via_points do not match their checksum (file edited?)")
    return learned
