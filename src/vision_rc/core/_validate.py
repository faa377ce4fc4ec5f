"""Argument checks shared by the core; every message names the argument and shape."""

from __future__ import annotations

import numbers

import numpy as np
from numpy.typing import ArrayLike, NDArray

from vision_rc.errors import ShapeError

FloatArray = NDArray[np.float64]


def check_positive_int(value: object, name: str) -> int:
    """``value`` must be an integer >= 1 (a float with an integral value is refused too)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or int(value) < 1:
        raise ValueError(f"{name} must be a positive integer, got {value!r}")
    return int(value)


def check_degree(degree: object, *, allow_zero: bool = False) -> int:
    low = 0 if allow_zero else 1
    if isinstance(degree, bool) or not isinstance(degree, numbers.Integral) or int(degree) < low:
        raise ValueError(f"degree must be an integer >= {low}, got {degree!r}")
    return int(degree)


def check_finite(array: NDArray[np.float64], name: str) -> None:
    if not np.isfinite(array).all():
        bad = np.argwhere(~np.isfinite(array))
        raise ShapeError(
            f"{name} (shape {array.shape}) contains NaN or inf, first at index "
            f"{tuple(int(i) for i in bad[0])}"
        )


def check_r(r: object, n: int, degree: int) -> int | None:
    if r is None:
        return None
    if isinstance(r, bool) or not isinstance(r, numbers.Integral) or int(r) < 0:
        raise ValueError(f"r must be a non-negative integer or None (exact inverse), got {r!r}")
    if 2 * int(r) + 1 > n:
        raise ValueError(
            f"r={r} spans {2 * int(r) + 1} via-points but the path has only n={n}; "
            f"use r <= {(n - 1) // 2} or r=None"
        )
    return int(r)


def check_kp(kp: ArrayLike, dim: int) -> FloatArray | float:
    arr = np.asarray(kp, dtype=float)
    if arr.ndim == 0:
        value = float(arr)
        if not np.isfinite(value) or value <= 0.0:
            raise ValueError(f"kp must be a positive finite scalar or a ({dim}, {dim}) matrix, "
                             f"got {kp!r}")
        return value
    if arr.shape != (dim, dim):
        raise ShapeError(f"kp must be a scalar or have shape ({dim}, {dim}), got {arr.shape}")
    check_finite(arr, "kp")
    return arr.copy()
