"""``vision-rc run``: one in-process RC run on the simulated cell (paper Scenario A).

``vision-rc run --space joint --cycles K [--seed S] [--summary PATH]``: the cell's path
(``[scenario] path``: the Fig. 15 curve or a task-frame path file,
:mod:`vision_rc.task.path`) asked in the base frame through the nominal calibration,
mapped to joint via-points by IK on the nominal model -- or a joint-space path file's
rows taken as they are -- interpolated by the core's
periodic B-spline; the core's :class:`~vision_rc.core.bspline.BSplineGenerator` streams
the reference at ``Ts`` into the cell, and :class:`~vision_rc.core.rc.BSplineRC` learns
from the encoders read at the knot instants (errors keyed by ``(cycle, via index)``).

Clock (:meth:`Schedule.in_process <vision_rc.task.schedule.Schedule.in_process>`): the
control point handed out at knot ``k`` (sample ``k N``) is via-point ``k mod n`` of cycle
``k // n``; the generator puts via-point ``i`` of cycle ``j`` at knot ``j n + i + m``,
where the encoders are read. Cycle ``j`` of the summary covers samples
``[(j n + m) N, ((j + 1) n + m) N)``. Cycle 0 runs on the nominal control points (before
learning), except that on the continuous seam (default) the errors of its first ``r``
via-points already move its last ``r`` control points (eq. 20 on the knot stream: the
error at knot ``s`` corrects the control points at knots ``s + n - r .. s + n + r``); on
the default cell this changes cycle 0's knot rms by less than 0.05 %, and
``--no-learning`` gives the untouched baseline. Whole-path errors compare every sample
with the nominal spline through the via-points (what the robot should do), not with
the modified reference.

:func:`run_joint` holds the logic and returns a :class:`JointRunResult`; ``main`` parses
arguments, prints one row per cycle and writes ``summary.json`` (docs/architecture.md §7).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from vision_rc.apps.cli import describe
from vision_rc.config.calib import load_transform
from vision_rc.config.cell import DEFAULT_CELL_FILE, CellConfig, load_cell_config
from vision_rc.core.bspline import BSplineGenerator, sample_periodic
from vision_rc.core.rc import BSplineRC
from vision_rc.core.stability import stability_report
from vision_rc.errors import ConfigError, VisionRCError
from vision_rc.kinematics import RobotModel, solve_path
from vision_rc.task.path import (
    PathSpace,
    base_targets,
    flange_targets,
    load_path_file,
    task_via_points,
)
from vision_rc.task.schedule import Schedule

__all__ = ["JointRunResult", "joint_via_points", "main", "run_joint"]

FloatArray = NDArray[np.float64]


def joint_via_points(config: CellConfig, n: int, robot: RobotModel | None = None) -> FloatArray:
    """``(n, nq)`` joint via-points of the cell's path.

    A joint-space path file gives them row by row (one angle per joint, within the joint
    limits). Otherwise (Fig. 15 or a task-frame file) by IK on the nominal model of the
    targets ``base_T_camera(nominal) @ camera_T_task @ via_task @ inv(flange_T_marker)``,
    solved in path order from the home configuration; consecutive via-points may not
    differ by more than half of what the velocity limits allow in one knot span.
    """
    model = robot or RobotModel(config.urdf, config.flange_link)
    if config.path_file is not None:
        path = load_path_file(config.path_file, degree=config.degree)
        if path.n != n:
            raise ConfigError(f"{config.path_file}: {path.n} via-points, but n = {n} is "
                              f"asked; with a path file n comes from the file (drop --n or "
                              f"give --n {path.n})")
        if path.space is PathSpace.JOINT:
            return _joint_rows(path.rows, path.path, path.lines, model)
    vias_task = task_via_points(config.path_file, n, degree=config.degree)
    base_T_camera = load_transform(config.base_T_camera, "base", "camera")
    camera_T_task = load_transform(config.camera_T_task, "camera", "task")
    flange_T_marker = load_transform(config.flange_T_marker, "flange", "marker")
    targets = flange_targets(base_targets(vias_task, base_T_camera, camera_T_task),
                             flange_T_marker)
    home = config.home if config.home is not None else np.zeros(model.nq)
    step = 0.5 * model.limits.velocity * config.T
    return solve_path(model, targets, home, posture=home, max_joint_step_rad=step)


def _joint_rows(rows: FloatArray, where: Path, lines: tuple[int, ...],
                model: RobotModel) -> FloatArray:
    """A joint-space path file's rows, checked against the robot (joint count, limits)."""
    if rows.shape[1] != model.nq:
        raise ConfigError(f"{where}: {rows.shape[1]} joint columns (q1..q{rows.shape[1]}), but "
                          f"{model.urdf.name} has {model.nq} joints "
                          f"({', '.join(model.joint_names)}); give q1..q{model.nq}")
    lo, hi = model.limits.lower, model.limits.upper
    bad = np.argwhere((rows < lo) | (rows > hi))
    if bad.size:
        i, j = (int(x) for x in bad[0])
        raise ConfigError(f"{where} line {lines[i]} (via-point {i}): q{j + 1} = "
                          f"{rows[i, j]:g} rad is outside the limits of joint "
                          f"{model.joint_names[j]!r}, [{lo[j]:g}, {hi[j]:g}] rad")
    return np.array(rows, dtype=float)


