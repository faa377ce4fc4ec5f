"""`stability_report`'s prediction against the rate the learning law really reaches.

    python benchmarks/bench_stability.py [--joint]

Per plant of our own (lagged, delayed, resonant; `vision_rc.plants.LaggedPlant` with a
pure delay where asked), the learning law (`BSplineRC`, continuous seam) streams through
the core's `BSplineGenerator` into the plant; `stability_report` is fed the first cycles
at Kp = 1 and asked for several Kp; then each Kp runs many cycles and the observed
asymptotic rate is the geometric fit of the knot-error rms over the later cycles, before
the noise floor. `--joint` adds the simulated cell (`vision-rc run --space joint`, about a
minute per run): at Kp = 0.5, its robot repeatable (`repeatability: null`) and as
configured, identified from its learning cycles 1-4, observed over the later cycles of
the same run, before the floor. Prints one row per plant and Kp: the per-bin sup (`contraction`,
eq. 22), the predicted rate with its 95 % interval, the observed rate, and the
excitation verdict.
"""

from __future__ import annotations

import argparse
import re
import tempfile
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from vision_rc.apps.lagdemo import closed_yz_path
from vision_rc.core import BSplineGenerator, BSplineRC, sample_periodic, stability_report
from vision_rc.plants.lagged import LaggedPlant, LaggedPlantConfig
from vision_rc.task.schedule import Schedule

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Plant:
    name: str
    n: int = 40
    T: float = 0.1
    N: int = 20
    f_n: float = 6.0
    zeta: float = 0.7
    gain: float = 1.0
    delay: int = 0  #: pure delay, samples
    noise: float = 0.0  #: measurement noise std, m
    kps: tuple[float, ...] = field(default=(0.5, 1.0))


PLANTS = (
    Plant("lagged", n=60, T=0.5, N=500, gain=0.97, kps=(0.5, 1.0, 1.5)),
    Plant("delayed", n=40, T=0.2, N=100, delay=5, kps=(0.5, 1.0, 1.5)),
    Plant("resonant", zeta=0.05, kps=(0.2, 0.32, 0.5)),
    Plant("resonant+noise", zeta=0.05, noise=1e-7, kps=(0.2, 0.32, 0.5)),
)


def run_plant(plant: Plant, kp: float, cycles: int, seed: int = 0) -> tuple[FloatArray, ...]:
    """Applied control points, measured via-points ``(cycles, n, 2)`` and the knot rms."""
    n, N, d = plant.n, plant.N, 3
    clock = Schedule.in_process(n, N, d)
    via = closed_yz_path(n)
    rng = np.random.default_rng(seed)
    rc = BSplineRC(via, degree=d, kp=kp, r=4, seam="continuous")
    desired = sample_periodic(rc.nominal_control_points, d, N)
    start = desired[clock.path_phase(0)]
    axis = LaggedPlant(LaggedPlantConfig(
        f_n=plant.f_n, zeta=plant.zeta, gain=plant.gain, Ts=plant.T / N,
        disturbance=lambda y: np.broadcast_to(np.array([0.0, -0.004]), y.shape)),
        dim=2, initial=start)
    pending = np.tile(start, (plant.delay, 1))  # the pure delay's line
    gen = BSplineGenerator.periodic_start(rc.nominal_control_points, N, degree=d)
    applied = np.zeros((cycles, n, 2))
    measured = np.zeros((cycles, n, 2))
    for knot in range(clock.end_knot(cycles)):
        c_point, i_point = divmod(knot, n)
        cp = rc.next_control_point()
        if c_point < cycles:
            applied[c_point, i_point] = cp
        y = axis.step(gen.push(cp))
        if plant.delay:
            line = np.concatenate([pending, y])
            y, pending = line[:N], line[N:]
        at = clock.via_at(knot * N)
        if at is None:
            continue
        c, i = at
        y0 = y[0] + (plant.noise * rng.standard_normal(2) if plant.noise else 0.0)
        measured[c, i] = y0
        rc.observe(c, i, via[i] - y0)
    rms = np.sqrt(np.mean(np.sum((via[None] - measured) ** 2, axis=2), axis=1))
    return applied, measured, rms


