"""The whole cell as separate processes: launch, liveliness, SIGINT, exit codes, MCAP.

A short cell (12 via-points, T = 0.1 s, frames at the via-points only) runs through the
same code as the demo.
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
from pathlib import Path

import pytest
from procs import DATA, ROOT, Output, Progress, free_port, run_watched, vision_rc, wait_exit

from vision_rc.apps.report import read_run
from vision_rc.config.launch import load_launch_file
from vision_rc.wire import messages as m

pytestmark = [pytest.mark.integration, pytest.mark.slow, pytest.mark.timeout(3600)]

SHORT = ["--n", "12", "--T", "0.1", "--camera-rate", "0", "--seed", "3"]


def _launch(tmp_path, port, *extra, name="run"):
    out = tmp_path / name
    proc = run_watched(["launch", str(ROOT / "services" / "cell.toml"), *SHORT, "--entry",
                        f"tcp/127.0.0.1:{port}", "--out", str(out), *extra], out)
    return proc, out


def test_cell_learns_over_two_cycles_and_logs_every_topic(tmp_path):
    proc, out = _launch(tmp_path, free_port(), "--cycles", "2", "--summary",
                        str(tmp_path / "copy.json"))
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "exit codes {'recorder': 0, 'sim': 0, 'tracker': 0, 'rc': 0}" in proc.stdout
    summary = json.loads((out / "summary.json").read_text())
    assert summary == json.loads((tmp_path / "copy.json").read_text())
    assert [c["cycle"] for c in summary["cycles"]] == [0, 1]
    before, after = (c["true"]["knot_pos_rms"] for c in summary["cycles"])
    assert before > 0.01  # the calibration error the loop has to remove
    assert after < before / 3
    assert summary["cycles"][1]["measured"]["knot_pos_rms"] < before / 3
    run = read_run(out / "run.mcap")  # a finished file: summary and indexes read back
    assert {name for name, count in run.topics.items() if count > 0} == set(m.TOPICS)
    # self-describing: every message decodes from the schema stored in the file alone,
    # which is what Foxglove does (no vision_rc code involved)
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    with open(out / "run.mcap", "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary_ = reader.get_summary()
        assert summary_ is not None and summary_.statistics.message_count > 0
        decoded = 0
        for schema, _channel, _message, proto in reader.iter_decoded_messages():
            assert proto.DESCRIPTOR.full_name == schema.name
            decoded += 1
        assert decoded == summary_.statistics.message_count
    # chunk and data-section CRCs are written (the Python writer's default leaves the data
    # CRC at 0) and check out
    from mcap.records import Chunk, DataEnd
    from mcap.stream_reader import StreamReader

    with open(out / "run.mcap", "rb") as f:
        records = list(StreamReader(f, emit_chunks=True, validate_crcs=True).records)
    assert [r.data_section_crc != 0 for r in records if isinstance(r, DataEnd)] == [True]
    chunks = [r for r in records if isinstance(r, Chunk)]
    assert chunks and all(c.uncompressed_crc != 0 and c.compression == "zstd" for c in chunks)
    # one schema record per schema, however many channels carry it (the summary's)
    schemas = [(s.name, s.encoding, s.data) for s in summary_.schemas.values()]
    assert len(schemas) == len(set(schemas)) == len({t.schema_name for t in m.TOPICS.values()})
    assert len(summary_.channels) == len(m.TOPICS)
    assert (out / "report.png").stat().st_size > 10_000
    for name in ("sim", "tracker", "rc", "recorder"):
        log = (out / "logs" / f"{name}.log").read_text()
        assert f"{name} stopped (exit 0)" in log


def test_same_seed_same_summary(tmp_path):
    port = free_port()
    first, out1 = _launch(tmp_path, port, "--cycles", "2", "--quiet", name="a")
    second, out2 = _launch(tmp_path, port, "--cycles", "2", "--quiet", name="b")
    assert first.returncode == 0 and second.returncode == 0, first.stderr + second.stderr
    assert (out1 / "summary.json").read_text() == (out2 / "summary.json").read_text()


def test_a_via_point_window_fuses_the_sims_30_hz_frames_around_each_instant(tmp_path):
    """``--via-window 33`` on 100 ms knots: the sim renders the frames 33 ms either side of
    each via-point instant too (a 30 Hz camera's), the tracker fuses the three into each
    via-point's one error, and the cell learns as it does from one frame."""
    proc, out = _launch(tmp_path, free_port(), "--cycles", "2", "--quiet", "--via-window", "33")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["via_window_ms"] == 33.0
    before, after = (c["true"]["knot_pos_rms"] for c in summary["cycles"])
    assert before > 0.01 and after < before / 3
    tracker_log = (out / "logs" / "tracker.log").read_text()
    fused = re.search(r"via-point windows of \+-33\.0 ms: (\d+) windows fused from (\d+) "
                      r"accepted frames", tracker_log)
    assert fused is not None, tracker_log[-2000:]
    windows, frames = int(fused[1]), int(fused[2])
    assert windows >= 24 and frames == 3 * windows  # 2 cycles of 12; none refused
    run = read_run(out / "run.mcap")
    # one error per window, not per frame (the last may be cut off by the stop)
    assert windows - 1 <= run.topics[m.TRACKER_ERROR] <= windows


def test_sigint_stops_the_set_in_order_and_exits_0(tmp_path, processes):
    out = tmp_path / "run"
    proc = vision_rc("launch", str(ROOT / "services" / "cell.toml"), *SHORT, "--cycles", "100",
                     "--entry", f"tcp/127.0.0.1:{free_port()}", "--out", str(out), text=True,
                     stderr=subprocess.DEVNULL)
    processes.append(proc)
    lines = []
    for line in proc.stdout:  # the table row of cycle 0 says the cell is running
        lines.append(line)
        if line.split()[:1] == ["0"]:
            break
    proc.send_signal(signal.SIGINT)
    output = Output(proc.stdout)
    wait_exit(proc, Progress(out, extra=output.count), what=output.text)
    rest = output.join()
    assert proc.returncode == 0, "".join(lines) + rest
    assert "stopped (SIGINT)" in rest
    summary = json.loads((out / "summary.json").read_text())
    assert summary["cycles"][0]["cycle"] == 0
    stamps = {}
    for name in ("rc", "tracker", "sim", "recorder"):
        log = (out / "logs" / f"{name}.log").read_text().splitlines()
        stopping = [ln for ln in log if "received SIGINT" in ln]
        assert stopping, name
        stamps[name] = stopping[0].split(f" {name} ")[0]
    # launch stops rc, tracker, sim and the recorder last (log time stamps, same clock)
    assert stamps["rc"] <= stamps["tracker"] <= stamps["sim"] <= stamps["recorder"]


def test_a_dead_required_service_stops_the_rest_and_is_named(tmp_path):
    launch_file = load_launch_file(DATA / "record.toml", {"service": [
        {"name": "recorder"}, {"name": "sim"}, {"name": "tracker", "args": ["--no-such-option"]},
        {"name": "rc"}]}).write(tmp_path / "broken.toml")
    proc = run_watched(["launch", str(launch_file), "--entry", f"tcp/127.0.0.1:{free_port()}",
                        "--out", str(tmp_path / "run"), "--quiet"], tmp_path / "run")
    assert proc.returncode == 1
    # restartable by default: restarted 3 times, then the set stops with the reason
    assert "tracker exited with 2; restarting it (3/3)" in proc.stderr
    assert ("required service 'tracker' exited with code 2 (crashed 4 times within 60 s"
            in proc.stderr)
    assert "--no-such-option" in proc.stderr  # its last log lines


def test_realtime_mode_keeps_pace_and_learns(tmp_path):
    proc, out = _launch(tmp_path, free_port(), "--cycles", "2", "--mode", "realtime")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    summary = json.loads((out / "summary.json").read_text())
    before, after = (c["true"]["knot_pos_rms"] for c in summary["cycles"])
    assert after < before / 2  # errors arrive late in realtime: slower, but learning
    sim_log = (out / "logs" / "sim.log").read_text()
    # underruns only once the rc has been stopped (the robot then holds its position)
    rc_stop = (out / "logs" / "rc.log").read_text().split("received SIGINT")[0].splitlines()[-1]
    first_underrun = [ln for ln in sim_log.splitlines() if "underrun at sample" in ln]
    assert not first_underrun or first_underrun[0][:23] >= rc_stop[:23]


def _children(pid):
    """Process ids of the direct children of ``pid`` (from /proc)."""
    out = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        text = (task / "children").read_text().split()
        out += [int(t) for t in text]
    return out


@pytest.mark.faults
def test_tracker_killed_mid_run_is_restarted_by_default_and_learning_resumes(tmp_path,
                                                                             processes):
    """No ``restartable`` in the launch file: the tracker is restarted all the same; the
    via-points it missed are missing (in rc/status and the summary), never learned from,
    and the run converges as an undisturbed one does (true RMS <= 1 mm, issue 5)."""
    launch_file = load_launch_file(DATA / "record.toml", {"service": [
        {"name": "recorder"}, {"name": "sim"}, {"name": "tracker"},
        {"name": "rc"}]}).write(tmp_path / "restart.toml")
    out = tmp_path / "run"
    proc = vision_rc("launch", str(launch_file), "--cycles", "8", "--entry",
                     f"tcp/127.0.0.1:{free_port()}", "--out", str(out), text=True)
    processes.append(proc)
    lines = []
    for line in proc.stdout:
        lines.append(line)
        if line.split()[:1] == ["0"]:  # cycle 0 is done: the cell is running
            break
    trackers = [pid for pid in _children(proc.pid)
                if b"service\0tracker" in Path(f"/proc/{pid}/cmdline").read_bytes()]
    assert len(trackers) == 1
    os.kill(trackers[0], signal.SIGKILL)
    output = Output(proc.stdout)
    wait_exit(proc, Progress(out, extra=output.count), what=output.text)
    text = "".join(lines) + output.join()
    assert proc.returncode == 0, text
    assert "tracker exited with -9; restarting it (1/3)" in text
    rc_log = (out / "logs" / "rc.log").read_text()
    assert "tracker lost: learning frozen" in rc_log
    assert "tracker back: learning resumes" in rc_log
    summary = json.loads((out / "summary.json").read_text())
    cycles = summary["cycles"]
    assert len(cycles) == 8
    assert sum(c["missing"] for c in cycles) > 0  # frames nobody measured are left out
    assert cycles[-1]["missing"] == 0
    assert cycles[-1]["true"]["knot_pos_rms"] <= 1e-3, [c["true"] for c in cycles]
    # the rc counted them missing too, and learned from none of them
    from mcap.reader import make_reader

    statuses = []
    with open(out / "run.mcap", "rb") as f:
        for _s, channel, message in make_reader(f).iter_messages():
            if channel.topic.lstrip("/") == m.RC_STATUS:
                statuses.append(m.decode(m.RC_STATUS, message.data))
    assert max(s.missing for s in statuses) > 0
    used = {tuple(k) for s in statuses for k in json.loads(s.message).get("used", [])}
    measured = read_run(out / "run.mcap").scorer.measured
    missing = {(c["cycle"], v) for c in cycles for v in range(12)
               if v not in measured.get(c["cycle"], {})}
    assert missing and not missing & used
