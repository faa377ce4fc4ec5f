"""Run the three controllers on one servo and score them the same way.

Every controller sees the same loop, one call per knot span (``N`` samples):

1. at the start of span ``kappa`` the position at that instant is known (the drive's
   output has no feed-through), the controller returns the ``N`` setpoints of the span;
2. the drive runs the span (exact block simulation);
3. the controller receives the ``N`` measured positions.

The time spent inside the controller's own calls is its compute time; the whole loop
(controller, drive, scoring) is timed too. Both are divided by the simulated time.
Knot error of cycle ``j``: via-point minus position at the ``n`` via instants; path
error: the nominal B-spline minus position at every sample of the cycle window.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from vision_rc.compare.paper_setup import ServoScenario
from vision_rc.compare.plugin_rc import PluginRC, PluginRCDesign, design_plugin_rc
from vision_rc.compare.pso_rc import PSOParameters, PSORepetitiveSplineCompensator
from vision_rc.core import BSplineGenerator, BSplineRC, stability_report
from vision_rc.errors import ConfigError

__all__ = [
    "CONTROLLERS",
    "BSplineRCAdapter",
    "BenchResult",
    "ControllerRun",
    "PSOAdapter",
    "PluginRCAdapter",
    "ServoController",
    "run_controller",
    "run_servo_bench",
]

FloatArray = NDArray[np.float64]


class ServoController(Protocol):
    """A plug-in module in front of the drive, called once per knot span."""

    def setpoints(self, span: int, position: float) -> FloatArray:
        """Setpoints of the ``N`` samples of ``span``; ``position`` is measured at its start."""
        ...

    def measured(self, span: int, positions: FloatArray) -> None:
        """The ``N`` positions measured during ``span``."""
        ...


class BSplineRCAdapter:
    """The core's :class:`BSplineRC` and :class:`BSplineGenerator`, streaming.

    At the start of span ``kappa >= m`` the position is the one at via-point
    ``(kappa - m) mod n`` of cycle ``(kappa - m) // n``: that error is observed, then the
    next control point is pushed into the generator (``N`` setpoints). Cycles run back
    to back, so the law runs on the knot stream (``seam="continuous"``, the paper's RC
    view of Fig. 8 / eq. 15) unless ``seam="cycle"`` is asked for.
    """

    def __init__(self, scenario: ServoScenario, kp: float, r: int = 4,
                 seam: str = "continuous") -> None:
        self.scenario = scenario
        self.rc = BSplineRC(scenario.via_points, degree=scenario.degree, kp=kp, r=r, seam=seam)
        self.generator = BSplineGenerator.periodic_start(
            scenario.nominal_control_points[:, None], scenario.N, scenario.degree)
        self.kp = kp
        self._n, self._m = scenario.n, scenario.m
        self._via = [float(v) for v in scenario.via_points]
        self._error = np.zeros(1)
        self.control_points_used: list[float] = []
        self.via_measured: list[float] = []

    def setpoints(self, span: int, position: float) -> FloatArray:
        k = span - self._m
        if k >= 0:
            cycle, via = divmod(k, self._n)
            self._error[0] = self._via[via] - position
            self.rc.observe(cycle, via, self._error)
            self.via_measured.append(position)
        point = self.rc.next_control_point()
        self.control_points_used.append(float(point[0]))
        return self.generator.push(point)[:, 0]

    def measured(self, span: int, positions: FloatArray) -> None:
        return None

    def stability(self, cycles: int) -> dict[str, float]:
        """Core's :func:`stability_report` from the control points and via positions used."""
        n = self.scenario.n
        # control points handed out for cycle j, and the via positions measured in it
        P = np.asarray(self.control_points_used[: cycles * n]).reshape(cycles, n)
        Y = np.asarray(self.via_measured[: cycles * n]).reshape(cycles, n)
        report = stability_report(P, Y, degree=self.scenario.degree, r=self.rc.r,
                                  kp=self.kp)
        return {"kp_max": report.kp_max, "contraction": report.contraction}


