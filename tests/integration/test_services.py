"""Single services as processes: SIGINT, a recorder killed mid-run, replay through play."""

from __future__ import annotations

import signal
import time

import numpy as np
import pytest
from procs import DATA, ROOT, free_port, vision_rc

from vision_rc.apps.logtools import recover
from vision_rc.apps.report import read_run
from vision_rc.wire import messages as m
from vision_rc.wire.transport import TransportConfig, ZenohTransport

pytestmark = pytest.mark.integration


def _wait_alive(transport, service, proc, timeout=120.0):
    missing = transport.watch_alive().wait_for({service}, timeout)
    assert not missing, proc.communicate(timeout=5)[0] if proc.poll() is not None else missing


def test_service_exits_0_on_sigint(processes):
    port = free_port()
    with ZenohTransport(TransportConfig(entry=f"tcp/127.0.0.1:{port}")) as transport:
        proc = vision_rc("service", "sim", "--entry", f"tcp/127.0.0.1:{port}", "--insecure")
        processes.append(proc)
        _wait_alive(transport, "sim", proc)
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=60)
    assert proc.returncode == 0, out
    assert b"sim stopped (exit 0)" in out


def test_bad_configuration_exits_2_naming_the_field(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text((DATA / "record.toml").read_text().replace("T = 0.1", "T = 0.00015").replace(
        'config = "../../calib/cell.toml"', f'config = "{ROOT / "calib" / "cell.toml"}"'))
    proc = vision_rc("service", "rc", "--launch-file", str(bad))
    out, _ = proc.communicate(timeout=60)
    assert proc.returncode == 2
    assert b"integer multiple" in out


def test_recorder_killed_loses_at_most_a_flush_and_recovers(tmp_path, processes):
    port = free_port()
    mcap = tmp_path / "run.mcap"
    entry = f"tcp/127.0.0.1:{port}"
    with ZenohTransport(TransportConfig(entry=entry)) as transport:
        proc = vision_rc("service", "recorder", "--entry", entry, "--out", str(mcap),
                         "--flush-s", "0.5")
        processes.append(proc)
        _wait_alive(transport, "recorder", proc)
        pub = transport.publisher(m.RC_STATUS)
        assert pub.wait_matched(30)
        for i in range(50):
            pub.put(m.RcStatus(i, 0, i, 1.0, 3, "lockstep").encode())
        # the recorder flushes at least every 0.5 s: the 50 messages reach the disk
        deadline = time.monotonic() + 10
        salvaged = 0
        while time.monotonic() < deadline:
            salvaged = recover(mcap, tmp_path / "probe.mcap").messages
            if salvaged == 50:
                break
            time.sleep(0.2)
        proc.send_signal(signal.SIGKILL)
        proc.wait(30)
    assert salvaged == 50
    with pytest.raises(Exception, match="log recover"):
        read_run(mcap)  # unfinished: a clear error that names the tool
    stats = recover(mcap, tmp_path / "recovered.mcap")
    assert stats.messages == 50 and not stats.complete
    from mcap.reader import make_reader

    with open(tmp_path / "recovered.mcap", "rb") as f:
        got = [m.RcStatus.decode(msg.data).knot for _, _, msg in make_reader(f).iter_messages()]
    assert got == list(range(50))


def test_replay_through_play_into_the_tracker(processes):
    """The recorded frames, republished by `vision-rc play`, measured by a tracker process."""
    import json

    from procs import AGREE_POS_M, AGREE_ROT_RAD, POS_TOL_M, ROT_TOL_RAD

    port = free_port()
    entry = f"tcp/127.0.0.1:{port}"
    expected = json.loads((DATA / "cell_n12.expected.json").read_text())
    n = expected["n"]
    errors: dict[int, m.PoseError] = {}
    with ZenohTransport(TransportConfig(entry=entry)) as transport:
        sub = transport.subscribe(m.TRACKER_ERROR)
        tracker = vision_rc("service", "tracker", "--launch-file", str(DATA / "record.toml"),
                            "--entry", entry, "--alone")
        processes.append(tracker)
        _wait_alive(transport, "tracker", tracker)
        play = vision_rc("play", str(DATA / "cell_n12.mcap"), "--topics", "camera/rgb",
                         "camera/depth", "--rate", "0", "--entry", entry, "--wait-for",
                         "tracker")
        processes.append(play)
        play_out, _ = play.communicate(timeout=120)
        assert play.returncode == 0, play_out
        assert f"published {2 * n} messages".encode() in play_out
        deadline = time.monotonic() + 60
        while len(errors) < n and time.monotonic() < deadline:
            payload = sub.recv(timeout=1.0)
            if payload is not None:
                e = m.PoseError.decode(payload)
                errors[e.via_index] = e
        tracker.send_signal(signal.SIGINT)
        out, _ = tracker.communicate(timeout=60)
    assert tracker.returncode == 0, out
    assert sorted(errors) == list(range(n))
    for row in expected["vias"]:
        e = errors[row["via_index"]]
        assert e.accepted and e.cycle == 0
        np.testing.assert_allclose(e.error[:3], row["tracker_error"][:3], atol=AGREE_POS_M)
        np.testing.assert_allclose(e.error[3:], row["tracker_error"][3:], atol=AGREE_ROT_RAD)
        true = np.array(row["true_error"])
        assert np.linalg.norm(e.error[:3]) == pytest.approx(np.linalg.norm(true[:3]),
                                                            abs=POS_TOL_M)
        assert abs(np.linalg.norm(e.error[3:]) - np.linalg.norm(true[3:])) < ROT_TOL_RAD
