"""The tracker on another host: its own network namespace, joined through the documented
multi-host configuration only, and the link between the hosts cut mid-run (issue 7).

Two network namespaces made by the test stand for the two hosts of docs/multi-host.md:
the cell host (launch, recorder, sim, rc) and the tracker host, joined by a veth pair
with one address each in a private /30 (10.200.<k>.0/30) that exists only inside these
namespaces. Nothing is added to the machine's own network namespace and no packet can
leave the two namespaces (each has only its loopback and its end of the veth; there is
no route anywhere else). The processes use ``services/zenoh/multihost-peer.json5`` with
its two example addresses replaced by the namespaces' -- nothing else is changed -- and
launch is told that the tracker is remote (``--remote tracker``).

1. The same short cell on one host (loopback defaults) is the baseline: lockstep is
   deterministic, so every cycle completed before the cut must equal the baseline's.
2. The veth end in the tracker's namespace is set down mid-run: the rc and launch
   notice the tracker is gone (lease 1 s), learning freezes, and both see it back once
   the link is up again and zenoh has reconnected. Unlike a stopped tracker on one host,
   the sim pauses while the link is down: a reliable put of a camera image towards the
   unreachable peer blocks, and zenoh loses some of the rc's setpoint chunks to the
   sim on the cell host; the sim's heartbeat ("waiting for setpoints") makes the rc
   resend them. The test measures the pause and holds it to the time the tracker is
   gone or zenoh's close of the blocked link (``wait_before_close``, 1 s in the peer file,
   5 s by default), whichever is longer, plus 1.5 s.

Needs root (``ip netns add``); skips with the reason when it is refused.
"""

from __future__ import annotations

import contextlib
import itertools
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest
from test_process_faults import (
    DETECT_S,
    ROOT,
    LaunchRun,
    messages,
    report_latency,
    short_launch_file,
    wait_for_log,
)

from vision_rc.wire import messages as m

pytestmark = [pytest.mark.faults, pytest.mark.long]  # a two-host cell, twice: a long run

def _wait_before_close_s(path: Path) -> float:
    """transport/link/tx/queue/congestion_control/block/wait_before_close of a zenoh file
    (s): a reliable put blocked this long towards a peer closes that peer's link (zenoh's
    default is 5 s; the peer file sets 1 s)."""
    import zenoh

    key = "transport/link/tx/queue/congestion_control/block/wait_before_close"
    return float(json.loads(zenoh.Config.from_file(str(path)).get_json(key))) / 1e6

#: the addresses docs/multi-host.md and the peer file use for the two hosts
DOC_CELL_HOST, DOC_TRACKER_HOST = "10.77.0.1", "10.77.0.2"


def _ip(*args: str, check: bool = True) -> subprocess.CompletedProcess[str]:
    return subprocess.run(["ip", *args], capture_output=True, text=True, timeout=30,
                          check=check)


@dataclass(frozen=True)
class Hosts:
    cell_ns: str
    tracker_ns: str
    tracker_dev: str
    cell_addr: str
    tracker_addr: str

    def run_in(self, ns: str) -> list[str]:
        return ["ip", "netns", "exec", ns]


