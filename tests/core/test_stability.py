"""The stability report against the rate the learning law really reaches (issue 14).

Plants of our own (lagged, delayed, resonant) run the law on the knot stream through the
core's generator; the report is fed the first cycles at Kp = 1 and asked for other gains;
each gain then runs many cycles and the observed asymptotic rate (a geometric fit of the
knot-error rms over the later cycles, before the noise floor) must lie below the
reported bound, with the point estimate within 20 %. Cycles that do not excite what
decides the rate must say so.
"""

from __future__ import annotations

import json
import math
import sys
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from vision_rc.config.stability import load_stability_report, save_stability_report
from vision_rc.core import BSplineGenerator, stability_report
from vision_rc.core.stability import Excitation, ExcitationWarning, StabilityReport

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))
import bench_stability


@dataclass(frozen=True)
class Plant:
    n: int = 40
    T: float = 0.1
    N: int = 20
    zeta: float = 0.7
    gain: float = 1.0
    delay: int = 0  #: pure delay, samples
    noise: float = 0.0  #: measurement noise std, m


LAGGED = Plant(n=60, T=0.5, N=500, gain=0.97)  # the core demo's plant
DELAYED = Plant(n=40, T=0.2, N=100, delay=5)
RESONANT = Plant(zeta=0.05)  # 6 Hz, T = 0.1 s, 20 samples a span, 40 via-points


