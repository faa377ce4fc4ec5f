"""The simulated robot is not perfectly repeatable: its ISO 9283 RP is a mid-size arm's."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from vision_rc.config.cell import CellConfig
from vision_rc.errors import ConfigError, ShapeError
from vision_rc.sim import Cell
from vision_rc.sim.repeatability import measure_pose_repeatability, pose_repeatability
from vision_rc.sim.truth import RepeatabilityConfig, load_sim_truth

#: a 6-10 kg payload industrial arm's ISO 9283 RP, from data sheets (m)
CLASS_RANGE_M = (0.02e-3, 0.05e-3)


def test_rp_is_the_mean_distance_from_the_barycentre_plus_three_deviations() -> None:
    # four points on a circle of 1 and one at the centre: distances 1, 1, 1, 1, 0
    points = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 0]], float)
    r = pose_repeatability(points + 5.0)
    np.testing.assert_allclose(r.barycentre, [5.0, 5.0, 5.0])
    assert r.l_bar == pytest.approx(0.8)
    assert r.s_l == pytest.approx(np.sqrt((4 * 0.2**2 + 0.8**2) / 4))
    assert r.rp == pytest.approx(0.8 + 3 * r.s_l)
    with pytest.raises(ShapeError, match=r"\(n >= 2, 3\)"):
        pose_repeatability(np.zeros((1, 3)))


def test_repeatability_is_on_by_default_in_the_shipped_truth(default_config: CellConfig) -> None:
    truth = load_sim_truth(default_config.sim_truth)
    assert truth.repeatability == RepeatabilityConfig()
    assert truth.repeatability.friction_rad > 0 and truth.repeatability.thermal_drift_m > 0


@pytest.mark.slow
def test_the_simulated_robots_rp_is_in_the_mid_size_arm_class(default_config: CellConfig
                                                              ) -> None:
    with Cell(default_config, np.random.default_rng(0)) as cell:
        r = measure_pose_repeatability(cell, cell.home)
    assert len(r.positions) == 30
    assert CLASS_RANGE_M[0] <= r.rp <= CLASS_RANGE_M[1], r.rp


@pytest.mark.slow
def test_without_the_effects_the_robot_repeats_to_the_encoder_quantisation(
        default_config: CellConfig) -> None:
    truth = dataclasses.replace(load_sim_truth(default_config.sim_truth), repeatability=None)
    with Cell(default_config, np.random.default_rng(0), truth=truth) as cell:
        r = measure_pose_repeatability(cell, cell.home, approaches=5)
    assert r.rp < 1e-6


def test_the_same_seed_gives_the_same_robot_and_another_seed_another(
        default_config: CellConfig) -> None:
    def run(seed: int) -> np.ndarray:
        with Cell(default_config, np.random.default_rng(seed)) as cell:
            target = cell.home + 0.05
            chunk = np.vstack([cell.move_chunk(target), np.tile(target, (300, 1))])
            cell.push_setpoints(0, chunk)
            trace = cell.run(len(chunk), record=True)
            assert trace is not None
            return trace.link_positions

    a, b, c = run(3), run(3), run(4)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)


def test_the_thermal_drift_grows_the_longest_link_first_order(default_config: CellConfig
                                                              ) -> None:
    rep = RepeatabilityConfig(friction_rad=0.0, backlash_rad=0.0, thermal_drift_m=1e-4,
                              thermal_time_s=1.0)
    truth = dataclasses.replace(load_sim_truth(default_config.sim_truth), repeatability=rep)
    with Cell(default_config, np.random.default_rng(0), truth=truth) as cell:
        before = cell.base_T_flange()[:3, 3]
        cell.push_setpoints(0, np.tile(cell.home, (1000, 1)))
        cell.run(1000)  # one time constant
        moved = cell.base_T_flange()[:3, 3] - before
    assert np.linalg.norm(moved) == pytest.approx(1e-4 * (1 - np.exp(-1.0)), rel=0.02)


@pytest.mark.parametrize(("field", "value", "match"), [
    ("friction_rad", 2.0, r"friction_rad = 2 must be in 0\.\.0\.00174533; the friction as"),
    ("backlash_rad", 0.5, r"backlash_rad = 0\.5 must be in .*arcmin"),
    ("thermal_drift_m", 0.05, r"thermal_drift_m = 0\.05 must be in .*0\.05 mm is 5e-5\)"),
    ("friction_time_s", 0.0, r"friction_time_s = 0 must be > 0 s"),
    ("frictoin_rad", 0.01, r"frictoin_rad.*friction_rad"),
])
def test_a_repeatability_table_out_of_range_or_misspelt_is_refused(
        tmp_path: Path, default_config: CellConfig, field: str, value: float,
        match: str) -> None:
    text = Path(default_config.sim_truth).read_text()
    text = text.replace("repeatability:\n", f"repeatability:\n  {field}: {value}\n", 1)
    if field in ("friction_rad", "backlash_rad", "thermal_drift_m", "friction_time_s"):
        lines = [ln for ln in text.splitlines() if not ln.startswith(f"  {field}: ")
                 or ln == f"  {field}: {value}"]
        text = "\n".join(lines) + "\n"
    path = tmp_path / "sim_truth.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=match):
        load_sim_truth(path)


def test_repeatability_null_turns_every_effect_off(tmp_path: Path,
                                                   default_config: CellConfig) -> None:
    text = Path(default_config.sim_truth).read_text().split("repeatability:\n")[0]
    path = tmp_path / "sim_truth.yaml"
    path.write_text(text + "repeatability: null\n")
    assert load_sim_truth(path).repeatability is None
