"""The learning law (20) and the stability analysis (19), (22)."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from vision_rc.apps.lagdemo import LagDemoConfig, run_lag_demo
from vision_rc.core import (
    BSplineRC,
    interpolation_fir,
    sample_periodic,
    stability_report,
    via_point_weights,
)


def _via(n: int = 30, dim: int = 2, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.normal(size=(n, dim))


def _knot_values(P: np.ndarray, d: int = 3) -> np.ndarray:
    """What an ideal plant reaches at the knots: the spline at the via-point instants."""
    return sample_periodic(P, d, 4)[::4]


@pytest.mark.parametrize("d", [3, 5])
def test_ideal_plant_exact_inverse_kp1_converges_in_one_update(d: int) -> None:
    via = _via()
    offset = np.array([0.01, -0.02])  # a periodic disturbance the plant adds (here constant)
    rc = BSplineRC(via, degree=d, kp=1.0, r=None)
    e0 = via - (_knot_values(rc.control_points, d) + offset)
    assert np.abs(e0).max() > 0.01
    rc.update(e0)
    e1 = via - (_knot_values(rc.control_points, d) + offset)
    np.testing.assert_allclose(e1, 0.0, atol=1e-12)


def test_nominal_control_points_interpolate() -> None:
    via = _via()
    rc = BSplineRC(via)
    np.testing.assert_allclose(_knot_values(rc.control_points), via, atol=1e-12)


def test_fir_update_is_the_convolution_of_eq_20() -> None:
    via = _via(n=20, dim=1)
    rc = BSplineRC(via, kp=0.7, r=4)
    e = np.random.default_rng(3).normal(size=(20, 1))
    h = interpolation_fir(3, 4)
    expected = rc.control_points.copy()
    for i in range(20):
        expected[i] += 0.7 * sum(h[l + 4] * e[(i - l) % 20] for l in range(-4, 5))
    np.testing.assert_allclose(rc.update(e), expected, atol=1e-14)


def test_matrix_gain_and_validity_mask() -> None:
    via = _via(n=16, dim=3)
    K = np.diag([1.0, 0.5, 0.2])
    K[0, 1] = 0.1
    rc = BSplineRC(via, kp=K)
    e = np.random.default_rng(4).normal(size=(16, 3))
    valid = np.ones(16, dtype=bool)
    valid[[2, 9]] = False
    e_nan = e.copy()
    e_nan[~valid] = np.nan  # a rejected measurement may be NaN: it is left out, not used
    delta = rc.update(e_nan, valid) - rc.nominal_control_points
    e_left_out = np.where(valid[:, None], e, 0.0)
    h = interpolation_fir(3, 4)
    C = sum(h[l + 4] * np.roll(np.eye(16), l, axis=0) for l in range(-4, 5))
    np.testing.assert_allclose(delta, C @ e_left_out @ K.T, atol=1e-14)


def test_refused_update_leaves_state_unchanged() -> None:
    rc = BSplineRC(_via(n=12))
    before = rc.control_points.copy()
    with pytest.raises(ValueError, match=r"errors must have shape \(12, 2\), got \(11, 2\)"):
        rc.update(np.zeros((11, 2)))
    with pytest.raises(ValueError, match="NaN or inf"):
        bad = np.zeros((12, 2))
        bad[3, 1] = np.inf
        rc.update(bad)
    with pytest.raises(ValueError, match="valid must be a boolean array"):
        rc.update(np.zeros((12, 2)), valid=np.ones(12))
    np.testing.assert_array_equal(rc.control_points, before)
    assert rc.cycle == 0


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"via_points": np.zeros((8, 2)), "r": 4}, r"r=4 spans 9 via-points but the path has only"),
        ({"via_points": np.zeros((3, 2))}, "needs at least 4"),
        ({"via_points": np.zeros((12, 2)), "kp": -1.0}, "kp must be a positive"),
        ({"via_points": np.zeros((12, 2)), "kp": np.eye(3)},
         r"kp must be a scalar or have shape \(2, 2\)"),
        ({"via_points": np.zeros((12, 2)), "degree": 0}, "degree"),
        ({"via_points": np.zeros((12, 2, 2))}, r"shape \(n,\) or \(n, dim\)"),
        ({"via_points": np.full((12, 2), np.nan)}, "NaN"),
        ({"via_points": np.zeros((12, 2)), "seam": "wrap"}, "seam must be"),
    ],
)
def test_constructor_refuses_bad_input(kwargs: dict, match: str) -> None:  # type: ignore[type-arg]
    with pytest.raises(ValueError, match=match):
        BSplineRC(**kwargs)


def _stream_cycle(rc: BSplineRC) -> np.ndarray:
    return np.array([rc.next_control_point() for _ in range(rc.n)])


@pytest.mark.parametrize("r", [4, None])
def test_streaming_equals_cycle_form_when_errors_arrive_in_time(r: int | None) -> None:
    via = _via(n=20, dim=3)
    K = np.array([[1.0, 0.2, 0.0], [0.0, 0.8, 0.0], [0.1, 0.0, 0.5]])
    batch = BSplineRC(via, kp=K, r=r)
    stream = BSplineRC(via, kp=K, r=r)
    rng = np.random.default_rng(7)
    emitted = _stream_cycle(stream)  # cycle 0
    np.testing.assert_allclose(emitted, batch.control_points)
    for cycle in range(5):
        errors = rng.normal(size=(20, 3))
        valid = rng.random(20) > 0.2
        batch.update(errors, valid)
        for i in rng.permutation(20):  # arrival order does not matter
            if valid[i]:
                stream.observe(cycle, int(i), errors[i])
        emitted = _stream_cycle(stream)
        np.testing.assert_allclose(emitted, batch.control_points, atol=1e-13)


def test_continuous_seam_is_eq_20_on_the_knot_stream() -> None:
    n, r = 16, 4
    via = _via(n=n, dim=1)
    rc = BSplineRC(via, kp=0.6, r=r, seam="continuous")
    h = interpolation_fir(3, r)
    rng = np.random.default_rng(2)
    m = 2
    errors: dict[int, float] = {}
    p_stream: list[float] = []
    nominal = rc.nominal_control_points[:, 0]
    for knot in range(6 * n):
        p = rc.next_control_point()[0]
        # naive eq. (20) on the stream: p(k) = p(k-n) + kp sum_l h(l) e(k - n - l)
        previous = nominal[knot] if knot < n else p_stream[knot - n]
        expected = previous + 0.6 * sum(
            h[l + r] * errors.get(knot - n - l, 0.0) for l in range(-r, r + 1)
        )
        assert abs(p - expected) < 1e-12, (knot, p, expected)
        p_stream.append(p)
        via_knot = knot - m  # the via-point measured as this chunk starts
        if via_knot >= 0:
            e = float(rng.normal())
            errors[via_knot] = e
            rc.observe(via_knot // n, via_knot % n, [e])


def test_late_errors_roll_forward_not_lost() -> None:
    via = _via(n=12, dim=1)
    rc = BSplineRC(via, r=4)
    _stream_cycle(rc)
    early = [rc.next_control_point() for _ in range(5)]  # cycle 1 started before errors came
    e = np.random.default_rng(9).normal(size=(12, 1)) * 0.1
    for i in range(12):
        rc.observe(0, i, e[i])
    late = [rc.next_control_point() for _ in range(7)]
    cycle2 = _stream_cycle(rc)
    expected = BSplineRC(via, r=4)
    expected.update(e)
    nominal = rc.nominal_control_points
    np.testing.assert_allclose(np.array(early), nominal[:5])  # too late for these ...
    np.testing.assert_allclose(np.array(late), expected.control_points[5:], atol=1e-14)
    np.testing.assert_allclose(cycle2, expected.control_points, atol=1e-14)  # ... applied once


def test_a_revised_error_is_the_error_plus_its_change_for_the_points_still_to_come() -> None:
    via = _via(n=12, dim=1)
    e = np.random.default_rng(10).normal(size=(12, 1)) * 0.1
    change = np.zeros((12, 1))
    change[3], change[4] = 0.05, -0.02
    # in time: observe, then revise before any control point of cycle 1 is out
    rc = BSplineRC(via, r=4)
    _stream_cycle(rc)
    for i in range(12):
        rc.observe(0, i, e[i])
    rc.revise(0, 3, change[3])
    rc.revise(0, 4, change[4])
    expected = BSplineRC(via, r=4)
    expected.update(e + change)
    np.testing.assert_allclose(_stream_cycle(rc), expected.control_points, atol=1e-14)
    # late: five control points of cycle 1 out before the revision; they never get it
    # (the next cycle measures what they left), the other seven do
    rc = BSplineRC(via, r=4)
    _stream_cycle(rc)
    for i in range(12):
        rc.observe(0, i, e[i])
    early = [rc.next_control_point() for _ in range(5)]
    rc.revise(0, 3, change[3])
    rc.revise(0, 4, change[4])
    late = [rc.next_control_point() for _ in range(7)]
    without = BSplineRC(via, r=4)
    without.update(e)
    np.testing.assert_allclose(np.array(early), without.control_points[:5], atol=1e-14)
    np.testing.assert_allclose(np.array(late), expected.control_points[5:], atol=1e-14)
    cycle2 = np.array(_stream_cycle(rc))
    np.testing.assert_allclose(cycle2[:5], without.control_points[:5], atol=1e-14)
    np.testing.assert_allclose(cycle2[5:], expected.control_points[5:], atol=1e-14)


def test_revise_refuses_an_error_never_observed_a_stale_one_and_bad_values() -> None:
    rc = BSplineRC(_via(n=12, dim=2))
    _stream_cycle(rc)
    with pytest.raises(ValueError, match="observe it instead"):
        rc.revise(0, 3, [0.1, 0.0])
    rc.observe(0, 3, [0.1, 0.0])
    with pytest.raises(ValueError, match="NaN"):
        rc.revise(0, 3, [np.nan, 0.0])
    with pytest.raises(ValueError, match=r"change must have shape \(2,\)"):
        rc.revise(0, 3, [0.0])
    rc.observe(0, 4, [0.1, 0.0])
    _stream_cycle(rc)
    rc.observe(1, 4, [0.1, 0.0])
    for _ in range(2):
        _stream_cycle(rc)
    with pytest.raises(ValueError, match=r"stale|observe it instead"):
        rc.revise(1, 4, [0.0, 0.0])


def test_observe_refuses_duplicates_future_stale_and_bad_values() -> None:
    rc = BSplineRC(_via(n=12, dim=2))
    with pytest.raises(ValueError, match="from the future"):
        rc.observe(0, 0, [0.0, 0.0])
    _stream_cycle(rc)
    rc.observe(0, 3, [0.1, 0.0])
    with pytest.raises(ValueError, match="already observed"):
        rc.observe(0, 3, [0.1, 0.0])
    with pytest.raises(ValueError, match="via_index must be"):
        rc.observe(0, 12, [0.1, 0.0])
    with pytest.raises(ValueError, match="NaN"):
        rc.observe(0, 4, [np.nan, 0.0])
    with pytest.raises(ValueError, match=r"error must have shape \(2,\)"):
        rc.observe(0, 4, [0.0])
    for _ in range(3):
        _stream_cycle(rc)
    with pytest.raises(ValueError, match="stale"):
        rc.observe(1, 5, [0.0, 0.0])


def test_circulant_estimate_on_a_memoryless_plant() -> None:
    n = 40
    via = _via(n=n, dim=2, seed=5)
    w = via_point_weights(3)
    g = np.array([0.6, 0.3])  # the via-point value smears into the next knot

    def plant(P: np.ndarray) -> np.ndarray:
        V = sum(wl * np.roll(P, -(l - 1), axis=0) for l, wl in enumerate(w))
        return g[0] * V + g[1] * np.roll(V, 1, axis=0) + 0.01  # + a constant disturbance

    rc = BSplineRC(via, kp=1.0)
    P, Y = [], []
    for _ in range(12):
        P.append(rc.control_points)
        Y.append(plant(rc.control_points))
        rc.update(via - Y[-1])
    report = stability_report(np.array(P[:2]), np.array(Y[:2]), method="circulant")
    e = np.array([np.sqrt(np.mean((via - y) ** 2)) for y in Y])
    observed = (e[-1] / e[-5]) ** 0.25
    assert report.contraction < 1
    assert abs(observed - report.contraction) / report.contraction < 0.1
    # eq. (19): at low frequency L ~ 0.9, so kp_max ~ 2 / 0.9 at most
    assert 1.0 < report.kp_max < 2.3


def _rms(summary: dict) -> np.ndarray:  # type: ignore[type-arg]
    return np.array([c["measured"]["knot_pos_rms"] for c in summary["cycles"]])


def test_lagged_plant_contracts_at_the_predicted_rate() -> None:
    summary = run_lag_demo(LagDemoConfig(n=40, cycles=12, f_n=2.0, zeta=0.7), echo=False)
    rms = _rms(summary)
    predicted = summary["stability"]["contraction"]  # type: ignore[index]
    observed = (rms[11] / rms[6]) ** (1 / 5)
    assert 0.2 < predicted < 0.9
    assert abs(observed - predicted) / predicted < 0.10, (observed, predicted)


def test_gain_above_kp_max_diverges_and_below_converges() -> None:
    base = LagDemoConfig(n=40, cycles=10, f_n=2.0, zeta=0.7)
    kp_max = run_lag_demo(base, echo=False)["stability"]["kp_max"]  # type: ignore[index]
    assert 1.0 < kp_max < 2.0
    above = _rms(run_lag_demo(LagDemoConfig(n=40, cycles=10, f_n=2.0, zeta=0.7,
                                            kp=1.15 * kp_max), echo=False))
    below = _rms(run_lag_demo(LagDemoConfig(n=40, cycles=10, f_n=2.0, zeta=0.7,
                                            kp=0.85 * kp_max), echo=False))
    assert above[-1] > above[-4] > 0  # growing
    assert below[-1] < below[-4]


def test_stability_report_needs_two_cycles_and_matching_shapes() -> None:
    with pytest.raises(ValueError, match="at least 2 cycles"):
        stability_report(np.zeros((1, 10)), np.zeros((1, 10)))
    with pytest.raises(ValueError, match="must have the same shape"):
        stability_report(np.zeros((2, 10)), np.zeros((2, 11)))
    with pytest.raises(ValueError, match="did not change"):
        stability_report(np.zeros((2, 10)), np.zeros((2, 10)))


def test_core_imports_no_io_libraries() -> None:
    code = (
        "import sys, vision_rc.core\n"
        "bad = [m for m in ('zenoh', 'pybullet', 'cv2', 'mcap', 'scipy', 'pinocchio') "
        "if m in sys.modules]\n"
        "assert not bad, bad\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def test_set_and_replace_control_points_validate_and_drop_pending() -> None:
    via = _via(n=12, dim=2)
    rc = BSplineRC(via, r=4)
    _stream_cycle(rc)
    rc.observe(0, 5, [0.1, 0.0])
    rc.set_control_point(3, [9.0, 9.0])
    with pytest.raises(ValueError, match=r"point must have shape \(2,\)"):
        rc.set_control_point(3, [1.0])
    with pytest.raises(ValueError, match="via_index must be in"):
        rc.set_control_point(12, [1.0, 1.0])
    restored = rc.nominal_control_points + 0.5
    rc.replace_control_points(restored)
    np.testing.assert_array_equal(_stream_cycle(rc), restored)  # the pending one is gone
    with pytest.raises(ValueError, match=r"must have shape \(12, 2\)"):
        rc.replace_control_points(np.zeros((11, 2)))
