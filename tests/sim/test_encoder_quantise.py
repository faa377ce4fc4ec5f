"""The encoder's quantisation on Python floats (vision_rc.sim.cell.quantise) reads what
``np.round(y / res) * res`` read, bit for bit: halves to even, the sign of a zero, values far
out, and a diverged (not finite) reading."""

from __future__ import annotations

import numpy as np

from vision_rc.sim.cell import quantise

RES = 6e-8


def _numpy(values: list[float], res: float) -> np.ndarray:
    return np.round(np.array(values) / res) * res


def _same_bits(a: list[float], b: np.ndarray) -> bool:
    return np.array(a).tobytes() == b.tobytes()


def test_random_positions_read_as_numpy_reads_them() -> None:
    rng = np.random.default_rng(7)
    for scale in (1e-9, 1e-7, 1e-3, 1.0, 3.0):
        values = (rng.normal(size=(2000, 6)) * scale).tolist()
        for row in values:
            assert _same_bits(quantise(row, RES), _numpy(row, RES))


def test_halves_round_to_even_and_zeros_keep_their_sign() -> None:
    k = np.arange(-6, 7, dtype=float)
    halves = ((k + 0.5) * RES).tolist() + ((k - 0.5) * RES).tolist()
    zeros = [0.0, -0.0, 0.4 * RES, -0.4 * RES, -0.5 * RES, 0.5 * RES, -1e-300, 5e-324]
    for row in (halves, zeros):
        got, want = quantise(row, RES), _numpy(row, RES)
        assert _same_bits(got, want), (got, want.tolist())
    assert np.signbit(quantise([-0.3 * RES], RES)[0])  # np.round keeps -0.0


def test_a_diverged_reading_stays_not_finite_as_numpy_has_it() -> None:
    row = [1.0, float("nan"), float("inf"), -float("inf"), 0.0, 1e300]
    got, want = np.array(quantise(row, RES)), _numpy(row, RES)
    assert np.array_equal(got, want, equal_nan=True)