@dataclass
class JointRunResult:
    """Everything a joint-space run measured (arrays indexed ``[cycle, via, joint]``)."""

    via_points: FloatArray
    control_points: FloatArray  #: used in each cycle
    measured_knots: FloatArray  #: encoders at the knot instants
    true_knots: FloatArray  #: link angles at the knot instants
    path_max_measured: FloatArray  #: per cycle, rad
    path_max_true: FloatArray
    timing_s: dict[str, float] = field(default_factory=dict)
    samples: int = 0

    @property
    def cycles(self) -> int:
        return len(self.path_max_true)

    def knot_errors(self, which: str = "measured") -> FloatArray:
        knots = self.measured_knots if which == "measured" else self.true_knots
        return self.via_points[None, :, :] - knots

    def table(self) -> list[dict[str, Any]]:
        rows = []
        for j in range(self.cycles):
            entry: dict[str, Any] = {"cycle": j}
            for which, path_max in (("measured", self.path_max_measured),
                                    ("true", self.path_max_true)):
                norms = np.linalg.norm(self.knot_errors(which)[j], axis=1)
                entry[which] = {"knot_rms": float(np.sqrt(np.mean(norms**2))),
                                "knot_max": float(np.max(norms)),
                                "path_max": float(path_max[j])}
            entry["rejected"] = 0
            entry["missing"] = 0
            rows.append(entry)
        return rows


