"""``vision-rc bench servo``: the paper's section III-C comparison, as a table and a figure."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from vision_rc.compare.comparison import CONTROLLERS, BenchResult, run_servo_bench
from vision_rc.compare.pso_rc import PSOParameters
from vision_rc.errors import ConfigError

__all__ = ["check_claims", "format_table", "main"]

#: ``--json`` without a path: the JSON object goes to stdout
STDOUT = Path("-")


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="vision-rc bench",
        description="Benchmarks. 'servo': B-spline RC vs plug-in RC vs PSO spline "
                    "compensator on a simulated servo drive (paper section III-C).",
    )
    sub = parser.add_subparsers(dest="bench", required=True)
    servo = sub.add_parser("servo", help="the section III-C comparison")
    servo.add_argument("--json", type=Path, nargs="?", const=STDOUT, metavar="PATH",
                       help="the results as JSON: alone, one JSON object on stdout (the "
                            "table goes to stderr); with PATH, written there")
    servo.add_argument("--plot", type=Path, help="write a PNG like Figs. 13-14 here")
    servo.add_argument("--iterations", type=int, default=100,
                       help="learning iterations after iteration 0 (default 100)")
    servo.add_argument("--seed", type=int, default=0, help="seed of the PSO (default 0)")
    servo.add_argument("--repeats", type=int, default=3,
                       help="timed runs per controller, interleaved; the minimum is "
                            "reported (default 3)")
    servo.add_argument("--pso-nodes", type=int, default=PSOParameters.nodes,
                       help=f"PSO compensator: spline nodes per cycle (default "
                            f"{PSOParameters.nodes})")
    servo.add_argument("--pso-particles", type=int, default=PSOParameters.particles,
                       help=f"PSO compensator: swarm size (default {PSOParameters.particles})")
    servo.add_argument("--pso-evaporation", type=float, default=PSOParameters.base_evaporation,
                       help="base evaporation rate per cycle")
    servo.add_argument("--seam", choices=("continuous", "cycle"), default="continuous",
                       help="B-spline RC: run the law on the knot stream (default) or wrap "
                            "it inside each cycle")
    servo.add_argument("--plugin-q-half-length", type=int, default=10,
                       help="plug-in RC: Q has 2q+1 taps (default q = 10)")
    servo.add_argument("--plugin-q-cutoff", type=float, default=None,
                       help="plug-in RC: Q cutoff in Hz (default: half the learnable band)")
    return parser


def _at(values: Sequence[float] | NDArray[np.float64], iteration: int) -> str:
    return f"{values[iteration]:9.2e}" if iteration < len(values) else f"{'-':>9}"


def format_table(result: BenchResult) -> str:
    K = result.iterations
    shown = [i for i in (0, 1, 10, 100) if i <= K]
    if K not in shown:
        shown.append(K)
    head_its = " ".join(f"{'it ' + str(i):>9}" for i in shown)
    lines = [
        f"{'controller':<16} {'knot RMS [rad]':<{10 * len(shown)}}"
        f"{'path RMS [rad]':<{10 * len(shown)}}{'controller':>12}{'whole loop':>12}",
        f"{'':<16} {head_its} {head_its} {'[s/sim s]':>11} {'[s/sim s]':>11}",
    ]
    for name in CONTROLLERS:
        run = result.runs[name]
        knots = " ".join(_at(run.knot_rms, i) for i in shown)
        path = " ".join(_at(run.path_rms, i) for i in shown)
        lines.append(f"{name:<16} {knots} {path} {run.controller_s_per_sim_s:11.2e} "
                     f"{run.loop_s_per_sim_s:11.2e}")
    batched = result.plugin_batched
    note = "(same law, one call per knot span: same errors)"
    lines.append(f"{'plugin_rc/batch':<16} {note:<{20 * len(shown) + 1}}"
                 f"{batched.controller_s_per_sim_s:11.2e} {batched.loop_s_per_sim_s:11.2e}")
    return "\n".join(lines)


def check_claims(result: BenchResult) -> list[tuple[str, bool, str]]:
    """The issue's "must show" items, each with the measured numbers behind it."""
    r = result.runs
    K = result.iterations
    out: list[tuple[str, bool, str]] = []
    ten = min(10, K)
    for name in ("bspline_rc", "bspline_rc_kp1"):
        k = r[name].knot_rms
        ratio = k[ten] / k[0]
        out.append((f"{name}: knot error at iteration {ten} <= 1e-3 of iteration 0",
                    bool(ratio <= 1e-3), f"ratio {ratio:.2e}"))
    pso, bs = r["pso_rc"].knot_rms[K], r["bspline_rc"].knot_rms[ten]
    out.append((f"pso_rc at iteration {K} worse than bspline_rc at iteration {ten} (knots)",
                bool(pso > bs), f"{pso:.2e} vs {bs:.2e} rad"))
    pso_p, bs_p = r["pso_rc"].path_rms[K], r["bspline_rc"].path_rms[ten]
    out.append((f"pso_rc at iteration {K} worse than bspline_rc at iteration {ten} (path)",
                bool(pso_p > bs_p), f"{pso_p:.2e} vs {bs_p:.2e} rad"))
    plug = r["plugin_rc"].knot_rms
    tail = plug[max(1, K - 10):]
    floor = float(tail.min()) if tail.size else float("nan")
    spread = float(tail.max() / tail.min()) if tail.size and tail.min() > 0 else float("inf")
    bs_final = float(r["bspline_rc"].knot_rms[K])
    out.append(("plugin_rc settles on a floor (last 10 iterations within 10 %) above the "
                "B-spline RC's knot error",
                bool(spread < 1.1 and floor > bs_final),
                f"floor {floor:.2e} rad (spread {spread:.3f}), B-spline {bs_final:.2e} rad"))
    bs_c = r["bspline_rc"].controller_s_per_sim_s
    for other, limit in (("plugin_rc", 0.1), ("pso_rc", 0.01)):
        ratio = bs_c / r[other].controller_s_per_sim_s
        out.append((f"bspline_rc controller time <= {limit:g} x {other}'s",
                    bool(ratio <= limit), f"ratio {ratio:.3f}"))
    ratio = bs_c / result.plugin_batched.controller_s_per_sim_s
    out.append(("bspline_rc controller time <= 0.1 x plugin_rc's, plug-in batched per knot",
                bool(ratio <= 0.1), f"ratio {ratio:.3f}"))
    return out


