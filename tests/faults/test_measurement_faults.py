"""Measurement faults (issue 7), injected where they happen and run through the whole
cell as separate processes (``vision-rc launch``), short: 30 via-points, T = 0.1 s,
frames at the via-points only, through the same code as the demo.

- the marker hidden in 20 % of the frames (the sim moves it out of view) and 2 % wrong
  poses (the tracker's fault-injection knob): the cell still reaches 1.5 mm true RMS,
  and the log shows that no control-point change comes from a refused or injected
  measurement;
- learned control points saved at the end of that run and applied, without adaptation,
  in a second run;
- the camera bumped mid-run (the true camera pose jumps): the rc reports a lasting step
  and then learns on the new level.
"""

from __future__ import annotations

import json
import subprocess
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from vision_rc.config.launch import load_launch_file
from vision_rc.core import BSplineRC, DeviationLimit
from vision_rc.services.tracker import injected_outlier
from vision_rc.wire import messages as m

pytestmark = [pytest.mark.faults, pytest.mark.slow]

ROOT = Path(__file__).resolve().parents[2]
SHORT = ["--n", "30", "--T", "0.1", "--camera-rate", "0", "--quiet"]
HIDDEN, OUTLIERS, SEED = 0.2, 0.02, 1
#: SHORT and --seed as launch-file overrides
SHORT_OVERRIDES = {"scenario.n": 30, "scenario.T": 0.1, "sim.camera_rate_hz": 0.0,
                   "cell.seed": SEED}


def _run(tmp: Path, name: str, port: int, overrides: dict[str, object], *args: str):
    """``vision-rc launch`` on services/cell.toml with ``overrides`` (written to a launch
    file in ``tmp``: the services read it) and the short command line."""
    launch_file = load_launch_file(ROOT / "services" / "cell.toml", overrides).write(
        tmp / f"{name}.toml")
    out = tmp / name
    proc = subprocess.run(
        [sys.executable, "-m", "vision_rc.apps.cli", "launch", str(launch_file), *SHORT, "--seed",
         str(SEED), "--entry", f"tcp/127.0.0.1:{port}", "--out", str(out), *args],
        cwd=ROOT, capture_output=True, text=True, timeout=400)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    # what every service ran with: the file and the command line's overrides
    return out, load_launch_file(launch_file).with_overrides(SHORT_OVERRIDES)


def _messages(mcap: Path, topic: str):
    with open(mcap, "rb") as f:
        for _schema, _channel, message in make_reader(f).iter_messages(topics=["/" + topic]):
            yield message.data


