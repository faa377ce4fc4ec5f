"""PSO repetitive spline compensator: spline, swarm bookkeeping, evaporation, determinism."""

from __future__ import annotations

import numpy as np
import pytest

from vision_rc.compare.comparison import PSOAdapter, run_controller
from vision_rc.compare.paper_setup import paper_scenario
from vision_rc.compare.pso_rc import PSOParameters, PSORepetitiveSplineCompensator
from vision_rc.errors import ConfigError


def test_spline_is_periodic_and_passes_through_the_nodes() -> None:
    pso = PSORepetitiveSplineCompensator(1000, np.random.default_rng(0),
                                         PSOParameters(nodes=10))
    nodes = np.sin(np.arange(10)) * 1e-3
    s = pso.spline(nodes)
    np.testing.assert_allclose(s[::100], nodes, atol=1e-15)
    # periodic: the jump from the last sample to the first is an ordinary step
    steps = np.abs(np.diff(np.append(s, s[0])))
    assert steps[-1] < 2 * steps[:-1].max()


def test_cycle_zero_is_uncompensated_and_sets_the_range() -> None:
    pso = PSORepetitiveSplineCompensator(200, np.random.default_rng(0))
    np.testing.assert_array_equal(pso.signal(), np.zeros(200))
    e = np.full(200, 2e-3)
    cost = pso.finish_cycle(e, np.zeros(200))
    assert cost == pytest.approx(4e-6)
    assert pso.half_width == pytest.approx(1.5 * 2e-3)
    assert pso.pbest_cost[0] == pytest.approx(cost)
    assert pso.current == 1
    assert np.abs(pso.signal()).max() > 0.0  # particle 1 is a real candidate


def test_evaporation_inflates_memories_and_grows_on_surprise() -> None:
    p = PSOParameters(particles=2, base_evaporation=0.01, max_evaporation=0.2)
    pso = PSORepetitiveSplineCompensator(100, np.random.default_rng(0), p)
    zero = np.zeros(100)
    pso.finish_cycle(np.full(100, 1e-3), zero)  # particle 0: cost 1e-6
    pso.finish_cycle(np.full(100, 1e-3), zero)  # particle 1
    remembered = pso.pbest_cost[0]
    assert remembered == pytest.approx(1e-6 * 1.01)
    assert pso.evaporation == pytest.approx(0.01)
    pso.finish_cycle(np.full(100, 1e-2), zero)  # particle 0 again, 100x worse: the plant changed
    assert pso.evaporation == pytest.approx(0.02)
    assert pso.pbest_cost[0] == pytest.approx(remembered * 1.01)  # old best kept, but fading


def test_swarm_finds_a_static_optimum() -> None:
    # plant "error = target - applied": the best signal is the target itself. A swarm
    # can converge prematurely, so most (not all) seeds must get there.
    period = 200
    ratios = []
    for seed in range(5):
        pso = PSORepetitiveSplineCompensator(period, np.random.default_rng(seed),
                                             PSOParameters(nodes=6, particles=8,
                                                           effort_weight=0.0))
        target = pso.spline(np.array([1.0, -0.5, 0.8, 0.2, -1.0, 0.3]) * 1e-3)
        first = pso.finish_cycle(target - pso.signal(), pso.signal())
        for _ in range(800):
            u = pso.signal()
            pso.finish_cycle(target - u, u)
        ratios.append(pso.gbest_cost / first)
    assert sum(r < 1e-3 for r in ratios) >= 4, ratios


def test_same_seed_same_numbers_other_seed_other_numbers() -> None:
    sc = paper_scenario()
    a = run_controller(sc, PSOAdapter(sc, np.random.default_rng(7)), 4)
    b = run_controller(sc, PSOAdapter(sc, np.random.default_rng(7)), 4)
    c = run_controller(sc, PSOAdapter(sc, np.random.default_rng(8)), 4)
    np.testing.assert_array_equal(a.knot_rms, b.knot_rms)
    assert not np.allclose(a.knot_rms[1:], c.knot_rms[1:])
    assert a.knot_rms[0] == c.knot_rms[0]  # cycle 0 has no compensation


def test_refuses_bad_input_and_parameters() -> None:
    pso = PSORepetitiveSplineCompensator(100, np.random.default_rng(0))
    with pytest.raises(ValueError, match="shape"):
        pso.finish_cycle(np.zeros(99), np.zeros(100))
    with pytest.raises(ValueError, match="NaN"):
        pso.finish_cycle(np.full(100, np.nan), np.zeros(100))
    with pytest.raises(ConfigError, match="nodes"):
        PSOParameters(nodes=2)
    with pytest.raises(ConfigError, match="evaporation"):
        PSOParameters(base_evaporation=0.5, max_evaporation=0.1)