@pytest.fixture(scope="module")
def hosts() -> Iterator[Hosts]:
    if shutil.which("ip") is None:
        pytest.skip("the `ip` tool (iproute2) is not installed: cannot make network namespaces")
    k = os.getpid() % 250 + 1
    tag = f"{os.getpid() % 100000}"
    h = Hosts(f"vrc-cell-{tag}", f"vrc-trk-{tag}", f"vrct{tag}", f"10.200.{k}.1",
              f"10.200.{k}.2")
    made: list[str] = []
    try:
        for ns in (h.cell_ns, h.tracker_ns):
            proc = _ip("netns", "add", ns, check=False)
            if proc.returncode != 0:
                pytest.skip(f"`ip netns add` refused ({proc.stderr.strip()}): needs root "
                            "(CAP_SYS_ADMIN) to make the two hosts' namespaces")
            made.append(ns)
        cell_dev = f"vrcc{tag}"
        # the veth pair is made inside the cell namespace, its peer end straight in the
        # tracker's: neither end ever exists in the machine's own namespace
        _ip("-n", h.cell_ns, "link", "add", cell_dev, "type", "veth", "peer", "name",
            h.tracker_dev, "netns", h.tracker_ns)
        for ns, dev, addr in ((h.cell_ns, cell_dev, h.cell_addr),
                              (h.tracker_ns, h.tracker_dev, h.tracker_addr)):
            _ip("-n", ns, "addr", "add", f"{addr}/30", "dev", dev)
            _ip("-n", ns, "link", "set", "lo", "up")
            _ip("-n", ns, "link", "set", dev, "up")
        ping = subprocess.run([*h.run_in(h.tracker_ns), sys.executable, "-c",
                               "import socket,sys; s=socket.socket(); s.settimeout(0.2); "
                               f"sys.exit(s.connect_ex(('{h.tracker_addr}', 9)) not in "
                               "(0, 111))"], capture_output=True, timeout=30)
        assert ping.returncode == 0, "the tracker namespace cannot reach its own address"
        yield h
    finally:
        for ns in made:
            pids = _ip("netns", "pids", ns, check=False).stdout.split()
            for pid in pids:  # only processes this test started live in its namespaces
                with contextlib.suppress(OSError, ValueError):
                    os.kill(int(pid), signal.SIGKILL)
            _ip("netns", "del", ns, check=False)


def _peer_config(directory: Path, h: Hosts) -> Path:
    """The shipped peer file with the documented host addresses replaced, nothing else."""
    text = (ROOT / "services" / "zenoh" / "multihost-peer.json5").read_text()
    assert DOC_CELL_HOST in text and DOC_TRACKER_HOST in text
    path = directory / "multihost-peer.json5"
    path.write_text(text.replace(DOC_CELL_HOST, h.cell_addr)
                    .replace(DOC_TRACKER_HOST, h.tracker_addr))
    return path


def _cycles(out: Path) -> list[dict]:
    return json.loads((out / "summary.json").read_text())["cycles"]


