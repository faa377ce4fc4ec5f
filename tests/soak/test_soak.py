"""A bounded soak (issue 15, "A long run"): 200 cycles of the short cell in lockstep.

The short cell of ``tests/data/record.toml`` (12 via-points, T = 0.1 s, frames only at
the via-points) runs 200 cycles through ``vision-rc launch``. Launch samples every
service's resident memory (VmRSS, /proc/<pid>/status) into ``logs/memory.tsv`` while the
cell runs; each service's memory is flat: from a fifth of the run (start-up and the first
cycles allocate what a service keeps) to the end it grows by less than
:data:`GROWTH_BOUND_KB`. At the end the MCAP reads fully with the mcap reader: every chunk
and the data section CRC-checked, the summary present and its message count equal to
what the reader reads. 240 s of cell time: a few minutes where lockstep runs at about real
time, 16-40 min on this 2-core machine shared with other work (0.1-0.25x real time);
the test waits on the cell's progress, so a busy machine makes it slower, not red.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

from vision_rc.apps.logtools import check_log
from vision_rc.config.launch import load_launch_file

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tests" / "integration"))
from procs import DATA, free_port, run_watched  # noqa: E402 -- the shared process-test helpers

pytestmark = [pytest.mark.slow, pytest.mark.long, pytest.mark.integration,
              pytest.mark.timeout(7200)]

CYCLES = 200
#: a service's VmRSS may grow this much from a fifth of the soak to its end (kB): the
#: recorder's chunk buffer and zenoh's queues breathe by a few MB; a leak of a few kB per
#: via-point over 2400 via-points would exceed it
GROWTH_BOUND_KB = 16 * 1024


def memory_samples(path: Path) -> dict[str, list[tuple[float, int]]]:
    """``logs/memory.tsv``: per service, (seconds since the start, VmRSS kB)."""
    lines = path.read_text().splitlines()
    names = lines[0].split("\t")[1:]
    out: dict[str, list[tuple[float, int]]] = {name: [] for name in names}
    for line in lines[1:]:
        t, *values = line.split("\t")
        for name, value in zip(names, values, strict=True):
            if value != "-":
                out[name].append((float(t), int(value)))
    return out


def test_a_200_cycle_soak_keeps_every_service_flat_and_the_log_valid(tmp_path):
    launch_file = load_launch_file(DATA / "record.toml", {"scenario.lead_in_s": 3.0}).write(
        tmp_path / "cell.toml")
    out = tmp_path / "run"
    proc = run_watched(["launch", str(launch_file), "--cycles", str(CYCLES), "--entry",
                        f"tcp/127.0.0.1:{free_port()}", "--out", str(out)], out)
    text = proc.stdout + proc.stderr
    assert proc.returncode == 0, text[-5000:]
    assert "exit codes {'recorder': 0, 'sim': 0, 'tracker': 0, 'rc': 0}" in text
    cycles = json.loads((out / "summary.json").read_text())["cycles"]
    assert [c["cycle"] for c in cycles] == list(range(CYCLES))
    assert sum(c["missing"] + c["rejected"] for c in cycles) == 0
    assert max(c["true"]["knot_pos_rms"] for c in cycles[-50:]) < 1.5e-3  # still converged

    samples = memory_samples(out / "logs" / "memory.tsv")
    assert set(samples) == {"recorder", "sim", "tracker", "rc"}
    for name, series in samples.items():
        assert len(series) >= 20, (name, series)  # sampled all along the run
        start, end = series[0][1], series[-1][1]
        ref = series[len(series) // 5][1]
        print(f"\n[soak] {name}: VmRSS {start / 1024:.1f} MB at the start, "
              f"{ref / 1024:.1f} MB at {series[len(series) // 5][0]:.0f} s, "
              f"{end / 1024:.1f} MB at the end ({series[-1][0]:.0f} s); peak "
              f"{max(v for _, v in series) / 1024:.1f} MB")
        assert end - ref < GROWTH_BOUND_KB, (name, ref, end)

    check = check_log(out / "run.mcap")  # every chunk and the data section CRC-checked
    from mcap.reader import make_reader

    with open(out / "run.mcap", "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        read = sum(1 for _ in reader.iter_messages())
    assert read == summary.statistics.message_count == check.messages
    print(f"[soak] {CYCLES} cycles, {check.messages} messages in {check.chunks} chunks, "
          f"{(out / 'run.mcap').stat().st_size / 1e6:.1f} MB")
