"""ISO 9283 pose repeatability RP of the simulated robot.

    python benchmarks/bench_repeatability.py [--seeds 0 1 2] [--approaches 30]

The cell of `calib/cell.toml` with its truth (`calib/sim_truth.yaml`, whose
`repeatability` table is on by default) approaches its home configuration 30 times from
the same side (every joint 0.1 rad below, a smooth move back, 0.5 s of settling) and the
true marker position is read each time (`vision_rc.sim.repeatability`); RP = l_bar +
3 S_l of the distances from the barycentre. The baseline in the same run is the same
robot with `repeatability: null` (a perfectly repeatable robot: only the encoder
quantisation differs). The class figure to compare with: a 6 kg payload industrial arm's
data sheet gives +-0.03 mm (ISO 9283 pose repeatability); the class range is 0.02-0.05 mm.
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import numpy as np

from vision_rc.config.cell import load_cell_config
from vision_rc.sim.cell import Cell
from vision_rc.sim.repeatability import ISO_APPROACHES, measure_pose_repeatability
from vision_rc.sim.truth import load_sim_truth

#: the class range of a mid-size industrial arm's RP (m)
CLASS_RANGE_M = (0.02e-3, 0.05e-3)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--approaches", type=int, default=ISO_APPROACHES)
    args = parser.parse_args()
    cfg = load_cell_config()
    truth = load_sim_truth(cfg.sim_truth)
    rows = [("repeatability: null (baseline)", dataclasses.replace(truth, repeatability=None),
             args.seeds[:1]),
            ("calib/sim_truth.yaml", truth, args.seeds)]
    print(f"ISO 9283 RP, {args.approaches} approaches of home; class range "
          f"{CLASS_RANGE_M[0] * 1e3:g}-{CLASS_RANGE_M[1] * 1e3:g} mm")
    print(f"{'robot':34s} {'seed':>4s} {'RP mm':>8s} {'l_bar mm':>9s} {'S_l mm':>8s} "
          f"{'wall s':>7s}")
    for name, t, seeds in rows:
        for seed in seeds:
            t0 = time.perf_counter()
            with Cell(cfg, np.random.default_rng(seed), truth=t) as cell:
                r = measure_pose_repeatability(cell, cell.home, approaches=args.approaches)
            print(f"{name:34s} {seed:4d} {r.rp * 1e3:8.4f} {r.l_bar * 1e3:9.4f} "
                  f"{r.s_l * 1e3:8.4f} {time.perf_counter() - t0:7.1f}")


if __name__ == "__main__":
    main()