@pytest.fixture(scope="module")
def lossy(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("lossy")
    learned = tmp / "learned.json"
    # a constant gain: the control points must be eq. (20) of the used errors as the
    # tracker sent them (the decreasing gain scales each first; tests/core/test_gain.py)
    out, launch = _run(tmp, "lossy", 17961, {
        "rc.save_learned": learned, "faults.marker_hidden_share": HIDDEN,
        "faults.tracker_outlier_share": OUTLIERS, "rc.gain_schedule": "constant"},
        "--cycles", "5")
    return out, launch, learned


def _tracker_errors(out):
    errors = {}
    for payload in _messages(out / "run.mcap", m.TRACKER_ERROR):
        e = m.PoseError.decode(payload)
        errors[(e.cycle, e.via_index)] = e
    return errors


def _statuses(out):
    return [m.RcStatus.decode(p) for p in _messages(out / "run.mcap", m.RC_STATUS)]


def _report(statuses):
    """What the rc said it did with each (cycle, via), in the order it did it."""
    used, held, ignored, filled, events = [], [], [], [], []
    for st in statuses:
        rep = json.loads(st.message) if st.message else {}
        used += [tuple(k) for k in rep.get("used", [])]
        held += [tuple(k) for k in rep.get("held", [])]
        ignored += [tuple(k) for k in rep.get("ignored", [])]
        filled += [(int(f[0]), int(f[1]), np.array(f[2:])) for f in rep.get("filled", [])]
        events += rep.get("events", [])
    return used, held, ignored, filled, events


def test_frame_loss_and_outliers_still_reach_1p5_mm(lossy):
    out, launch, _ = lossy
    summary = json.loads((out / "summary.json").read_text())
    cycles = summary["cycles"]
    assert len(cycles) == 5
    assert cycles[0]["true"]["knot_pos_rms"] > 0.015  # the error the loop has to remove
    assert cycles[-1]["true"]["knot_pos_rms"] <= 1.5e-3
    n = launch.cell_config.n
    refused = sum(c["rejected"] for c in cycles)
    assert 0.1 * 5 * n <= refused <= 0.3 * 5 * n  # the marker was hidden in ~20 % of frames
    sim_log = (out / "logs" / "sim.log").read_text()
    assert "fault injection: the marker was hidden in" in sim_log


def test_no_update_comes_from_a_refused_or_injected_measurement(lossy):
    out, launch, _ = lossy
    errors = _tracker_errors(out)
    refused = {k for k, e in errors.items() if not e.accepted}
    injected = {k for k, e in errors.items()
                if e.accepted and injected_outlier(SEED, OUTLIERS, *k) is not None}
    assert refused and injected, "the run must have refused frames and injected outliers"
    statuses = _statuses(out)
    used, held, ignored, filled, _ = _report(statuses)
    assert len(used) == len(set(used)) and used
    assert not set(used) & refused
    assert not set(used) & injected
    assert injected <= set(held)  # every wrong pose was caught by the gate, none used
    # every accepted measurement of the run's cycles is accounted for exactly once (the
    # tracker may have measured a few of the next cycle before the rc was stopped)
    accepted = {k for k, e in errors.items() if e.accepted}
    accounted = set(used) | set(held) | set(ignored)
    assert len(accounted) == len(used) + len(held) + len(ignored)
    assert {k for k in accepted if k[0] < 5} <= accounted <= accepted
    # a filled term is never the refused or wrong measurement itself
    for c, v, value in filled:
        assert (c, v) not in set(used)
        if (c, v) in injected:
            assert np.abs(value - errors[(c, v)].error).max() > 1e-3

    # the control points the rc published are exactly what eq. (20) and the deviation
    # bound give from the used errors (their values as the tracker sent them) and the
    # filled terms alone
    cfg = launch.cell_config
    task = launch.task()
    offline = BSplineRC(task.base_vectors, cfg.degree, cfg.kp * np.eye(6), cfg.r,
                        seam="continuous")
    bound = DeviationLimit.workspace(launch.safety.max_deviation_m,
                                     launch.safety.max_deviation_rad)

    def next_point():
        i = offline.next_index
        bounded, hit = bound.clamp(offline.next_control_point()[None],
                                   offline.nominal_control_points[i:i + 1])
        if hit[0]:
            offline.set_control_point(i, bounded[0])

    sched = launch.schedule
    by_knot = defaultdict(list)
    for st in statuses:
        by_knot[st.knot].append(st)
    published = {cp.cycle: cp.values for cp in (
        m.ControlPoints.decode(p) for p in _messages(out / "run.mcap", m.RC_CONTROL_POINTS))}
    compared = 0
    next_point()  # stream 0, handed out at start
    for knot in sorted(by_knot):
        j = knot - sched.first_cyclic_knot
        if j < 1:
            continue
        for st in by_knot[knot]:
            rep = json.loads(st.message) if st.message else {}
            for key in rep.get("used", []):
                offline.observe(key[0], key[1], errors[tuple(key)].error)
            for f in rep.get("filled", []):
                offline.observe(int(f[0]), int(f[1]), np.array(f[2:]))
            # a held-back error a step released; the errors before a step, revised by it
            for f in rep.get("released", []) + rep.get("revised", []):
                offline.revise(int(f[0]), int(f[1]), np.array(f[2:]))
        next_point()
        if j % cfg.n == 0 and j // cfg.n in published:
            np.testing.assert_allclose(offline.control_points, published[j // cfg.n],
                                       atol=1e-9)
            compared += 1
    assert compared >= 4


def test_learned_control_points_apply_without_adaptation(lossy, tmp_path):
    out_lossy, _, learned = lossy
    assert learned.is_file()
    out, _ = _run(tmp_path, "replay", 17962, {"rc.learned": learned, "rc.learning": False},
                  "--cycles", "2")
    cycles = json.loads((out / "summary.json").read_text())["cycles"]
    before = json.loads((out_lossy / "summary.json").read_text())["cycles"]
    # from the first cycle on, as good as the trained run's end; no learning needed
    assert cycles[0]["true"]["knot_pos_rms"] <= 1.5e-3
    assert cycles[0]["true"]["knot_pos_rms"] < before[0]["true"]["knot_pos_rms"] / 10
    used, _, ignored, filled, _ = _report(_statuses(out))
    assert not used and not filled and ignored
    points = [cp.values for cp in (m.ControlPoints.decode(p) for p in
                                   _messages(out / "run.mcap", m.RC_CONTROL_POINTS))]
    for p in points[1:]:
        np.testing.assert_array_equal(p, points[0])
    assert "learning off" in (out / "logs" / "rc.log").read_text()


def test_a_bumped_camera_is_reported_as_a_lasting_step_and_learned_anew(tmp_path):
    probe = load_launch_file(ROOT / "services" / "cell.toml", SHORT_OVERRIDES)
    sched = probe.schedule
    at_s = sched.via_sample(2, 0) * probe.cell_config.Ts - 0.05  # just before cycle 2
    out, _ = _run(tmp_path, "bump", 17963, {
        "faults.camera_bump_at_s": round(at_s, 3), "faults.camera_bump_m": [0.008, 0.0, 0.0],
        "faults.camera_bump_deg": [0.0, 0.0, 0.3]}, "--cycles", "5")
    assert "camera bumped at sample" in (out / "logs" / "sim.log").read_text()
    rc_log = (out / "logs" / "rc.log").read_text()
    assert "lasting step in the via-point errors from (cycle 2, via" in rc_log
    used, held, _, _, events = _report(_statuses(out))
    steps = [e for e in events if e.startswith("lasting step")]
    assert len(steps) == 1  # reported once, on rc/status
    # the step's run was held back (persist - 1 of them), then the new level is used
    assert 1 <= sum(1 for c, _ in held if c == 2) <= 4
    assert sum(1 for c, _ in used if c == 3) >= 28
    # and the held-back errors of the run, the step's own, are released: learned after all
    released = [(int(f[0]), int(f[1])) for st in _statuses(out)
                for f in (json.loads(st.message) if st.message else {}).get("released", [])]
    assert released and set(released) <= {k for k in held if k[0] == 2}
    assert "released by the lasting step they belong to" in rc_log
    # and the r = 4 errors before the step's first jump (the end of cycle 1) revised by it
    revised = [(int(f[0]), int(f[1])) for st in _statuses(out)
               for f in (json.loads(st.message) if st.message else {}).get("revised", [])]
    n = probe.cell_config.n
    assert revised == [(1, n - 4), (1, n - 3), (1, n - 2), (1, n - 1)]
    cycles = json.loads((out / "summary.json").read_text())["cycles"]
    measured = [c["measured"]["knot_pos_rms"] for c in cycles]
    # the step shows in the measurements, then they converge again, to the level the
    # moved camera sees (the truth then carries the bump: nothing in the cell can tell)
    assert measured[2] > 2 * measured[1]
    assert measured[4] < 1.5e-3