def observed_rate(rms: FloatArray, floor: float, first: int = 2) -> tuple[float, int, int]:
    """Geometric fit of ``rms`` over the later cycles above ``10 floor``: (rate, from, to)."""
    above = rms > 10.0 * floor
    last = len(rms) - 1 if above.all() else max(int(np.argmin(above)) - 1, first + 2)
    begin = max(first, last - max((last - first) // 2, 3))
    idx = np.arange(begin, last + 1)
    slope = np.polyfit(idx, np.log(rms[idx]), 1)[0]
    return float(np.exp(slope)), int(idx[0]), int(idx[-1])


def plant_rows(plant: Plant, fit_cycles: int = 3, cycles: int = 60) -> list[dict[str, Any]]:
    applied, measured, _ = run_plant(plant, 1.0, fit_cycles)
    rows = []
    for kp in plant.kps:
        report = stability_report(applied, measured, kp=kp, warn=False)
        _, _, rms = run_plant(plant, kp, cycles)
        floor = max(plant.noise, 1e-10 * float(rms[0]))
        observed, a, b = observed_rate(rms, floor)
        rows.append({"plant": plant.name, "kp": kp, "fit": f"0-{fit_cycles - 1} @1",
                     "contraction": report.contraction, "kp_max": report.kp_max,
                     "rate": report.rate, "interval": report.rate_interval,
                     "observed": observed, "window": (a, b),
                     "excitation": report.excitation.value})
    return rows


def repeatable_cell(folder: Path) -> Path:
    """The default cell with the robot's non-repeatable effects off (``repeatability: null``)."""
    from vision_rc.config.cell import DEFAULT_CELL_FILE

    calib = DEFAULT_CELL_FILE.parent
    truth = re.sub(r"^repeatability:\n(?:[ \t]+.*\n)*", "repeatability: null\n",
                   (calib / "sim_truth.yaml").read_text(), flags=re.M)
    (folder / "sim_truth.yaml").write_text(truth)
    text = re.sub(r'"([a-z_A-Z]+\.yaml)"', lambda m: '"{}"'.format(
        (folder if m.group(1) == "sim_truth.yaml" else calib) / m.group(1)),
        DEFAULT_CELL_FILE.read_text())
    (folder / "cell.toml").write_text(text)
    return folder / "cell.toml"


def joint_rows(kp: float = 0.5, cycles: int = 14) -> list[dict[str, Any]]:
    """The cell at ``kp`` (at Kp = 1 the floor comes within five cycles: too few to fit),
    its robot repeatable and as configured (not perfectly repeatable, issue 14 section 2)."""
    from vision_rc.apps.run import run_joint
    from vision_rc.config.cell import DEFAULT_CELL_FILE, load_cell_config

    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for label, path in (("joint repeatable", repeatable_cell(Path(tmp))),
                            ("joint default", DEFAULT_CELL_FILE)):
            config = load_cell_config(path)
            result = run_joint(config, cycles, 0, kp=kp)
            P, Y = result.control_points, result.measured_knots
            E = result.knot_errors("measured")
            rms = np.sqrt(np.mean(np.sum(E**2, axis=2), axis=1))
            report = stability_report(P[1:5], Y[1:5], degree=config.degree, r=config.r,
                                      kp=kp, warn=False)
            # the floor (encoder quantisation, the robot's repeatability) once the error
            # stops falling; the fit keeps to the cycles above three times it
            falling = bool(np.all(np.diff(rms[-4:]) < 0))
            floor = 0.0 if falling else 0.3 * float(np.median(rms[-4:]))
            observed, a, b = observed_rate(rms, floor, first=1)
            rows.append({"plant": label, "kp": kp, "fit": f"1-4 @{kp:g}",
                         "contraction": report.contraction, "kp_max": report.kp_max,
                         "rate": report.rate, "interval": report.rate_interval,
                         "observed": observed, "window": (a, b),
                         "excitation": report.excitation.value})
            first = stability_report(P[:2], Y[:2], degree=config.degree, r=config.r, kp=kp,
                                     warn=False)
            print(f"{label}: knot rms per cycle, rad: "
                  f"{' '.join(f'{v:.2e}' for v in rms)}; cycles 0-1 "
                  f"only: excitation {first.excitation.value}; " + " ".join(first.warnings))
    return rows


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--joint", action="store_true", help="also the simulated cell (minutes)")
    args = ap.parse_args()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        rows = [row for plant in PLANTS for row in plant_rows(plant)]
        if args.joint:
            rows += joint_rows()
    print(f"{'plant':<15} {'Kp':>5} {'fit':>8} {'sup|1-KpHG|':>11} {'kp_max':>7} "
          f"{'rate':>7} {'95 % interval':>17} {'observed':>9} {'cycles':>7} "
          f"{'rate/obs':>8}  excitation")
    for r in rows:
        lo, hi = r["interval"]
        print(f"{r['plant']:<15} {r['kp']:>5.2f} {r['fit']:>8} {r['contraction']:>11.3f} "
              f"{r['kp_max']:>7.3f} {r['rate']:>7.3f} [{lo:>6.3f}, {hi:>6.3f}] "
              f"{r['observed']:>9.3f} {r['window'][0]:>3}-{r['window'][1]:<3} "
              f"{r['rate'] / r['observed']:>8.3f}  {r['excitation']}")


if __name__ == "__main__":
    main()