class PluginRCAdapter:
    """:class:`PluginRC` on the nominal path; on from cycle 1 (cycle 0 is the baseline).

    ``per_sample=True`` evaluates the law once per sample, as a drive at ``Ts`` does;
    ``False`` evaluates a whole span per call (same numbers, batched).
    """

    def __init__(self, scenario: ServoScenario, design: PluginRCDesign,
                 per_sample: bool = True) -> None:
        self.scenario = scenario
        start = (scenario.n + scenario.m) * scenario.N  # first sample of cycle 1
        self.rc = PluginRC(scenario.period_samples, design, start=start)
        self.per_sample = per_sample
        self._nominal: FloatArray = np.empty(0)
        # errors of the previous span, handed to the RC with the next span's outputs
        self._errors: FloatArray | None = None

    def setpoints(self, span: int, position: float) -> FloatArray:
        N = self.scenario.N
        self._nominal = self.scenario.span_setpoints(span)
        if self._errors is None:  # first span: nothing measured yet
            u = self.rc.outputs(N)
        elif self.per_sample:
            # one call per sample: the error of sample k - N in, the output of sample k out
            u = np.empty(N)
            step = self.rc.step
            errors = self._errors.tolist()
            for s in range(N):
                u[s] = step(errors[s])
        else:
            self.rc.record(self._errors)
            u = self.rc.outputs(N)
        return np.asarray(self._nominal + u)

    def measured(self, span: int, positions: FloatArray) -> None:
        self._errors = self._nominal - positions


