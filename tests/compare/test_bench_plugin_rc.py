"""Plug-in RC: per-sample equals batched, stability design, the Q-limited floor."""

from __future__ import annotations

import numpy as np
import pytest

from vision_rc.compare.comparison import BSplineRCAdapter, PluginRCAdapter, run_controller
from vision_rc.compare.paper_setup import ServoScenario, paper_scenario
from vision_rc.compare.plugin_rc import PluginRC, PluginRCDesign, design_plugin_rc, plugin_stability
from vision_rc.errors import ConfigError


@pytest.fixture(scope="module")
def scenario() -> ServoScenario:
    return paper_scenario()


@pytest.fixture(scope="module")
def design(scenario: ServoScenario) -> PluginRCDesign:
    return design_plugin_rc(scenario.drive, 0.5)


def _naive_law(period: int, design: PluginRCDesign, errors: np.ndarray,
               start: int) -> np.ndarray:
    """u(k) = sum_j q_j [u(k-P+j) + k_r e(k-P+lead+j)] written out, zero before start."""
    q = (len(design.q_taps) - 1) // 2
    u = np.zeros(errors.shape[0])
    for k in range(start, errors.shape[0]):
        acc = 0.0
        for j in range(-q, q + 1):
            a, b = k - period + j, k - period + design.lead + j
            acc += design.q_taps[j + q] * ((u[a] if a >= 0 else 0.0)
                                           + design.gain * (errors[b] if b >= 0 else 0.0))
        u[k] = acc
    return u


def test_streaming_law_matches_the_written_out_law(design: PluginRCDesign) -> None:
    period, start = 60, 60
    rng = np.random.default_rng(3)
    errors = rng.normal(size=240)
    expected = _naive_law(period, design, errors, start)
    rc = PluginRC(period, design, start=start)
    got = []
    block = 8
    for k0 in range(0, 240, block):
        got.append(rc.outputs(block))
        rc.record(errors[k0:k0 + block])
    np.testing.assert_allclose(np.concatenate(got), expected, atol=1e-12)


def test_per_sample_and_batched_runs_give_the_same_numbers(
        scenario: ServoScenario, design: PluginRCDesign) -> None:
    a = run_controller(scenario, PluginRCAdapter(scenario, design, per_sample=True), 3)
    b = run_controller(scenario, PluginRCAdapter(scenario, design, per_sample=False), 3)
    np.testing.assert_allclose(a.knot_rms, b.knot_rms, rtol=1e-10, atol=1e-15)
    np.testing.assert_allclose(a.path_rms, b.path_rms, rtol=1e-10, atol=1e-15)
    assert a.knot_rms[3] < 0.2 * a.knot_rms[0]  # and it learns


def test_design_compensates_lag_and_is_stable(scenario: ServoScenario,
                                              design: PluginRCDesign) -> None:
    assert 0 < design.lead < 50
    np.testing.assert_allclose(design.q_taps, design.q_taps[::-1])
    assert design.q_taps.sum() == pytest.approx(1.0)
    assert design.stability < 1.0
    assert plugin_stability(scenario.drive, 0.5, design.lead, design.q_taps) == pytest.approx(
        design.stability)
    # without the lead the same Q is not stable on this drive
    assert plugin_stability(scenario.drive, 0.5, 0, design.q_taps) > design.stability


def test_unstable_choice_is_refused(scenario: ServoScenario) -> None:
    with pytest.raises(ConfigError, match="unstable"):
        design_plugin_rc(scenario.drive, 1.9, cutoff_hz=4000.0)
    with pytest.raises(ConfigError, match="cutoff_hz"):
        design_plugin_rc(scenario.drive, 0.5, cutoff_hz=6000.0)


def test_final_level_is_set_by_q(scenario: ServoScenario) -> None:
    floors = {}
    for cutoff in (100.0, None):
        d = design_plugin_rc(scenario.drive, 0.5, cutoff_hz=cutoff)
        run = run_controller(scenario, PluginRCAdapter(scenario, d, per_sample=False), 45)
        tail = run.knot_rms[-6:]
        assert tail.max() / tail.min() < 1.05  # it has settled on a floor ...
        floors[cutoff] = float(tail.mean())
    assert floors[100.0] > 1.5 * floors[None]  # ... which a narrower Q raises
    bspline = run_controller(scenario, BSplineRCAdapter(scenario, 1.0), 20)
    assert bspline.knot_rms[-1] < 1e-3 * floors[None]  # the B-spline RC has no such floor


def test_refuses_missing_and_bad_errors(design: PluginRCDesign) -> None:
    rc = PluginRC(60, design, start=0)
    with pytest.raises(ValueError, match="count"):
        rc.outputs(60)
    rc.outputs(30)
    with pytest.raises(ValueError, match="record"):
        rc.outputs(20)  # would need errors of samples not yet recorded
    with pytest.raises(ValueError, match="NaN"):
        rc.record([0.0, float("nan")])
    with pytest.raises(ValueError, match="NaN"):
        rc.step(float("inf"))
    with pytest.raises(ConfigError, match="period"):
        PluginRC(10, design)
