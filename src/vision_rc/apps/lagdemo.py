"""The core's convergence demo: the B-spline RC on a lagged, disturbed plant.

A 2-D closed path in the yz plane (60 via-points, T = 0.5 s, Ts = 1 ms) is streamed
through the core's generator into :class:`~vision_rc.plants.LaggedPlant` (a 6 Hz
second-order closed loop with a gain error and a sag, per axis); the plant's position at
each via-point instant is the measurement. The learning law runs in its streaming form,
keyed by (cycle, via index), exactly as the services run it.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from vision_rc.core import BSplineGenerator, BSplineRC, sample_periodic, stability_report
from vision_rc.plants.lagged import LaggedPlant, LaggedPlantConfig
from vision_rc.task.schedule import Schedule

__all__ = ["LagDemoConfig", "closed_yz_path", "run_lag_demo"]

FloatArray = NDArray[np.float64]


def closed_yz_path(n: int = 60, width: float = 0.30, height: float = 0.20) -> FloatArray:
    """``(n, 2)`` via-points (y, z) on a smooth closed curve, metres, centred at 0."""
    t = 2 * np.pi * np.arange(n) / n
    y = 0.5 * width * np.sin(t)
    z = 0.5 * height * np.sin(2 * t) * 0.8 + 0.5 * height * 0.2 * np.cos(t)
    return np.stack([y, z], axis=1)


@dataclass(frozen=True)
class LagDemoConfig:
    n: int = 60
    T: float = 0.5
    Ts: float = 1e-3
    degree: int = 3
    kp: float = 1.0
    r: int | None = 4
    cycles: int = 8
    f_n: float = 6.0
    zeta: float = 0.7
    gain: float = 0.97
    sag: float = 0.004  # m, downward on z
    seed: int = 0
    noise: float = 0.0  # m, measurement noise (std)

    @property
    def N(self) -> int:
        N = round(self.T / self.Ts)
        if not math.isclose(N * self.Ts, self.T, rel_tol=1e-9):
            raise ValueError(f"T/Ts must be an integer, got T={self.T}, Ts={self.Ts}")
        return int(N)


def run_lag_demo(config: LagDemoConfig, *, echo: bool = True) -> dict[str, object]:
    """Run the demo; return the summary (docs/architecture.md §7 layout, joint-free fields)."""
    rng = np.random.default_rng(config.seed)
    N, n, d = config.N, config.n, config.degree
    clock = Schedule.in_process(n, N, d, Ts_ns=round(config.Ts * 1e9))
    via = closed_yz_path(n)
    rc = BSplineRC(via, degree=d, kp=config.kp, r=config.r, seam="continuous")
    desired = sample_periodic(rc.nominal_control_points, d, N)  # sample i*N = via i

    def sag(y: FloatArray) -> FloatArray:
        return np.broadcast_to(np.array([0.0, -config.sag]), y.shape)

    plant = LaggedPlant(
        LaggedPlantConfig(f_n=config.f_n, zeta=config.zeta, gain=config.gain, Ts=config.Ts,
                          disturbance=sag),
        dim=2,
        initial=desired[clock.path_phase(0)],  # where the generator's output starts
    )
    # start on the periodic curve: no transient before control point 0 of cycle 0
    gen = BSplineGenerator.periodic_start(rc.nominal_control_points, N, degree=d)
    knot_errors = np.full((config.cycles, n, 2), np.nan)
    path_max = np.zeros(config.cycles)
    applied = np.zeros((config.cycles, n, 2))
    measured = np.zeros((config.cycles, n, 2))
    for knot in range(clock.end_knot(config.cycles)):
        cycle_of_point, index_of_point = divmod(knot, n)
        cp = rc.next_control_point()
        if cycle_of_point < config.cycles:
            applied[cycle_of_point, index_of_point] = cp
        y = plant.step(gen.push(cp))
        at = clock.via_at(knot * N)  # the via-point this chunk's first sample lands on
        if at is None:
            continue
        c, i = at
        sample0 = clock.path_phase(knot * N)
        ref = desired[sample0 : sample0 + N]
        path_max[c] = max(path_max[c], float(np.max(np.linalg.norm(y - ref, axis=1))))
        y_meas = y[0] + rng.normal(0.0, config.noise, size=2) if config.noise else y[0]
        measured[c, i] = y_meas
        err = via[i] - y_meas
        knot_errors[c, i] = err
        rc.observe(c, i, err)
    rows = []
    for c in range(config.cycles):
        norms = np.linalg.norm(knot_errors[c], axis=1)
        rows.append({"cycle": c,
                     "measured": {"knot_pos_rms": float(np.sqrt(np.mean(norms**2))),
                                  "knot_pos_max": float(norms.max())},
                     "true": {"path_pos_max": float(path_max[c])},
                     "rejected": 0, "missing": 0})
    report = stability_report(applied[:2], measured[:2], degree=d, r=config.r, kp=config.kp,
                              warn=False)
    # the asymptotic rate from cycles 0-2: cycle 0 -> 1 alone is a smooth correction
    fit = min(config.cycles, 3)
    rate_report = stability_report(applied[:fit], measured[:fit], degree=d, r=config.r,
                                   kp=config.kp, warn=False)
    summary: dict[str, object] = {
        "scenario": "core-lag", "space": "yz", "degree": d, "n": n, "T": config.T,
        "Ts": config.Ts, "kp": config.kp, "seed": config.seed,
        "config": asdict(config),
        "stability": {"kp_max": report.kp_max, "contraction": report.contraction},
        "cycles": rows,
    }
    if echo:
        print(f"core demo: {n} via-points, T={config.T} s, Ts={config.Ts} s, degree {d}, "
              f"kp={config.kp}, plant {config.f_n} Hz zeta={config.zeta} gain={config.gain} "
              f"sag={config.sag * 1e3:.1f} mm")
        print(f"stability_report from cycles 0-1: kp_max={report.kp_max:.3f}, "
              f"sup|1-kp H G| over the excited bins={report.contraction:.4f}")
        lo, hi = rate_report.rate_interval
        print(f"stability_report from cycles 0-{fit - 1}: asymptotic rate per cycle "
              f"{rate_report.rate:.4f} (95 % interval {lo:.4f}-{hi:.4f}), slowest mode at "
              f"{rate_report.deciding_frequency:.3f} rad/knot, excitation "
              f"{rate_report.excitation.value}")
        for sentence in rate_report.warnings:
            print(f"  warning: {sentence}")
        print(f"{'cycle':>5} {'knot rms mm':>12} {'knot max mm':>12} {'path max mm':>12} "
              f"{'knot ratio':>11}")
        base = rows[0]["measured"]["knot_pos_rms"]  # type: ignore[index]
        for row in rows:
            meas = row["measured"]
            print(f"{row['cycle']:>5} {meas['knot_pos_rms'] * 1e3:>12.4f} "  # type: ignore[index]
                  f"{meas['knot_pos_max'] * 1e3:>12.4f} "  # type: ignore[index]
                  f"{row['true']['path_pos_max'] * 1e3:>12.4f} "  # type: ignore[index]
                  f"{meas['knot_pos_rms'] / base:>11.2e}")  # type: ignore[index]
    return summary


def write_summary(summary: dict[str, object], path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(summary, indent=1) + "\n")
