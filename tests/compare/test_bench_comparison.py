"""The section III-C comparison on a shortened run: the claims it checks and its outputs."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from vision_rc.apps.bench import check_claims, main
from vision_rc.compare.comparison import CONTROLLERS, BenchResult, run_servo_bench

ITERATIONS = 12


@pytest.fixture(scope="module")
def result() -> BenchResult:
    return run_servo_bench(ITERATIONS, seed=0, repeats=2)  # repeats must agree exactly


def test_bspline_rc_converges_at_the_knots_at_the_gain_set_rate(result: BenchResult) -> None:
    half = result.runs["bspline_rc"].knot_rms
    one = result.runs["bspline_rc_kp1"].knot_rms
    # Kp = 0.5: the low-frequency error halves per cycle (|1 - 0.5 G| with G ~ 1) ...
    assert half[1] / half[0] == pytest.approx(0.5, abs=0.02)
    # ... never faster than that, and no slower than the measured contraction bound
    contraction = result.bspline_stability["bspline_rc"]["contraction"]
    assert 0.5 ** 10 * 0.9 < half[10] / half[0] < contraction ** 10
    # Kp = 1 is the paper's one-cycle convergence up to the drive's lag
    assert one[10] / one[0] < 1e-3
    assert one[10] < half[10]
    # between the knots the error stops at the drive's intersample level
    path = result.runs["bspline_rc_kp1"].path_rms
    assert path[ITERATIONS] > 10 * one[ITERATIONS]


def test_pso_is_far_behind_the_bspline_rc(result: BenchResult) -> None:
    pso = result.runs["pso_rc"]
    assert pso.knot_rms[0] == pytest.approx(result.runs["plugin_rc"].knot_rms[0])
    assert pso.knot_rms[ITERATIONS] > 10 * result.runs["bspline_rc"].knot_rms[10]


def test_json_has_the_issue_shape(result: BenchResult) -> None:
    doc = json.loads(json.dumps(result.to_json()))
    assert doc["iterations"] == ITERATIONS
    assert set(doc["controllers"]) == set(CONTROLLERS)
    assert doc["controllers"]["bspline_rc"]["kp"] == 0.5
    assert doc["controllers"]["bspline_rc_kp1"]["kp"] == 1.0
    for entry in doc["controllers"].values():
        for key in ("knot_rms", "path_rms"):
            values = entry[key]
            assert len(values) == ITERATIONS + 1
            assert all(math.isfinite(v) and v >= 0.0 for v in values)
        for key in ("controller_s_per_sim_s", "loop_s_per_sim_s"):
            assert math.isfinite(entry[key]) and entry[key] > 0.0
        assert entry["controller_s_per_sim_s"] <= entry["loop_s_per_sim_s"]
    same = doc["extra"]["plugin_rc_batched"]["max_knot_rms_difference_to_per_sample"]
    assert same < 1e-12
    for name in CONTROLLERS:  # the reported time is the best of the repeats
        repeats = doc["extra"]["timings_all_repeats"][name]["controller_s_per_sim_s"]
        assert len(repeats) == 2
        assert doc["controllers"][name]["controller_s_per_sim_s"] == min(repeats)


def test_claims_are_reported_with_numbers(result: BenchResult) -> None:
    claims = check_claims(result)
    assert len(claims) == 8
    texts = {text: ok for text, ok, _ in claims}
    assert texts["bspline_rc_kp1: knot error at iteration 10 <= 1e-3 of iteration 0"]
    assert all(numbers for _, _, numbers in claims)


def test_cli_writes_json_and_figure(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out_json, out_png = tmp_path / "servo.json", tmp_path / "fig" / "servo.png"
    code = main(["servo", "--iterations", "2", "--repeats", "1", "--json", str(out_json),
                 "--plot", str(out_png)])
    assert code == 0
    doc = json.loads(out_json.read_text())
    assert len(doc["controllers"]["pso_rc"]["knot_rms"]) == 3
    assert out_png.stat().st_size > 10_000
    text = capsys.readouterr().out
    for name in CONTROLLERS:
        assert name in text


def test_cli_rejects_bad_arguments(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["servo", "--iterations", "0"]) == 2
    assert "--iterations" in capsys.readouterr().err
    assert main(["servo", "--pso-nodes", "2"]) == 2
    assert "nodes" in capsys.readouterr().err
    assert main(["servo", "--repeats", "0"]) == 2
    assert "repeats" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["nonsense"])


def test_errors_are_deterministic() -> None:
    a = run_servo_bench(2, seed=3, repeats=1).to_json()
    b = run_servo_bench(2, seed=3, repeats=1).to_json()
    for name in CONTROLLERS:
        np.testing.assert_array_equal(a["controllers"][name]["knot_rms"],  # type: ignore[index]
                                      b["controllers"][name]["knot_rms"])  # type: ignore[index]
