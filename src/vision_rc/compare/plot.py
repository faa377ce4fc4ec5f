"""The figure of ``vision-rc bench servo``: the paper's Figs. 13 and 14 side by side."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from vision_rc.compare.comparison import BenchResult

__all__ = ["plot_bench"]

_LABELS = {
    "bspline_rc": "B-spline RC, Kp = 0.5",
    "bspline_rc_kp1": "B-spline RC, Kp = 1",
    "plugin_rc": "plug-in RC",
    "pso_rc": "PSO spline compensator",
}


def plot_bench(result: BenchResult, path: str | Path) -> Path:
    """Top row like Fig. 13 (error over one cycle), bottom row like Fig. 14 (decay)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker

    sc = result.scenario
    K = result.iterations
    t = np.arange(sc.period_samples) * sc.Ts
    t_via = np.arange(sc.n) * sc.T
    fig, axes = plt.subplots(2, 4, figsize=(17, 8), constrained_layout=True)
    top = axes[0]
    base = result.runs["plugin_rc"].error_traces[0]
    ax = top[0]
    ax.plot(t, sc.path, color="k", lw=1.0, label="reference q_r(t)")
    ax.plot(t_via, sc.via_points, "o", ms=2.5, color="k")
    ax.set_ylabel("position [rad]")
    ax2 = ax.twinx()
    ax2.plot(t, base * 1e3, color="tab:red", lw=0.9, label="error, no RC")
    ax2.set_ylabel("tracking error [mrad]", color="tab:red")
    ax.set_title("(a) reference and error without RC (iteration 0)")
    panels = [
        ("bspline_rc", min(10, K), "(b) B-spline RC"),
        ("plugin_rc", min(10, K), "(c) plug-in RC"),
        ("pso_rc", K, "(d) PSO spline compensator"),
    ]
    for ax, (name, it, title) in zip(top[1:], panels, strict=True):
        trace = result.runs[name].error_traces[it]
        ax.plot(t, trace * 1e3, color="tab:blue", lw=0.9)
        knots = trace[:: sc.N] * 1e3
        ax.plot(t_via, knots, "o", ms=2.5, color="tab:orange", label="at the knots")
        ax.set_title(f"{title}, iteration {it}")
        ax.set_ylabel("tracking error [mrad]")
        ax.legend(loc="upper right", fontsize=8)
    for ax in top:
        ax.set_xlabel("time in cycle [s]")
    iteration = np.arange(K + 1)
    decay = [("bspline_rc", "bspline_rc_kp1"), ("plugin_rc",), ("pso_rc",)]
    titles = ["(a) B-spline RC", "(b) plug-in RC", "(c) PSO compensator"]
    for ax, names, title in zip(axes[1][:3], decay, titles, strict=True):
        for name in names:
            run = result.runs[name]
            ax.semilogy(iteration, run.knot_rms, "-", lw=1.2, label=f"{_LABELS[name]}: at knots")
            ax.semilogy(iteration, run.path_rms, "--", lw=1.2, label=f"{_LABELS[name]}: whole path")
        ax.set_title(f"{title}: RMS error per cycle")
        ax.set_xlabel("iteration")
        ax.set_ylabel("RMS error [rad]")
        ax.legend(fontsize=7)
        ax.grid(True, which="both", alpha=0.3)
    ax = axes[1][3]
    order = list(_LABELS)
    ctrl = [result.runs[k].controller_s_per_sim_s * 1e3 for k in order]
    loop = [result.runs[k].loop_s_per_sim_s * 1e3 for k in order]
    y = np.arange(len(order))
    ax.barh(y + 0.2, ctrl, height=0.4, label="controller alone")
    ax.barh(y - 0.2, loop, height=0.4, label="whole loop")
    ax.set_yticks(y, [_LABELS[k] for k in order], fontsize=8)
    ax.set_xscale("log")
    ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
    ax.set_xlabel("compute time per simulated second [ms/s]")
    ax.set_title("compute (same process, same run)")
    ax.legend(fontsize=8)
    fig.suptitle(f"Servo drive ({sc.drive.motor.name}), Ts = {sc.Ts * 1e3:g} ms, "
                 f"T = {sc.T * 1e3:g} ms, n = {sc.n}, Ttot = {sc.Ttot:g} s")
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
