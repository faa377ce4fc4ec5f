"""``vision-rc report RUN.mcap``: a run's ``summary.json`` and ``report.png``.

The summary follows docs/architecture.md §7. Everything comes from the log: the run's
parameters from the MCAP metadata the recorder wrote, the measured via-point errors from
``/tracker/error``, the true ones (and the largest path error of each knot span) from
``/truth/error``, the true marker path from ``/truth/marker_pose`` and the task
via-points from ``/scene``. :class:`Scorer` is the same per-cycle arithmetic ``vision-rc
launch`` prints live.

The figure (matplotlib, Agg): (a) via-point error decay in y and z over the cycles, true
and measured (the paper's Figs. 19/23); (b) the yz path before and after learning
against the desired one (Fig. 25); (c) per cycle, the true error at the knots (RMS and
max) and between them (path max); (d) the true position error along one cycle, before
and after, with the knots marked (Fig. 24).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections import defaultdict
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from vision_rc.apps.cli import describe
from vision_rc.errors import DecodeError
from vision_rc.task.schedule import Schedule
from vision_rc.wire import messages as msg

__all__ = ["RunLog", "Scorer", "main", "preload", "read_run", "summary",
           "write_report"]

FloatArray = NDArray[np.float64]


def _rms(values: Iterable[float]) -> float | None:
    arr = np.asarray(list(values), dtype=float)
    return float(np.sqrt(np.mean(arr**2))) if arr.size else None


def _max(values: Iterable[float]) -> float | None:
    arr = np.asarray(list(values), dtype=float)
    return float(np.max(arr)) if arr.size else None


@dataclass
class Scorer:
    """Per-cycle via-point statistics from tracker and truth errors, keyed by (cycle, via)."""

    n: int
    measured: dict[int, dict[int, msg.PoseError]] = field(
        default_factory=lambda: defaultdict(dict))
    true: dict[int, dict[int, msg.TruthError]] = field(default_factory=lambda: defaultdict(dict))

    def add_measured(self, e: msg.PoseError) -> None:
        if 0 <= e.via_index < self.n:
            self.measured[e.cycle].setdefault(e.via_index, e)

    def add_true(self, e: msg.TruthError) -> None:
        if 0 <= e.via_index < self.n:
            self.true[e.cycle].setdefault(e.via_index, e)

    def complete(self, cycle: int) -> bool:
        """All true errors of the cycle are in, and all measured ones -- or the next cycle
        is scored too, so whatever measurement is still missing is missing for good."""
        if len(self.true.get(cycle, {})) != self.n:
            return False
        return len(self.measured.get(cycle, {})) == self.n or len(
            self.true.get(cycle + 1, {})) == self.n

    def complete_cycles(self) -> list[int]:
        """The complete cycles in order. One the log holds only part of (its truth lost
        while a restarted recorder was starting) is left out, and the ones after it are
        still listed."""
        return [c for c in range(max(self.true, default=-1) + 1) if self.complete(c)]

    def cycle(self, c: int) -> dict[str, Any]:
        meas = self.measured.get(c, {})
        used = [e for e in meas.values() if e.accepted]
        true = self.true.get(c, {})
        pos = [float(np.linalg.norm(e.error[:3])) for e in true.values()]
        return {
            "cycle": c,
            "measured": {
                "knot_pos_rms": _rms(float(np.linalg.norm(e.error[:3])) for e in used),
                "knot_pos_max": _max(float(np.linalg.norm(e.error[:3])) for e in used),
                "knot_rot_max": _max(float(np.linalg.norm(e.error[3:])) for e in used),
            },
            "true": {
                "knot_pos_rms": _rms(pos),
                "knot_pos_max": _max(pos),
                "knot_rot_max": _max(float(np.linalg.norm(e.error[3:])) for e in true.values()),
                "path_pos_max": _max(e.span_pos_max for e in true.values()),
                "path_rot_max": _max(e.span_rot_max for e in true.values()),
            },
            "rejected": sum(1 for e in meas.values() if not e.accepted),
            "missing": self.n - len(meas),
        }


@dataclass
class RunLog:
    """What the report reads from a run log (one MCAP file, or its segments)."""

    meta: dict[str, Any]
    scorer: Scorer
    truth_poses: list[tuple[int, FloatArray]]
    via_task: FloatArray | None
    topics: dict[str, int]
    #: (wall-clock log time, sim stamp) of every truth/error, for the speed figure
    clock: list[tuple[int, int]] = field(default_factory=list)
    #: the files read: the log and the segments that continue it
    segments: list[Path] = field(default_factory=list)

    def speed(self) -> tuple[float, float] | None:
        """(simulated seconds, wall seconds) between the first and last scored via-point."""
        if len(self.clock) < 2:
            return None
        (w0, s0), (w1, s1) = min(self.clock), max(self.clock)
        return (s1 - s0) / 1e9, (w1 - w0) / 1e9


def _meta_value(text: str) -> Any:
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


#: what the report decodes of a run log (the other topics it only counts)
_DECODED = frozenset((msg.TRACKER_ERROR, msg.TRUTH_ERROR, msg.TRUTH_MARKER_POSE, msg.SCENE))


def _topic_counts(reader: Any) -> dict[str, int]:
    """Every channel topic's message count: from the summary's statistics, or by reading
    the messages where a file has none."""
    stats = reader.get_summary()
    if stats is not None and stats.statistics is not None:
        counts: dict[str, int] = defaultdict(int)
        for channel_id, channel in stats.channels.items():
            counts[channel.topic] += stats.statistics.channel_message_counts.get(channel_id, 0)
        return dict(counts)
    found: dict[str, int] = defaultdict(int)
    for _schema, channel, _message in reader.iter_messages():
        found[channel.topic] += 1
    return dict(found)


def read_run(path: str | Path) -> RunLog:
    """Read a run log and the segments that continue it (``run-1.mcap``, ...: a restarted
    recorder's, :func:`vision_rc.apps.logtools.segments`); raises DecodeError for a file
    that is not a finished MCAP, naming it. Only the topics it decodes are read as
    messages (the mcap reader's topic filter: no image is decoded); every topic's count
    comes from the file's statistics."""
    from mcap.exceptions import McapError
    from mcap.reader import make_reader

    from vision_rc.apps.logtools import CHUNK_ERRORS, damage_error, segments

    p = Path(path)
    meta: dict[str, Any] = {}
    truth_poses: list[tuple[int, FloatArray]] = []
    clock: list[tuple[int, int]] = []
    via_task = None
    topics: dict[str, int] = defaultdict(int)
    bad = 0
    parts = segments(p)
    current = p
    scorer: Scorer | None = None
    try:
        for current in parts:
            with open(current, "rb") as f:
                reader = make_reader(f)
                if scorer is None:
                    for record in reader.iter_metadata():
                        if record.name == "vision_rc.run":
                            meta = {k: _meta_value(v) for k, v in record.metadata.items()}
                    if "n" not in meta:
                        raise DecodeError(f"{p}: no vision_rc.run metadata; not a vision_rc "
                                          "run log")
                    scorer = Scorer(int(meta["n"]))
                wanted = []
                for topic, k in _topic_counts(reader).items():
                    topics[topic.lstrip("/")] += k
                    if topic.lstrip("/") in _DECODED:
                        wanted.append(topic)
                for _schema, channel, message in reader.iter_messages(topics=wanted):
                    try:
                        decoded = msg.decode(channel.topic.lstrip("/"), message.data)
                    except DecodeError:
                        bad += 1
                        continue
                    if isinstance(decoded, msg.PoseError):
                        scorer.add_measured(decoded)
                    elif isinstance(decoded, msg.TruthError):
                        scorer.add_true(decoded)
                        clock.append((message.log_time, decoded.stamp_ns))
                    elif isinstance(decoded, msg.PoseStamped):
                        truth_poses.append((decoded.stamp_ns, decoded.T))
                    elif isinstance(decoded, msg.Scene):
                        for ent in decoded.entities:
                            if ent.id == "via/task":
                                via_task = ent.points
    except OSError as exc:
        raise DecodeError(f"{current}: cannot read: {exc.strerror or exc}") from None
    except KeyError as exc:
        raise DecodeError(f"{current}: not a readable MCAP file ({type(exc).__name__}: {exc});"
                          " an unfinished log can be salvaged with `vision-rc log recover`"
                          ) from None
    except (McapError, *CHUNK_ERRORS) as exc:
        raise damage_error(current, exc) from None
    assert scorer is not None  # the first segment always exists or OSError was raised
    meta["undecodable_messages"] = bad
    if via_task is not None and len(via_task) != int(meta["n"]):
        raise DecodeError(f"{p}: the run metadata says n = {meta['n']} via-points but the "
                          f"scene's via/task holds {len(via_task)}; the log is inconsistent "
                          "(metadata from another run?)")
    truth_poses.sort(key=lambda item: item[0])
    return RunLog(meta, scorer, truth_poses, via_task, dict(topics), clock, parts)


def summary(run: RunLog, max_cycles: int | None = None) -> dict[str, Any]:
    """The docs/architecture.md §7 summary of the complete cycles (at most ``max_cycles``)."""
    keys = ("scenario", "space", "degree", "n", "T", "Ts", "kp", "seed")
    out: dict[str, Any] = {k: run.meta.get(k) for k in keys}
    for key in ("path", "via_window_ms"):  # only when set: else the summary is unchanged
        if key in run.meta:  # a path file; fused via-point windows
            out[key] = run.meta[key]
    cycles = run.scorer.complete_cycles()
    if max_cycles is not None:
        cycles = cycles[:max_cycles]
    out["cycles"] = [run.scorer.cycle(c) for c in cycles]
    return out


def _schedule(meta: dict[str, Any]) -> Schedule:
    """The run's clock, from the ``/meta`` the rc wrote."""
    N = round(float(meta["T"]) / float(meta["Ts"]))
    return Schedule(int(meta["n"]), N, int(meta["degree"]), int(meta["lead_in_knots"]),
                    round(float(meta["Ts"]) * 1e9), int(meta.get("warm_up_knots", 0)))


def preload() -> None:
    """Import what :func:`read_run` and :func:`write_report` need (mcap, matplotlib with
    the Agg backend, pyplot): launch runs this on a thread while the services stop."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot
    import mcap.reader  # noqa: F401

    import vision_rc.core.bspline  # noqa: F401


def write_report(run: RunLog, png: Path, max_cycles: int | None = None) -> None:
    """The four-panel figure (see the module docstring)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    meta = run.meta
    n = int(meta["n"])
    cycles = run.scorer.complete_cycles()
    if max_cycles is not None:
        cycles = cycles[:max_cycles]
    fig, axes = plt.subplots(2, 2, figsize=(13, 9))
    ax_decay, ax_path, ax_cycle, ax_along = axes.ravel()
    _plot_decay(ax_decay, run, cycles, n)
    sched = _schedule(meta) if cycles else None
    path, per_cycle = _plot_path(ax_path, run, cycles, sched)
    _plot_cycles(ax_cycle, run, cycles)
    _plot_along(ax_along, run, cycles, sched, path, per_cycle, n)
    name = meta.get("scenario") if "path" not in meta else \
        f"{meta.get('scenario')} on {meta['path']}"
    title = (f"{name} - n = {n}, T = {meta.get('T')} s, degree "
             f"{meta.get('degree')}, kp = {meta.get('kp')}, seed {meta.get('seed')}")
    fig.suptitle(title)
    fig.tight_layout()
    # the layout is final: without this, tight_layout leaves a placeholder layout engine
    # and savefig lays every text out once more before it draws (a quarter of the
    # figure's CPU; the same pixels)
    fig.set_layout_engine(None)
    png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(png, dpi=110)
    plt.close(fig)


def _plot_decay(ax_decay: Any, run: RunLog, cycles: list[int], n: int) -> None:
    # (a) error decay at the via-points, y and z, true and measured
    for c in cycles:
        x = c + np.arange(n) / n
        true = run.scorer.true[c]
        meas = run.scorer.measured[c]
        ty = np.array([true[i].error[1] for i in range(n)]) * 1e3
        tz = np.array([true[i].error[2] for i in range(n)]) * 1e3
        used = [meas[i] if i in meas and meas[i].accepted else None for i in range(n)]
        my = np.array([e.error[1] if e is not None else np.nan for e in used]) * 1e3
        mz = np.array([e.error[2] if e is not None else np.nan for e in used]) * 1e3
        first = c == cycles[0]
        ax_decay.plot(x, ty, "C0-", lw=1, label="true y (task)" if first else None)
        ax_decay.plot(x, tz, "C1-", lw=1, label="true z (task)" if first else None)
        ax_decay.plot(x, my, "C0.", ms=2, label="measured y (base)" if first else None)
        ax_decay.plot(x, mz, "C1.", ms=2, label="measured z (base)" if first else None)
    ax_decay.set(xlabel="cycle", ylabel="via-point error (mm)",
                 title="(a) error at the via-points over the cycles")
    ax_decay.axhline(0, color="k", lw=0.5)
    ax_decay.legend(fontsize=8)


def _plot_path(ax_path: Any, run: RunLog, cycles: list[int], sched: Schedule | None
               ) -> tuple[FloatArray | None, dict[int, list[tuple[int, FloatArray]]]]:
    """Panel (b); returns the desired path (one period) and the true marker positions of
    each cycle by path phase, which panel (d) reuses."""
    from vision_rc.core.bspline import periodic_control_points, sample_periodic

    # (b) yz path before / after
    path = None
    if run.via_task is not None and sched is not None:
        degree, N = sched.degree, sched.N
        path = sample_periodic(periodic_control_points(run.via_task, degree), degree, N)
        loop = np.vstack([path, path[:1]])
        ax_path.plot(loop[:, 1] * 1e3, loop[:, 2] * 1e3, "k--", lw=1, label="desired")
        ax_path.plot(run.via_task[:, 1] * 1e3, run.via_task[:, 2] * 1e3, "k.", ms=3)
    per_cycle: dict[int, list[tuple[int, FloatArray]]] = defaultdict(list)
    if sched is not None:
        for stamp, T in run.truth_poses:
            at = sched.cycle_at(stamp // sched.Ts_ns)
            if at is not None:
                per_cycle[at[0]].append((at[1], T))
    for c, style in ((cycles[0], "C3-"), (cycles[-1], "C2-")) if cycles else ():
        pts = np.array([T[:3, 3] for _, T in per_cycle.get(c, [])])
        if len(pts):
            ax_path.plot(pts[:, 1] * 1e3, pts[:, 2] * 1e3, style, lw=1,
                         label=f"true, cycle {c}" + (" (before)" if c == 0 else ""))
    ax_path.set(xlabel="y task (mm)", ylabel="z task (mm)", title="(b) yz path before / after",
                aspect="equal")
    ax_path.legend(fontsize=8)
    return path, per_cycle


def _plot_cycles(ax_cycle: Any, run: RunLog, cycles: list[int]) -> None:
    # (c) per cycle: at the knots and between them
    if cycles:
        rows = [run.scorer.cycle(c) for c in cycles]
        xs = np.array(cycles)
        for key_, label, style in (("knot_pos_rms", "true knot RMS", "o-"),
                                   ("knot_pos_max", "true knot max", "s-"),
                                   ("path_pos_max", "true path max (between knots)", "^-")):
            ax_cycle.semilogy(xs, [r["true"][key_] * 1e3 for r in rows], style, label=label)
        meas_rms = [r["measured"]["knot_pos_rms"] for r in rows]
        ax_cycle.semilogy(xs, [v * 1e3 if v is not None else np.nan for v in meas_rms], "x--",
                          label="measured knot RMS")
        ax_cycle.set_xticks(xs)
    ax_cycle.set(xlabel="cycle", ylabel="position error (mm)",
                 title="(c) error at the knots and between them")
    ax_cycle.grid(True, which="both", alpha=0.3)
    ax_cycle.legend(fontsize=8)


def _plot_along(ax_along: Any, run: RunLog, cycles: list[int], sched: Schedule | None,
                path: FloatArray | None, per_cycle: dict[int, list[tuple[int, FloatArray]]],
                n: int) -> None:
    # (d) along one cycle, before and after
    if path is not None and cycles and sched is not None:
        for c, style in ((cycles[0], "C3-"), (cycles[-1], "C2-")):
            samples = per_cycle.get(c, [])
            if not samples:
                continue
            idx = np.array([i for i, _ in samples])
            err = np.array([np.linalg.norm(path[i] - T[:3, 3]) for i, T in samples]) * 1e3
            ax_along.plot(idx / sched.N, err, style, lw=1, label=f"cycle {c}")
        for c, style in ((cycles[0], "C3o"), (cycles[-1], "C2o")):
            knots = np.array([np.linalg.norm(run.scorer.true[c][i].error[:3]) for i in range(n)])
            ax_along.plot(np.arange(n), knots * 1e3, style, ms=3)
    ax_along.set(xlabel="knot (via-point index)", ylabel="true position error (mm)",
                 title="(d) along one cycle: knots (dots) and between")
    ax_along.legend(fontsize=8)


def _fmt(value: float | None, scale: float, digits: int = 3) -> str:
    return "-" if value is None or (isinstance(value, float) and math.isnan(value)) else \
        f"{value * scale:.{digits}f}"


def table(summary_: dict[str, Any]) -> str:
    head = (f"{'cycle':>5} {'meas rms mm':>11} {'meas max mm':>11} {'true rms mm':>11} "
            f"{'true max mm':>11} {'true rot deg':>12} {'path max mm':>11} {'rej':>4} "
            f"{'miss':>4}")
    lines = [head]
    for c in summary_["cycles"]:
        lines.append(row(c))
    return "\n".join(lines)


def row(c: dict[str, Any]) -> str:
    m, t = c["measured"], c["true"]
    return (f"{c['cycle']:>5} {_fmt(m['knot_pos_rms'], 1e3):>11} {_fmt(m['knot_pos_max'], 1e3):>11}"
            f" {_fmt(t['knot_pos_rms'], 1e3):>11} {_fmt(t['knot_pos_max'], 1e3):>11}"
            f" {_fmt(t['knot_rot_max'], 180 / math.pi):>12} {_fmt(t['path_pos_max'], 1e3):>11}"
            f" {c['rejected']:>4} {c['missing']:>4}")


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="vision-rc report", description=describe(__doc__))
    parser.add_argument("mcap", type=Path, help="run log (runs/<name>/run.mcap; the segments "
                        "run-1.mcap, ... of a restarted recorder are read with it)")
    parser.add_argument("--out", type=Path, help="output folder (default: beside the log)")
    parser.add_argument("--summary", type=Path, help="summary.json path (default OUT/summary.json)")
    parser.add_argument("--cycles", type=int, help="only the first K complete cycles")
    parser.add_argument("--no-plot", action="store_true", help="summary.json only")
    parser.add_argument("--json", action="store_true",
                        help="also print the summary to stdout as one JSON object (the table "
                             "goes to stderr)")
    args = parser.parse_args(list(argv) if argv is not None else None)
    shown = sys.stderr if args.json else sys.stdout
    try:
        run = read_run(args.mcap)
    except DecodeError as exc:
        print(f"vision-rc report: {exc}", file=sys.stderr)
        return 2
    out = args.out or args.mcap.parent
    out.mkdir(parents=True, exist_ok=True)
    result = summary(run, args.cycles)
    path = args.summary or out / "summary.json"
    path.write_text(json.dumps(result, indent=1) + "\n")
    if not args.no_plot:
        write_report(run, out / "report.png", args.cycles)
    print(table(result), file=shown)
    if len(run.segments) > 1:
        print(f"read {len(run.segments)} segments: "
              f"{', '.join(seg.name for seg in run.segments)}", file=shown)
    speed = run.speed()
    if speed is not None:
        print(f"{speed[0]:.1f} s of cell time in {speed[1]:.1f} s of wall time: "
              f"{speed[0] / speed[1]:.2f}x real time", file=shown)
    print(f"wrote {path}" + ("" if args.no_plot else f" and {out / 'report.png'}"), file=shown)
    if args.json:
        print(json.dumps(result), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