def run_joint(config: CellConfig, cycles: int, seed: int = 0, *, learning: bool = True,
              n: int | None = None, kp: float | None = None, degree: int | None = None,
              r: int | None = None, seam: str = "continuous",
              progress: Callable[[dict[str, Any]], None] | None = None
              ) -> JointRunResult:
    """The joint-space RC loop on the simulated cell (see the module doc).

    ``seam="continuous"`` runs eq. (20) on the knot stream (the errors of the last
    via-points of a cycle, which arrive ``m`` knots late, correct the next control points
    on the stream instead of waiting a cycle); ``"cycle"`` is the per-cycle ILC view.
    """
    from vision_rc.sim import Cell  # PyBullet only when a run is asked for

    if cycles < 1:
        raise ConfigError(f"cycles must be >= 1, got {cycles}")
    n = config.n if n is None else n
    kp = config.kp if kp is None else kp
    degree = config.degree if degree is None else degree
    r = config.r if r is None else r
    N = config.N
    if degree < 1 or degree % 2 == 0:
        raise ConfigError(f"degree {degree} must be odd (the via-points sit on knots)")
    clock = Schedule.in_process(n, N, degree, Ts_ns=round(config.Ts * 1e9))
    timing = {"ik_s": 0.0, "generator_rc_s": 0.0, "cell_s": 0.0, "bookkeeping_s": 0.0}
    t0 = time.perf_counter()
    robot = RobotModel(config.urdf, config.flange_link)
    vias = joint_via_points(config, n, robot)
    timing["ik_s"] = time.perf_counter() - t0
    nq = robot.nq
    rc = BSplineRC(vias, degree=degree, kp=kp, r=r, seam=seam)
    desired = sample_periodic(rc.nominal_control_points, degree, N)  # sample i*N = via i
    generator = BSplineGenerator.periodic_start(rc.control_points, N, degree)
    cell = Cell(config, np.random.default_rng(seed))
    cps = np.empty((cycles, n, nq))
    meas = np.empty((cycles, n, nq))
    true = np.empty((cycles, n, nq))
    path_meas = np.zeros(cycles)
    path_true = np.zeros(cycles)
    try:
        for k in range(clock.end_knot(cycles)):
            tb = time.perf_counter()
            # the knot instant of a via-point: encoders now, before its span runs
            at = clock.via_at(k * N)
            if at is not None:
                j, i = at
                y = cell.encoders()
                meas[j, i] = y
                true[j, i] = cell.link_positions()
                if learning and j < cycles - 1:
                    rc.observe(j, i, vias[i] - y)
                if i == n - 1 and progress is not None:
                    progress(_row(j, vias, meas, true, path_meas, path_true))
            tg = time.perf_counter()
            cycle_of_cp, index_of_cp = rc.next_cycle, rc.next_index
            p = rc.next_control_point()
            if cycle_of_cp < cycles:
                cps[cycle_of_cp, index_of_cp] = p
            chunk = generator.push(p)
            tc = time.perf_counter()
            if k == 0:
                cell.reset(chunk[0], sample=0)  # at rest where the reference starts
            cell.push_setpoints(k * N, chunk)
            trace = cell.run((k + 1) * N, record=at is not None)
            te = time.perf_counter()
            if trace is not None and at is not None:
                j, phase = at[0], clock.path_phase(k * N)
                ref = desired[phase:phase + N]
                path_meas[j] = max(path_meas[j],
                                   float(np.max(np.linalg.norm(ref - trace.encoders, axis=1))))
                path_true[j] = max(path_true[j], float(
                    np.max(np.linalg.norm(ref - trace.link_positions, axis=1))))
            tf = time.perf_counter()
            timing["generator_rc_s"] += tc - tg
            timing["cell_s"] += te - tc
            timing["bookkeeping_s"] += (tg - tb) + (tf - te)
        samples = cell.sample
    finally:
        cell.close()
    result = JointRunResult(vias, cps, meas, true, path_meas, path_true, timing, samples)
    return result


def _row(j: int, vias: FloatArray, meas: FloatArray, true: FloatArray,
         path_meas: FloatArray, path_true: FloatArray) -> dict[str, Any]:
    em = np.linalg.norm(vias - meas[j], axis=1)
    et = np.linalg.norm(vias - true[j], axis=1)
    return {"cycle": j, "knot_rms_measured": float(np.sqrt(np.mean(em**2))),
            "knot_max_measured": float(em.max()), "path_max_measured": float(path_meas[j]),
            "knot_rms_true": float(np.sqrt(np.mean(et**2))), "knot_max_true": float(et.max()),
            "path_max_true": float(path_true[j])}