def run(plant: Plant, kp: float, cycles: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Applied control points and measured via-points ``(cycles, n, 2)``, knot-error rms:
    the learning law through the plant, the benchmark's own loop (6 Hz, seed 0)."""
    return bench_stability.run_plant(bench_stability.Plant(
        "test", n=plant.n, T=plant.T, N=plant.N, f_n=6.0, zeta=plant.zeta, gain=plant.gain,
        delay=plant.delay, noise=plant.noise), kp, cycles)


def observed_rate(rms: np.ndarray, floor: float, first: int = 2) -> float:
    """Geometric fit over the later half of the cycles whose rms is above ``10 floor``."""
    above = rms > 10.0 * floor
    last = len(rms) - 1 if above.all() else int(np.argmin(above)) - 1
    assert last >= first + 4, f"the error reached the floor by cycle {last}: {rms}"
    begin = max(first, last - max((last - first) // 2, 3))
    idx = np.arange(begin, last + 1)
    return float(np.exp(np.polyfit(idx, np.log(rms[idx]), 1)[0]))


CASES = [(LAGGED, kp) for kp in (0.5, 1.0, 1.5)] \
    + [(DELAYED, kp) for kp in (0.5, 1.0, 1.5)] \
    + [(RESONANT, kp) for kp in (0.2, 0.32, 0.5)] \
    + [(Plant(zeta=0.05, noise=1e-7), 0.32)]
IDS = [f"lagged-{kp}" for kp in (0.5, 1.0, 1.5)] + [f"delayed-{kp}" for kp in (0.5, 1.0, 1.5)] \
    + [f"resonant-{kp}" for kp in (0.2, 0.32, 0.5)] + ["resonant-noisy-0.32"]


@pytest.mark.parametrize(("plant", "kp"), CASES, ids=IDS)
def test_the_observed_rate_lies_below_the_bound_and_near_the_estimate(plant: Plant,
                                                                      kp: float) -> None:
    applied, measured, _ = run(plant, 1.0, 3)  # identified from three cycles at Kp = 1
    report = stability_report(applied, measured, kp=kp)
    _, _, rms = run(plant, kp, 60)
    observed = observed_rate(rms, max(plant.noise, 1e-10 * float(rms[0])))
    assert report.excitation is Excitation.SUFFICIENT, report.warnings
    assert report.rate_interval[0] <= report.rate <= report.rate_bound
    assert observed <= report.rate_bound, (observed, report.rate_interval)
    assert abs(report.rate - observed) / observed < 0.2, (report.rate, observed)


def test_the_resonant_plant_is_slower_than_the_per_bin_sup_promises() -> None:
    # issue 14: at Kp = 0.32 the sup over the excited bins is not the slowest mode's rate
    applied, measured, _ = run(RESONANT, 1.0, 3)
    report = stability_report(applied, measured, kp=0.32)
    _, _, rms = run(RESONANT, 0.32, 60)
    observed = observed_rate(rms, 1e-10 * float(rms[0]))
    assert 0.55 < report.kp_max < 0.75  # eq. (19) is right here
    assert report.rate < 1.0 and report.stable
    assert abs(report.rate - observed) < abs(report.contraction - observed)


def test_the_core_demo_plant_is_predicted_at_its_observed_rate_not_at_the_excited_bins() -> None:
    applied, measured, rms = run(LAGGED, 1.0, 12)
    report = stability_report(applied[:3], measured[:3], kp=1.0)
    factors = rms[3:10] / rms[2:9]  # the per-cycle factors after cycle 1 (0.08-0.23)
    assert report.contraction < 0.05  # the excited bins alone promise 0.028 ...
    assert factors.min() > 2 * report.contraction
    # ... the slowest mode, near the knot rate's Nyquist frequency, decides
    assert 0.8 < report.rate / float(np.exp(np.mean(np.log(factors)))) < 1.2
    assert report.deciding_frequency > np.pi / 2


def test_a_smooth_first_correction_is_reported_as_not_exciting() -> None:
    applied, measured, _ = run(LAGGED, 1.0, 2)  # cycle 0 -> 1: a smooth correction only
    with pytest.warns(ExcitationWarning, match="not persistently exciting") as caught:
        report = stability_report(applied, measured, kp=1.0)
    assert caught[0].filename == __file__  # stacklevel: the warning names the caller
    assert report.excitation is Excitation.NARROW
    assert not report.trustworthy
    assert any("a smooth correction is not enough" in s for s in report.warnings)


def test_exciting_cycles_raise_no_warning() -> None:
    applied, measured, _ = run(LAGGED, 1.0, 3)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        report = stability_report(applied, measured, kp=1.0)
    assert report.excitation is Excitation.SUFFICIENT
    assert report.warnings == () and report.trustworthy


def test_a_change_at_one_frequency_only_is_not_persistently_exciting() -> None:
    n = 40
    k = np.arange(n)
    base = np.sin(2 * np.pi * k / n)
    P = np.stack([base, base + 0.01 * np.cos(2 * np.pi * 3 * k / n),
                  base + 0.02 * np.cos(2 * np.pi * 3 * k / n)])
    Y = 0.9 * P + 0.05 * np.roll(P, 1, axis=1)
    report = stability_report(P, Y, kp=1.0, warn=False)
    assert report.excitation is Excitation.NARROW
    assert "excite only 2 of 40 frequencies" in report.warnings[0]


def test_too_few_equations_for_the_model_say_record_more_cycles() -> None:
    rng = np.random.default_rng(1)
    P = rng.normal(size=(2, 16))  # broadband, but one change of 16 knots
    Y = 0.9 * P
    report = stability_report(P, Y, kp=1.0, warn=False)
    assert report.excitation is Excitation.FEW_CYCLES
    assert "record more cycles" in report.warnings[0]


def test_an_ideal_plant_contracts_at_one_minus_kp() -> None:
    # measured = the generator's stream at the knots (no plant), exact inverse H: H G = 1
    n, N, m = 30, 4, 2
    rng = np.random.default_rng(2)
    P = rng.normal(size=(4, n, 2)).cumsum(axis=0)
    gen = BSplineGenerator.periodic_start(P[0], N, degree=3)
    stream = np.concatenate([P.reshape(-1, 2), P[-1, :m]])  # + the last cycle's tail
    out = np.concatenate([gen.push(p) for p in stream])
    Y = out[m * N::N][: 4 * n].reshape(4, n, 2)  # via-point s is reached at knot s + m
    for kp in (0.3, 0.5, 1.5):
        report = stability_report(P, Y, r=None, kp=kp)
        assert report.rate == pytest.approx(abs(1.0 - kp), abs=1e-6)
        assert report.excitation is Excitation.SUFFICIENT


def test_a_coupled_gain_is_rated_on_the_frequency_grid() -> None:
    applied, measured, _ = run(LAGGED, 1.0, 3)
    diagonal = stability_report(applied, measured, kp=np.diag([1.0, 1.0]))
    scalar = stability_report(applied, measured, kp=1.0)
    assert diagonal.rate == scalar.rate
    coupled = stability_report(applied, measured, kp=np.array([[1.0, 1e-6], [0.0, 1.0]]))
    assert coupled.rate == pytest.approx(scalar.rate, rel=0.05)


def test_the_same_cycles_give_the_same_report() -> None:
    applied, measured, _ = run(Plant(zeta=0.05, noise=1e-6), 1.0, 3)
    a = stability_report(applied, measured, kp=0.3)
    b = stability_report(applied, measured, kp=0.3)
    assert a.rate_interval == b.rate_interval
    assert a.rate_interval[1] > a.rate_interval[0]  # noise: an interval of nonzero width


def test_a_saved_report_keeps_the_rate_and_an_old_file_still_loads(tmp_path: Path) -> None:
    applied, measured, _ = run(LAGGED, 1.0, 2)
    report = stability_report(applied, measured, kp=1.0, warn=False)
    path = tmp_path / "robot-stability.json"
    save_stability_report(path, report, degree=3, r=4, n=60, T=0.5, kp=1.0)
    back = load_stability_report(path).report
    assert back.rate == report.rate and back.rate_interval == report.rate_interval
    assert back.excitation is Excitation.NARROW and back.warnings == report.warnings
    doc = json.loads(path.read_text())
    for key in ("rate", "rate_interval", "deciding_frequency", "excitation", "warnings"):
        del doc[key]  # a file written before the rate existed
    path.write_text(json.dumps(doc))
    old = load_stability_report(path).report
    assert old.kp_max == report.kp_max and old.contraction == report.contraction
    assert math.isnan(old.rate) and old.excitation is Excitation.UNKNOWN
    assert not old.trustworthy
    assert old.stable == (report.contraction < 1.0)


def test_a_report_built_with_the_old_fields_only_is_unassessed() -> None:
    report = StabilityReport(kp_max=1.5, contraction=0.3, frequencies=np.zeros(1),
                             response=np.ones((1, 1), complex), loop=np.ones((1, 1), complex))
    assert report.excitation is Excitation.UNKNOWN and math.isnan(report.rate_bound)
    assert report.stable


def _repeatable_cell(tmp_path: Path) -> Path:
    """The default cell with the robot's non-repeatable effects off (``repeatability: null``)."""
    import re

    from vision_rc.config.cell import DEFAULT_CELL_FILE

    calib = DEFAULT_CELL_FILE.parent
    truth = (calib / "sim_truth.yaml").read_text()
    truth, count = re.subn(r"^repeatability:\n(?:[ \t]+.*\n)*", "repeatability: null\n",
                           truth, flags=re.M)
    assert count == 1, "sim_truth.yaml has no repeatability table to turn off"
    (tmp_path / "sim_truth.yaml").write_text(truth)
    text = re.sub(r'"([a-z_A-Z]+\.yaml)"',
                  lambda m: '"{}"'.format(
                      (tmp_path if m.group(1) == "sim_truth.yaml" else calib) / m.group(1)),
                  DEFAULT_CELL_FILE.read_text())
    path = tmp_path / "cell.toml"
    path.write_text(text)
    return path


def _joint_run(config_path: Path | None, kp: float, cycles: int) -> tuple[np.ndarray, ...]:
    from vision_rc.apps.run import run_joint
    from vision_rc.config.cell import DEFAULT_CELL_FILE, load_cell_config

    config = load_cell_config(config_path or DEFAULT_CELL_FILE)
    result = run_joint(config, cycles, 0, kp=kp)
    E = result.knot_errors("measured")
    rms = np.sqrt(np.mean(np.sum(E**2, axis=2), axis=1))
    return result.control_points, result.measured_knots, rms


@pytest.mark.slow
@pytest.mark.long  # the whole joint-space cell, twice
def test_the_joint_cell_is_predicted_from_its_learning_cycles(tmp_path: Path) -> None:
    # a robot that repeats itself: the error falls to the encoders' floor over many
    # cycles, so the asymptotic rate can be observed (at Kp = 1 the floor comes by cycle 5)
    kp = 0.5
    P, Y, rms = _joint_run(_repeatable_cell(tmp_path), kp, 12)
    observed = observed_rate(rms, 1e-8, first=4)
    report = stability_report(P[1:5], Y[1:5], kp=kp)  # the cell's degree 3, r = 4
    assert report.excitation is Excitation.SUFFICIENT, report.warnings
    assert observed <= report.rate_bound, (observed, report.rate_interval)
    assert abs(report.rate - observed) / observed < 0.2, (report.rate, observed)
    # cycles 0 and 1 alone: a smooth correction, and the report says so
    with pytest.warns(ExcitationWarning) as caught:
        first = stability_report(P[:2], Y[:2], kp=kp)
    assert caught[0].filename == __file__
    assert first.excitation is Excitation.NARROW
    assert first.warnings and not first.trustworthy