def test_a_tracker_on_another_host_converges_as_on_one_and_survives_a_cut_link(
        hosts, tmp_path):
    h = hosts
    launch_file = short_launch_file(tmp_path)
    zconf = _peer_config(tmp_path, h)

    # the baseline: the same cell on one host, loopback defaults (inside the cell's
    # namespace, so it shares nothing with anything else on the machine)
    base = LaunchRun([str(launch_file), "--cycles", "4", "--entry", "tcp/127.0.0.1:17876",
                      "--out", str(tmp_path / "one-host"), "--quiet"],
                     prefix=h.run_in(h.cell_ns))
    try:
        assert base.finish(300) == 0, base.text()
    finally:
        base.close()
    baseline = _cycles(tmp_path / "one-host")

    out = tmp_path / "two-hosts"
    cell = LaunchRun([str(launch_file), "--cycles", "20", "--zenoh-config", str(zconf),
                      "--remote", "tracker", "--out", str(out)], prefix=h.run_in(h.cell_ns))
    # the cell host first, as docs/multi-host.md says: the peer file tries the entry once
    # (connect timeout_ms 0), so a tracker started before the entry is held runs alone
    cell.wait_text("(tracker on another host)", 120)
    tracker_log = open(tmp_path / "tracker.log", "wb")  # noqa: SIM115 -- closed below
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    tracker = subprocess.Popen(
        [*h.run_in(h.tracker_ns), sys.executable, "-m", "vision_rc.apps.cli", "service", "tracker",
         "--launch-file", str(launch_file), "--zenoh-config", str(zconf)],
        cwd=ROOT, env=env, stdout=tracker_log, stderr=subprocess.STDOUT)
    rc_log = out / "logs" / "rc.log"
    try:
        cell.wait_cycle(2, 240)
        done_before_cut = [int(ln.split()[0]) for _, ln in cell.lines
                           if ln.split()[:1] and ln.split()[0].isdigit()]
        t_cut = time.time()
        _ip("-n", h.tracker_ns, "link", "set", h.tracker_dev, "down")
        t_launch = cell.wait_text("vision-rc launch: tracker lost (liveliness token gone; it "
                                  "runs on another host", 30, after=t_cut)
        t_rc = wait_for_log(rc_log, "tracker lost: learning frozen", t_cut, 30)
        time.sleep(2.0)
        t_up = time.time()
        _ip("-n", h.tracker_ns, "link", "set", h.tracker_dev, "up")
        t_back = cell.wait_text("vision-rc launch: tracker back after", 60, after=t_up)
        t_rc_back = wait_for_log(rc_log, "tracker back: learning resumes", t_up, 60)
        code = cell.finish(300)
        tracker.send_signal(signal.SIGINT)
        tracker_code = tracker.wait(60)
    finally:
        cell.close()
        if tracker.poll() is None:
            tracker.kill()
            tracker.wait()
        tracker_log.close()
    report_latency("link cut -> rc freezes learning", t_rc - t_cut)
    report_latency("link cut -> launch reports the remote tracker lost", t_launch - t_cut)
    report_latency("link up -> launch sees the tracker back (zenoh reconnect)", t_back - t_up)
    report_latency("link up -> rc resumes learning", t_rc_back - t_up)

    text = cell.text()
    assert code == 0, text
    assert "tracker on another host" in text
    assert "exit codes {'recorder': 0, 'sim': 0, 'rc': 0}" in text
    assert tracker_code == 0, (tmp_path / "tracker.log").read_text()[-3000:]
    assert 0 < t_rc - t_cut < DETECT_S
    assert 0 < t_launch - t_cut < DETECT_S
    assert t_rc_back > t_up

    cycles = _cycles(out)
    # before the cut the two-host cell is the one-host cell, number for number
    same = [c for c in done_before_cut if c < len(baseline)]
    assert same, done_before_cut
    for c in same:
        assert cycles[c] == baseline[c], c
    # the cut: measurements left out, the robot kept moving, measuring again at the end
    # (from the rc's own log: the summary covers complete cycles only, and a cut link can
    # cost a truth message on the cell host too -- launch then says so, counted here)
    rc_lines = rc_log.read_text().splitlines()
    left_out = [ln for ln in rc_lines if "never came: left out" in ln]
    assert left_out
    after_back = "\n".join(rc_lines).split("tracker back: learning resumes")[-1]
    used = [int(x) for x in re.findall(r"cycle \d+: (\d+) errors used", after_back)]
    assert used and max(used) > 0  # errors are observed again after the link is back
    lost = text.count("never arrived (lost in transport)")
    print(f"\n[faults] cycles with a truth message lost on the cell host during the cut: {lost}")
    log = messages(out / "run.mcap", m.SIM_STATUS, m.RC_STATUS, m.TRACKER_ERROR)
    # the sim pauses during the cut on two hosts (on one host it does not): its image
    # puts block towards the unreachable peer, and zenoh loses some of the rc's chunks
    # to the sim on the cell host; the heartbeat and the resend end the pause instead of
    # leaving rc and sim waiting for each other. Held to "never longer than the tracker
    # is gone" plus detection, and the sim runs on afterwards
    status = [(t / 1e9, s.knot) for t, s in log[m.SIM_STATUS]]
    moved = [status[0]] + [b for a, b in itertools.pairwise(status) if b[1] > a[1]]
    gaps = [(b[0] - a[0], a[0]) for a, b in itertools.pairwise(moved)
            if t_cut - 1.0 < b[0] and a[0] < t_rc_back + 5.0]
    stall, since = max(gaps)
    report_latency("link cut: longest time without a new knot of the sim", stall)
    report_latency("link cut: ... it began after the cut", since - t_cut)
    # a put blocked towards the unreachable peer returns when zenoh closes that link
    # (wait_before_close) or when the tracker is back, whichever first
    assert stall < max(t_rc_back - t_cut, _wait_before_close_s(zconf)) + DETECT_S
    after = [k for t, k in status if t > t_rc_back]
    assert max(after) - min(after) >= 12  # a whole cycle once the tracker is back
    assert any(not s.learning for t, s in log[m.RC_STATUS] if t_rc <= t / 1e9 <= t_rc_back)
    # tracker errors (measured in the other namespace) before and after the cut
    stamps = [t / 1e9 for t, _ in log[m.TRACKER_ERROR]]
    assert any(t < t_cut for t in stamps) and any(t > t_rc_back for t in stamps)