def predicted_contraction(result: JointRunResult, degree: int, r: int, kp: float,
                          fit_cycles: tuple[int, int] = (1, 2),
                          predict: Sequence[int] = (2, 3, 4)) -> dict[str, Any]:
    """What :func:`~vision_rc.core.stability.stability_report` fed ``fit_cycles`` predicts.

    The report estimates the loop ``H G`` per DFT bin from the control points applied and
    the encoders measured in the two cycles. ``bound`` is its contraction (the sup over
    bins of ``|1 - kp H G|``, eq. 22). ``predicted[c]`` applies the per-bin factors to the
    measured knot errors of cycle ``c``: the predicted ``||e_{c+1}|| / ||e_c||``;
    ``observed[c]`` is the measured ratio. ``*_mean`` are geometric means over
    ``predict``.
    """
    a, b = fit_cycles
    report = stability_report(result.control_points[a:b + 1], result.measured_knots[a:b + 1],
                              degree=degree, r=r, kp=kp, warn=False)
    n = result.via_points.shape[0]
    freqs = 2 * np.pi * np.fft.fftfreq(n)
    bins = np.array([int(np.argmin(np.abs(freqs - f))) for f in report.frequencies])
    E = np.fft.fft(result.knot_errors("measured"), axis=1)  # (cycles, n, dim)
    predicted, observed = {}, {}
    for c in predict:
        if c + 1 >= result.cycles:
            break
        now, nxt = E[c, bins], E[c + 1, bins]
        predicted[c] = float(np.linalg.norm((1.0 - kp * report.loop) * now)
                             / np.linalg.norm(now))
        observed[c] = float(np.linalg.norm(nxt) / np.linalg.norm(now))
    if not predicted:
        raise ConfigError(f"need at least {min(predict) + 2} cycles to compare predictions")
    return {"bound": float(report.contraction), "kp_max": float(report.kp_max),
            "rate": float(report.rate), "rate_interval": report.rate_interval,
            "excitation": report.excitation.value, "warnings": list(report.warnings),
            "predicted": predicted, "observed": observed,
            "predicted_mean": float(np.exp(np.mean(np.log(list(predicted.values()))))),
            "observed_mean": float(np.exp(np.mean(np.log(list(observed.values())))))}


def summary(result: JointRunResult, config: CellConfig, seed: int, kp: float,
            degree: int, n: int) -> dict[str, Any]:
    """``summary.json`` of a joint-space run (docs/architecture.md §7); a run on a path
    file also names the file (``"path"``)."""
    out: dict[str, Any] = {"scenario": "joint", "space": "joint", "degree": degree, "n": n,
                           "T": config.T, "Ts": config.Ts, "kp": kp, "seed": seed}
    if config.path_file is not None:
        out["path"] = config.path_file.name
    out["cycles"] = result.table()
    return out


def _format_row(row: dict[str, Any]) -> str:
    return (f"{row['cycle']:>5d}  {row['knot_rms_measured']:11.3e} "
            f"{row['knot_max_measured']:11.3e} {row['path_max_measured']:11.3e}  "
            f"{row['knot_rms_true']:11.3e} {row['knot_max_true']:11.3e} "
            f"{row['path_max_true']:11.3e}")