def main(argv: Sequence[str] | None = None) -> int:
    args = _parser().parse_args(list(sys.argv[1:] if argv is None else argv))
    if args.iterations < 1:
        print(f"vision-rc bench servo: --iterations must be >= 1, got {args.iterations}",
              file=sys.stderr)
        return 2
    try:
        pso = PSOParameters(nodes=args.pso_nodes, particles=args.pso_particles,
                            base_evaporation=args.pso_evaporation,
                            max_evaporation=max(args.pso_evaporation,
                                                PSOParameters.max_evaporation))
    except ConfigError as exc:
        print(f"vision-rc bench servo: {exc}", file=sys.stderr)
        return 2
    try:
        result = run_servo_bench(args.iterations, args.seed, pso,
                                 plugin_q_half_length=args.plugin_q_half_length,
                                 plugin_q_cutoff_hz=args.plugin_q_cutoff, seam=args.seam,
                                 repeats=args.repeats)
    except ConfigError as exc:
        print(f"vision-rc bench servo: {exc}", file=sys.stderr)
        return 2
    out = sys.stderr if args.json == STDOUT else sys.stdout
    sc = result.scenario
    d = result.plugin_design
    print(f"servo: {sc.drive.motor.name}, Ts = {sc.Ts * 1e3:g} ms, T = {sc.T * 1e3:g} ms "
          f"(N = {sc.N}), n = {sc.n}, Ttot = {sc.Ttot:g} s, {args.iterations} iterations", file=out)
    print(f"times: minimum of {args.repeats} interleaved runs per controller "
          "(errors identical in every run)", file=out)
    print(f"B-spline RC: core BSplineRC, r = 4, seam = {result.seam!r}; kp = 0.5 and 1", file=out)
    print(f"plug-in RC: k_r = {d.gain:g}, lead = {d.lead} samples, Q = {len(d.q_taps)}-tap "
          f"zero-phase FIR, cutoff {d.q_cutoff_hz:.0f} Hz, max|Q(1 - k_r z^L G)| = "
          f"{d.stability:.3f}", file=out)
    for name in ("bspline_rc", "bspline_rc_kp1"):
        s = result.bspline_stability.get(name, {})
        if s:
            print(f"{name}: measured kp_max = {s['kp_max']:.2f}, contraction = "
                  f"{s['contraction']:.3f} (core stability_report, first cycles)", file=out)
    print(file=out)
    print(format_table(result), file=out)
    print(file=out)
    for text, ok, numbers in check_claims(result):
        print(f"[{'yes' if ok else 'NO '}] {text}: {numbers}", file=out)
    for name in CONTROLLERS:
        run = result.runs[name]
        print(f"{name}: peak current {run.peak_current:.2f} A (continuous "
              f"{sc.drive.motor.max_continuous_current:g} A, stall "
              f"{sc.drive.motor.stall_current:g} A), peak voltage {run.peak_voltage:.1f} V "
              f"(nominal {sc.drive.motor.nominal_voltage:g} V)", file=out)
    if args.json == STDOUT:
        print(json.dumps(result.to_json()), flush=True)
    elif args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(result.to_json(), indent=1))
        print(f"wrote {args.json}", file=out)
    if args.plot is not None:
        from vision_rc.compare.plot import plot_bench

        print(f"wrote {plot_bench(result, args.plot)}", file=out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
