"""``vision-rc run --space joint``: the joint-space RC on the simulated cell."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

from vision_rc.apps.run import main, predicted_contraction, run_joint
from vision_rc.config.cell import DEFAULT_CELL_FILE, load_cell_config

# short cycles through the same code: 20 via-points, 0.25 s knot span (5 s per cycle)
SHORT = {"n": 20}


@pytest.fixture(scope="module")
def short_config():
    from dataclasses import replace

    return replace(load_cell_config(), T=0.25)


@pytest.fixture(scope="module")
def learned(short_config):
    return run_joint(short_config, 6, seed=0, **SHORT)


def _rms(result, which: str = "measured") -> np.ndarray:
    return np.array([row[which]["knot_rms"] for row in result.table()])


def test_knot_error_falls_100x_within_5_cycles_and_the_whole_path_80_percent(learned) -> None:
    knot = _rms(learned)
    path = learned.path_max_measured
    assert knot[0] > 1e-2  # gravity and payload sag without gravity compensation
    assert knot[5] < knot[0] / 100
    assert np.all(np.diff(knot) < 0)
    assert path[5] < 0.2 * path[0]
    # the link angles follow too, down to the transmission twist the encoders cannot see
    assert _rms(learned, "true")[5] < _rms(learned, "true")[0] / 3


@pytest.fixture(scope="module")
def repeatable_config(short_config, tmp_path_factory):
    """The short cell on a perfectly repeatable robot (``repeatability: null``)."""
    from dataclasses import replace

    import yaml

    truth = yaml.safe_load(Path(short_config.sim_truth).read_text())
    truth["repeatability"] = None
    path = tmp_path_factory.mktemp("repeatable") / "sim_truth.yaml"
    path.write_text(yaml.safe_dump(truth))
    return replace(short_config, sim_truth=path)


@pytest.fixture(scope="module")
def learned_repeatable(repeatable_config):
    """The learning run on the repeatable robot: by cycle 4 the knot error of the default
    robot is within a few times its varying friction's floor, which the contraction of
    the loop does not describe."""
    return run_joint(repeatable_config, 6, seed=0, **SHORT)


def test_stability_report_on_the_first_learning_cycles_predicts_the_contraction(
        learned_repeatable) -> None:
    c = predicted_contraction(learned_repeatable, degree=3, r=4, kp=1.0, fit_cycles=(1, 2),
                              predict=(2, 3, 4))
    assert 0 < c["observed_mean"] < 1
    assert c["predicted_mean"] == pytest.approx(c["observed_mean"], rel=0.2)
    assert c["kp_max"] > 1.0  # kp = 1 inside the stable range
    assert c["bound"] < 1.0


def test_learning_off_runs_10_cycles_without_drift(repeatable_config,
                                                  learned_repeatable) -> None:
    # on the perfectly repeatable robot (the default one repeats to its RP, not exactly)
    result = run_joint(repeatable_config, 10, seed=0, learning=False, **SHORT)
    # cycle 0 of a learning run is the cycle before learning, up to the last r control
    # points that its own first errors already move on the continuous seam
    assert _rms(learned_repeatable)[0] == pytest.approx(_rms(result)[0], rel=1e-2)
    knots = result.measured_knots
    assert np.all(np.isfinite(knots))
    # the same reference every cycle: the cell repeats itself (no drift, no blow-up) to
    # an encoder count; cycle 0 still carries the start from rest, 0.3 urad
    assert np.max(np.abs(knots[2:] - knots[1])) <= 6e-8 + 1e-12
    assert np.max(np.abs(knots[0] - knots[1])) < 1e-6
    assert np.ptp(result.path_max_true[1:]) < 1e-8
    assert 1e-2 < result.path_max_measured[0] < 0.2


def _noisy_config(tmp_path: Path) -> Path:
    text = DEFAULT_CELL_FILE.read_text()
    text = text.replace("noise_rad = 0.0", "noise_rad = 2e-6")
    text = re.sub(r'"([a-z_A-Z]+\.yaml)"', lambda m: f'"{DEFAULT_CELL_FILE.parent / m.group(1)}"',
                  text)
    path = tmp_path / "cell.toml"
    path.write_text(text)
    return path


def test_the_same_seed_gives_an_identical_summary(tmp_path: Path) -> None:
    config = _noisy_config(tmp_path)
    args = ["--space", "joint", "--cycles", "2", "--n", "12", "--T", "0.2", "--quiet",
            "--config", str(config)]
    for name, seed in (("a", "3"), ("b", "3"), ("c", "4")):
        assert main([*args, "--seed", seed, "--summary", str(tmp_path / f"{name}.json")]) == 0
    a, b, c = ((tmp_path / f"{x}.json").read_bytes() for x in "abc")
    assert a == b
    assert a != c  # the seed drives the encoder noise


def test_summary_follows_the_design_contract(tmp_path: Path, capsys) -> None:
    out = tmp_path / "run" / "summary.json"
    assert main(["--space", "joint", "--cycles", "2", "--n", "12", "--T", "0.2",
                 "--summary", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "knot rms" in printed and "real time" in printed
    data = json.loads(out.read_text())
    assert {k: data[k] for k in ("scenario", "space", "degree", "n", "T", "Ts", "kp", "seed")} == {
        "scenario": "joint", "space": "joint", "degree": 3, "n": 12, "T": 0.2, "Ts": 0.001,
        "kp": 1.0, "seed": 0}
    assert [c["cycle"] for c in data["cycles"]] == [0, 1]
    for cycle in data["cycles"]:
        for which in ("measured", "true"):
            assert set(cycle[which]) == {"knot_rms", "knot_max", "path_max"}
            assert all(np.isfinite(v) and v >= 0 for v in cycle[which].values())
        assert cycle["rejected"] == 0 and cycle["missing"] == 0


def test_bad_arguments_are_reported(tmp_path: Path, capsys) -> None:
    assert main(["--space", "workspace", "--cycles", "1"]) == 2
    assert "vision-rc launch" in capsys.readouterr().err
    assert main(["--space", "joint", "--cycles", "1", "--T", "0.2005"]) == 1
    assert "multiple of Ts" in capsys.readouterr().err


@pytest.mark.slow
@pytest.mark.long  # the paper's Scenario A, every parameter: a long run
def test_the_paper_scenario_a_on_the_default_cell() -> None:
    """Fig. 15 path, n = 60, T = 0.5 s, kp = 1: what benchmarks/RESULTS.md reports."""
    result = run_joint(load_cell_config(), 6, seed=0)
    knot = _rms(result)
    assert knot[5] < knot[0] / 100
    assert result.path_max_measured[5] < 0.2 * result.path_max_measured[0]