_HEADER = (f"{'cycle':>5}  {'knot rms':>11} {'knot max':>11} {'path max':>11}  "
           f"{'knot rms':>11} {'knot max':>11} {'path max':>11}\n"
           f"{'':>5}  {'measured (encoders), rad':^35}  {'true (link angles), rad':^35}")


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="vision-rc run", description=describe(__doc__))
    parser.add_argument("--space", choices=["joint", "workspace"], default="joint",
                        help="joint: learn on the encoders (this command); workspace runs as "
                             "the multi-process cell (vision-rc demo)")
    parser.add_argument("--cycles", type=int, default=8, help="learning cycles (default 8)")
    parser.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    parser.add_argument("--summary", type=Path, default=None, help="write summary.json here")
    parser.add_argument("--config", type=Path, default=DEFAULT_CELL_FILE, help="cell TOML file")
    parser.add_argument("--n", type=int, default=None, help="via-points (default: cell file)")
    parser.add_argument("--T", type=float, default=None, help="knot span, s (default: cell file)")
    parser.add_argument("--kp", type=float, default=None,
                        help="learning gain (default: cell file)")
    parser.add_argument("--degree", type=int, default=None,
                        help="spline degree, 3 or 5 (default: cell file)")
    parser.add_argument("--seam", choices=["continuous", "cycle"], default="continuous",
                        help="how the learning law crosses the end of a cycle (core BSplineRC)")
    parser.add_argument("--no-learning", action="store_true",
                        help="run the nominal reference every cycle (the RC off)")
    parser.add_argument("--quiet", action="store_true", help="no table, no timing")
    parser.add_argument("--json", action="store_true",
                        help="print the summary (as summary.json) to stdout as one JSON "
                             "object; the table goes to stderr")
    args = parser.parse_args(argv)
    out = sys.stderr if args.json else sys.stdout
    if args.space == "workspace":
        print("vision-rc run: the workspace scenario runs as the multi-process cell "
              "(vision-rc demo / vision-rc launch services/cell.toml)", file=sys.stderr)
        return 2
    try:
        config = load_cell_config(args.config)
        if args.T is not None:
            from dataclasses import replace

            if abs(args.T / config.Ts - round(args.T / config.Ts)) > 1e-9:
                raise ConfigError(f"--T {args.T} must be a multiple of Ts = {config.Ts}")
            config = replace(config, T=args.T)
        kp = config.kp if args.kp is None else args.kp
        degree = config.degree if args.degree is None else args.degree
        n = config.n if args.n is None else args.n
        if not args.quiet:
            where = "" if config.path_file is None else f", path {config.path_file.name}"
            print(f"joint-space RC on {config.urdf.name}{where}: n = {n}, T = {config.T} s, "
                  f"Ts = {config.Ts} s, degree {degree}, kp = {kp}, "
                  f"learning {'off' if args.no_learning else 'on'}, seed {args.seed}",
                  file=out)
            print(_HEADER, file=out)
        wall = time.perf_counter()
        result = run_joint(config, args.cycles, args.seed, learning=not args.no_learning,
                           n=n, kp=kp, degree=degree, seam=args.seam,
                           progress=None if args.quiet else
                           lambda row: print(_format_row(row), file=out, flush=True))
        wall = time.perf_counter() - wall
    except VisionRCError as exc:
        print(f"vision-rc run: {exc}", file=sys.stderr)
        return 1
    data = summary(result, config, args.seed, kp, degree, n)
    if not args.quiet:
        sim_s = result.samples * config.Ts
        t = result.timing_s
        print(f"{result.samples} samples ({sim_s:.1f} s simulated) in {wall:.2f} s: "
              f"{sim_s / wall:.1f}x real time; cell {t['cell_s']:.2f} s, generator+rc "
              f"{t['generator_rc_s']:.2f} s, IK {t['ik_s']:.3f} s, bookkeeping "
              f"{t['bookkeeping_s']:.2f} s", file=out)
        if result.cycles >= 4 and not args.no_learning:
            c = predicted_contraction(result, degree, config.r, kp)
            pairs = ", ".join(f"{k}->{k + 1}: {c['predicted'][k]:.3f}/{c['observed'][k]:.3f}"
                              for k in c["predicted"])
            print(f"stability_report on learning cycles 1-2: kp_max {c['kp_max']:.3f}, "
                  f"sup|1-kp H G| {c['bound']:.3f}; per-cycle contraction predicted/observed "
                  f"{pairs}; geometric mean {c['predicted_mean']:.3f}/{c['observed_mean']:.3f}",
                  file=out)
            lo, hi = c["rate_interval"]
            print(f"asymptotic rate per cycle {c['rate']:.3f} (95 % interval {lo:.3f}-{hi:.3f}),"
                  f" excitation {c['excitation']}", file=out)
            for sentence in c["warnings"]:
                print(f"  warning: {sentence}", file=out)
    if args.summary is not None:
        args.summary.parent.mkdir(parents=True, exist_ok=True)
        args.summary.write_text(json.dumps(data, indent=1) + "\n")
    if args.json:
        print(json.dumps(data), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