class PSOAdapter:
    """:class:`PSORepetitiveSplineCompensator` over the cycle windows."""

    def __init__(self, scenario: ServoScenario, rng: np.random.Generator,
                 parameters: PSOParameters | None = None) -> None:
        self.scenario = scenario
        self.pso = PSORepetitiveSplineCompensator(scenario.period_samples, rng, parameters)
        self._signal = np.zeros(scenario.period_samples)
        self._errors = np.zeros(scenario.period_samples)
        self._nominal: FloatArray = np.empty(0)
        self._n, self._m, self._N = scenario.n, scenario.m, scenario.N
        self.costs: list[float] = []

    def _offset(self, span: int) -> tuple[int, int]:
        k = span - self._m
        return (k // self._n, (k % self._n) * self._N) if k >= 0 else (-1, 0)

    def setpoints(self, span: int, position: float) -> FloatArray:
        N = self._N
        self._nominal = self.scenario.span_setpoints(span)
        cycle, offset = self._offset(span)
        if cycle < 0:
            return np.asarray(self._nominal)
        if offset == 0:
            if cycle > 0:
                self.costs.append(self.pso.finish_cycle(self._errors, self._signal))
            self._signal = self.pso.signal()
        return np.asarray(self._nominal + self._signal[offset : offset + N])

    def measured(self, span: int, positions: FloatArray) -> None:
        cycle, offset = self._offset(span)
        if cycle >= 0:
            self._errors[offset : offset + self._N] = self._nominal - positions


@dataclass
class ControllerRun:
    """Per-cycle scores and timings of one controller (SI units)."""

    knot_rms: FloatArray  #: (cycles,) rad
    knot_max: FloatArray  #: (cycles,) rad
    path_rms: FloatArray  #: (cycles,) rad
    path_max: FloatArray  #: (cycles,) rad
    controller_s: float
    loop_s: float
    simulated_s: float
    peak_current: float  #: A
    peak_voltage: float  #: V
    error_traces: dict[int, FloatArray] = field(default_factory=dict)  #: cycle -> path error
    setpoint_traces: dict[int, FloatArray] = field(default_factory=dict)

    @property
    def controller_s_per_sim_s(self) -> float:
        return self.controller_s / self.simulated_s

    @property
    def loop_s_per_sim_s(self) -> float:
        return self.loop_s / self.simulated_s


def run_controller(scenario: ServoScenario, controller: ServoController, iterations: int,
                   keep_traces: tuple[int, ...] = ()) -> ControllerRun:
    """Run cycles ``0 .. iterations`` (cycle 0 before any learning) and score each."""
    if iterations < 0:
        raise ConfigError(f"iterations must be >= 0, got {iterations}")
    sc = scenario
    n, m, N = sc.n, sc.m, sc.N
    cycles = iterations + 1
    spans = cycles * n + m
    lifted = sc.lifted
    c_position = sc.drive.C[0]
    x = sc.initial_state.copy()
    knot = np.zeros((cycles, n))
    path_sq = np.zeros(cycles)
    path_max = np.zeros(cycles)
    traces: dict[int, list[FloatArray]] = {c: [] for c in keep_traces if 0 <= c < cycles}
    setpoint_traces: dict[int, list[FloatArray]] = {c: [] for c in traces}
    peaks = np.zeros(2)  # |current|, |voltage|
    controller_s = 0.0
    clock = time.perf_counter
    loop_start = clock()
    for span in range(spans):
        position = float(c_position @ x)
        t0 = clock()
        setpoints = controller.setpoints(span, position)
        t1 = clock()
        Y, x = lifted.step(x, setpoints, sc.span_torques(span))
        t2 = clock()
        controller.measured(span, Y[:, 0])
        controller_s += (t1 - t0) + (clock() - t2)
        k = span - m
        if k < 0:
            continue
        cycle, via = divmod(k, n)
        error = sc.span_setpoints(span) - Y[:, 0]
        knot[cycle, via] = error[0]
        path_sq[cycle] += float(error @ error)
        path_max[cycle] = max(path_max[cycle], float(np.abs(error).max()))
        np.maximum(peaks, np.abs(Y[:, 1:]).max(axis=0), out=peaks)
        if cycle in traces:
            traces[cycle].append(error)
            setpoint_traces[cycle].append(np.asarray(setpoints, dtype=float))
    loop_s = clock() - loop_start
    return ControllerRun(
        knot_rms=np.sqrt(np.mean(knot**2, axis=1)),
        knot_max=np.max(np.abs(knot), axis=1),
        path_rms=np.sqrt(path_sq / (n * N)),
        path_max=path_max,
        controller_s=controller_s,
        loop_s=loop_s,
        simulated_s=spans * N * sc.Ts,
        peak_current=float(peaks[0]),
        peak_voltage=float(peaks[1]),
        error_traces={c: np.concatenate(v) for c, v in traces.items()},
        setpoint_traces={c: np.concatenate(v) for c, v in setpoint_traces.items()},
    )


#: JSON names of the controllers, in the order they are run and printed
CONTROLLERS = ("bspline_rc", "bspline_rc_kp1", "plugin_rc", "pso_rc")


@dataclass
class BenchResult:
    """Everything one ``vision-rc bench servo`` run measured."""

    scenario: ServoScenario
    iterations: int
    seed: int
    runs: dict[str, ControllerRun]
    plugin_design: PluginRCDesign
    plugin_batched: ControllerRun
    pso_parameters: PSOParameters
    bspline_stability: dict[str, dict[str, float]]
    seam: str = "continuous"
    #: every repeat's time per simulated second, per controller (min is reported)
    timings: dict[str, dict[str, list[float]]] = field(default_factory=dict)

    def to_json(self) -> dict[str, object]:
        sc = self.scenario
        drive = sc.drive
        controllers: dict[str, object] = {}
        params: dict[str, dict[str, object]] = {
            "bspline_rc": {"kp": 0.5, "r": 4, "seam": self.seam,
                           **self.bspline_stability["bspline_rc"]},
            "bspline_rc_kp1": {"kp": 1.0, "r": 4, "seam": self.seam,
                               **self.bspline_stability["bspline_rc_kp1"]},
            "plugin_rc": {
                "k_r": self.plugin_design.gain,
                "lead_samples": self.plugin_design.lead,
                "q_taps": len(self.plugin_design.q_taps),
                "q_cutoff_hz": self.plugin_design.q_cutoff_hz,
                "stability": self.plugin_design.stability,
            },
            "pso_rc": {"seed": self.seed, **vars(self.pso_parameters)},
        }
        for name in CONTROLLERS:
            run = self.runs[name]
            controllers[name] = {
                **params[name],
                "knot_rms": run.knot_rms.tolist(),
                "path_rms": run.path_rms.tolist(),
                "knot_max": run.knot_max.tolist(),
                "path_max": run.path_max.tolist(),
                "controller_s_per_sim_s": run.controller_s_per_sim_s,
                "loop_s_per_sim_s": run.loop_s_per_sim_s,
                "peak_current": run.peak_current,
                "peak_voltage": run.peak_voltage,
            }
        batched = self.plugin_batched
        same = float(np.max(np.abs(batched.knot_rms - self.runs["plugin_rc"].knot_rms)))
        return {
            "controllers": controllers,
            "iterations": self.iterations,
            "setup": {
                "Ts": drive.Ts, "T": sc.T, "N": sc.N, "n": sc.n, "Ttot": sc.Ttot,
                "degree": sc.degree, "motor": drive.motor.name,
                "tuning": vars(drive.tuning),
                "simulated_s_per_run": self.runs["bspline_rc"].simulated_s,
            },
            "extra": {
                "timings_all_repeats": self.timings,
                "plugin_rc_batched": {
                    "controller_s_per_sim_s": batched.controller_s_per_sim_s,
                    "loop_s_per_sim_s": batched.loop_s_per_sim_s,
                    "max_knot_rms_difference_to_per_sample": same,
                },
            },
        }


def run_servo_bench(iterations: int = 100, seed: int = 0,
                    pso_parameters: PSOParameters | None = None,
                    scenario: ServoScenario | None = None, *,
                    plugin_q_half_length: int = 10,
                    plugin_q_cutoff_hz: float | None = None,
                    seam: str = "continuous",
                    repeats: int = 3) -> BenchResult:
    """The comparison of section III-C: all controllers, one process, one scenario.

    Every controller is run ``repeats`` times, interleaved (all controllers once, then
    all again, ...), from scratch and with the same seed. The errors must come out
    identical; the reported times are the minimum over the repeats (the machine is
    shared; the minimum is the run least disturbed), all repeats are kept in
    :attr:`BenchResult.timings`.
    """
    from vision_rc.compare.paper_setup import paper_scenario

    if repeats < 1:
        raise ConfigError(f"repeats must be >= 1, got {repeats}")
    sc = paper_scenario() if scenario is None else scenario
    pso_parameters = PSOParameters() if pso_parameters is None else pso_parameters
    design = design_plugin_rc(sc.drive, 0.5, q_half_length=plugin_q_half_length,
                              cutoff_hz=plugin_q_cutoff_hz)
    traces = tuple(sorted({0, 1, min(10, iterations), iterations}))
    names = (*CONTROLLERS, "plugin_rc_batched")
    runs: dict[str, ControllerRun] = {}
    adapters: dict[str, object] = {}
    timings: dict[str, dict[str, list[float]]] = {
        name: {"controller_s_per_sim_s": [], "loop_s_per_sim_s": []} for name in names}
    for _ in range(repeats):
        fresh: dict[str, ServoController] = {
            "bspline_rc": BSplineRCAdapter(sc, 0.5, seam=seam),
            "bspline_rc_kp1": BSplineRCAdapter(sc, 1.0, seam=seam),
            "plugin_rc": PluginRCAdapter(sc, design),
            "pso_rc": PSOAdapter(sc, np.random.default_rng(seed), pso_parameters),
            "plugin_rc_batched": PluginRCAdapter(sc, design, per_sample=False),
        }
        for name in names:
            run = run_controller(sc, fresh[name], iterations,
                                 traces if name != "plugin_rc_batched" else ())
            timings[name]["controller_s_per_sim_s"].append(run.controller_s_per_sim_s)
            timings[name]["loop_s_per_sim_s"].append(run.loop_s_per_sim_s)
            if name not in runs:
                runs[name] = run
                adapters[name] = fresh[name]
            elif not (np.array_equal(run.knot_rms, runs[name].knot_rms)
                      and np.array_equal(run.path_rms, runs[name].path_rms)):
                raise RuntimeError(f"{name}: a repeated run gave different errors; "
                                   "the bench must be deterministic")
    for name in names:
        best = runs[name]
        best.controller_s = min(timings[name]["controller_s_per_sim_s"]) * best.simulated_s
        best.loop_s = min(timings[name]["loop_s_per_sim_s"]) * best.simulated_s
    batched = runs.pop("plugin_rc_batched")
    cycles = min(iterations + 1, 12)
    stab: dict[str, dict[str, float]] = {}
    for name in ("bspline_rc", "bspline_rc_kp1"):
        adapter = adapters[name]
        assert isinstance(adapter, BSplineRCAdapter)
        try:
            stab[name] = adapter.stability(cycles) if cycles >= 2 else {}
        except ValueError:
            stab[name] = {}
    return BenchResult(sc, iterations, seed, runs, design, batched, pso_parameters, stab, seam,
                       timings)
