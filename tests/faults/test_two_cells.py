"""Two cells on one machine (issue 15): one cell per entry endpoint.

A second ``vision-rc launch`` whose entry endpoint a running cell holds refuses before it
starts anything, naming the cell that holds it (cell name, launch file, launch pid, run
folder) and how to pick another endpoint; ``--entry auto`` picks a free one and runs
beside the first.
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import pytest
from test_process_faults import LaunchRun, launched, short_launch_file  # noqa: F401 -- a fixture

from vision_rc.apps.entry import EntryLock, claim_entry, entry_lock_path, free_entry
from vision_rc.config.launch import load_launch_file

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tests" / "integration"))
from procs import STALL_S, run_watched  # noqa: E402 -- the shared process-test helpers

pytestmark = [pytest.mark.faults, pytest.mark.timeout(3600)]

ENTRY = free_entry()


@pytest.mark.long  # two cells at once, three launches
def test_a_second_launch_on_a_taken_entry_refuses_naming_the_running_cell(
        tmp_path, launched):  # noqa: F811 -- the fixture imported above
    first = LaunchRun([str(short_launch_file(tmp_path)), "--cycles", "40", "--entry", ENTRY,
                       "--out", str(tmp_path / "first")])
    launched.append(first)
    first.wait_cycle(0, STALL_S)  # the first cell runs

    other = tmp_path / "other"
    other.mkdir()
    second = run_watched(["launch", str(short_launch_file(other)), "--cycles", "2", "--entry",
                          ENTRY, "--out", str(tmp_path / "second")], tmp_path / "second")
    assert second.returncode == 2, second.stdout + second.stderr
    refusal = second.stderr
    assert f"the entry endpoint {ENTRY} is taken by the running cell 'cell0'" in refusal
    assert str(tmp_path / "cell.toml") in refusal  # the first cell's launch file ...
    assert f"launch pid {first.proc.pid}" in refusal  # ... its pid and run folder
    assert str(tmp_path / "first") in refusal
    assert "--entry tcp/127.0.0.1:PORT" in refusal and "--entry auto" in refusal
    assert not (tmp_path / "second").exists()  # nothing started, no run folder
    assert first.proc.poll() is None  # the running cell is untouched

    # asked to, the second launch picks a free endpoint and runs beside the first
    beside = run_watched(["launch", str(short_launch_file(other)), "--cycles", "2", "--entry",
                          "auto", "--out", str(tmp_path / "beside"), "--quiet"],
                         tmp_path / "beside")
    assert beside.returncode == 0, beside.stdout + beside.stderr
    picked = beside.stdout.split("the cell's entry endpoint is ")[1].split()[0]
    assert picked != ENTRY and picked.startswith("tcp/127.0.0.1:")
    cycles = json.loads((tmp_path / "beside" / "summary.json").read_text())["cycles"]
    assert [c["cycle"] for c in cycles] == [0, 1]
    assert first.proc.poll() is None  # and the first cell went on meanwhile

    first.proc.send_signal(2)
    assert first.finish() == 0, first.text()
    lock = claim_entry(load_launch_file(tmp_path / "cell.toml", {"cell.entry": ENTRY}),
                       tmp_path / "third")
    assert isinstance(lock, EntryLock), lock  # the endpoint is free again once it ended
    lock.release()


def test_the_entry_lock_names_its_holder_and_dies_with_it(tmp_path):
    launch = load_launch_file(short_launch_file(tmp_path), {"cell.entry": ENTRY})
    held = claim_entry(launch, tmp_path / "a")
    assert isinstance(held, EntryLock)
    try:
        holder = json.loads(entry_lock_path(ENTRY).read_text())
        assert (holder["cell"], holder["pid"], holder["out"]) == ("cell0", os.getpid(),
                                                                  str(tmp_path / "a"))
        again = claim_entry(launch, tmp_path / "b")  # flock: another open file, refused
        assert isinstance(again, str) and f"launch pid {os.getpid()}" in again
    finally:
        held.release()
    free = claim_entry(launch, tmp_path / "b")
    assert isinstance(free, EntryLock)
    free.release()
