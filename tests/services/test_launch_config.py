"""The launch file and the schedule every service shares."""

from __future__ import annotations

from pathlib import Path

import pytest

from vision_rc.config.launch import load_launch_file
from vision_rc.errors import ConfigError
from vision_rc.task.schedule import Schedule

ROOT = Path(__file__).resolve().parents[2]
CELL = ROOT / "calib" / "cell.toml"


def _write(tmp_path: Path, body: str) -> Path:
    path = tmp_path / "launch.toml"
    path.write_text(f'[cell]\nconfig = "{CELL}"\n' + body)
    return path


def test_schedule_round_trip():
    s = Schedule(n=12, N=100, degree=3, lead_in_knots=20, Ts_ns=1_000_000, warm_up_knots=10)
    assert s.m == 2 and s.first_cyclic_knot == 30 and s.first_via_knot == 32
    for cycle in range(3):
        for via in range(12):
            k = s.via_sample(cycle, via)
            assert s.via_at(k) == (cycle, via)
            assert s.via_at_stamp(k * s.Ts_ns) == (cycle, via)
            assert s.path_index(k) == via * 100
    assert s.via_at(s.via_sample(0, 0) - 100) is None  # warm-up knot: no tag
    assert s.via_at(s.via_sample(0, 3) + 1) is None  # between knots
    assert s.via_at_stamp(s.via_sample(0, 3) * s.Ts_ns + 1) is None


def test_repo_launch_file_loads():
    launch = load_launch_file(ROOT / "services" / "cell.toml")
    assert [s.name for s in launch.services] == ["recorder", "sim", "tracker", "rc"]
    assert launch.cell_config.N * launch.cell_config.Ts == pytest.approx(launch.cell_config.T)
    task = launch.task()
    assert task.base_vectors.shape == (launch.cell_config.n, 6)
    back = task.pose_from_vector(task.base_vectors)
    assert abs(back - task.base_T_marker).max() < 1e-12


@pytest.mark.parametrize(("body", "match"), [
    ("[scenario]\nT = 0.0105\n", "integer multiple"),
    ("[scenario]\nn = 6\n", "n = 6"),
    ("[rc]\nr = 2\n[scenario]\nn = 5\n", "too few for r = 2"),
    ("[scenario]\nT = 500\n", "T is in seconds"),
    ("[rc]\ndegree = 4\n", "odd"),
    ("[rc]\nkp = -1\n", "kp = -1.0 is outside"),
    ("[rc]\nkp = 2.5\n", "stable range"),
    ("[sim]\nmode = \"fast\"\n", "lockstep"),
    ("[[service]]\nname = \"lidar\"\n", "expected one of"),
    ("[scenario]\ncycles = 0\n", "cycles must be >= 1"),
    ("[recorder]\ncompression = \"gzip\"\n", "lz4 or zstd"),
    ("[cell]\n", "not valid TOML"),
    ("[rc]\nkP = 2.5\n", "unknown field\\(s\\) \\['kP'\\] \\(did you mean 'kp' for 'kP'\\?\\)"),
    ("[scenario]\ncycels = 3\n", "did you mean 'cycles'"),
    ("[camera]\nrate = 3\n", r"unknown table\(s\) or field\(s\) \['camera'\] at the top level"),
    ("[[service]]\nname = \"rc\"\nrestart = true\n", "did you mean 'restartable'"),
])
def test_bad_launch_files_are_refused_naming_the_field(tmp_path, body, match):
    with pytest.raises(ConfigError, match=match):
        load_launch_file(_write(tmp_path, body))


def test_missing_file_names_it(tmp_path):
    with pytest.raises(ConfigError, match=r"nope\.toml"):
        load_launch_file(tmp_path / "nope.toml")


def test_overrides_are_validated(tmp_path):
    launch = load_launch_file(_write(tmp_path, ""))
    assert launch.with_overrides({"scenario.T": 0.2, "scenario.n": 20}).cell_config.N == 200
    with pytest.raises(ConfigError, match="integer multiple"):
        launch.with_overrides({"scenario.T": 0.00015})
