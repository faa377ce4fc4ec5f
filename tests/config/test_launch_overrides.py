"""Overrides of a launch file's tables: the same checks as the file, no TOML edited as text."""

from __future__ import annotations

import argparse
import tomllib
from pathlib import Path

import pytest

from vision_rc.config.launch import load_launch_file, with_cli_overrides
from vision_rc.errors import ConfigError

ROOT = Path(__file__).resolve().parents[2]
LAUNCH_FILE = ROOT / "services" / "cell.toml"


@pytest.fixture(scope="module")
def launch():
    return load_launch_file(LAUNCH_FILE)


def test_an_override_of_any_table_changes_what_the_services_read(launch) -> None:
    changed = launch.with_overrides({
        "cell.seed": 7, "scenario.n": 30, "scenario.T": 0.1, "rc.kp": 0.5,
        "rc.max_deviation_m": 0.02, "sim.camera_rate_hz": 0.0, "recorder.compression": "lz4",
        "faults.marker_hidden_share": 0.2})
    cfg = changed.cell_config
    assert (changed.seed, cfg.n, cfg.T, cfg.kp, cfg.camera_rate_hz) == (7, 30, 0.1, 0.5, 0.0)
    assert changed.safety.max_deviation_m == 0.02
    assert changed.compression == "lz4"
    assert changed.faults.marker_hidden_share == 0.2
    assert launch.cell_config.kp == 1.0  # the original is untouched


def test_loading_with_overrides_equals_overriding_after_loading(launch) -> None:
    overrides = {"rc.kp": 0.5, "sim.mode": "realtime"}
    a = load_launch_file(LAUNCH_FILE, overrides)
    b = launch.with_overrides(overrides)
    assert a.raw == b.raw and a.summary_header() == b.summary_header()


def test_none_removes_a_field_so_the_cell_files_value_applies(launch) -> None:
    assert launch.cell_config.T == 0.25  # the launch file's own override
    assert launch.with_overrides({"scenario.T": None}).cell_config.T == 0.5  # calib/cell.toml


def test_the_process_set_is_replaced_whole(launch) -> None:
    changed = launch.with_overrides({"service": [{"name": "sim"}, {"name": "rc",
                                                                   "restartable": True}]})
    assert [(s.name, s.restartable) for s in changed.services] == [("sim", False), ("rc", True)]


@pytest.mark.parametrize(("overrides", "fragments"), [
    ({"rc.kP": 0.5}, ["override 'rc.kP'", "[rc] has no field 'kP'", "did you mean 'kp'"]),
    ({"faults.drop_rate": 0.2}, ["override 'faults.drop_rate'", "[faults] has no field",
                                 "marker_hidden_share"]),
    ({"rcc.kp": 0.5}, ["override 'rcc.kp'", "no table [rcc]", "did you mean 'rc'"]),
    ({"kp": 0.5}, ["override 'kp' is not 'table.field'", "did you mean 'rc.kp'"]),
    ({"rc.kp": "0.5"}, ["[rc]", "field 'kp' must be int or float, got '0.5'"]),
    ({"rc.kp": 2.5}, ["(with its overrides of cell.toml)", "kp = 2.5", "0 < kp < 2"]),
    ({"scenario.cycles": 0}, ["[scenario]", "cycles must be >= 1"]),
    ({"service": [{"name": "lidar"}]}, ["[[service]] #1", "expected one of"]),
    ({"cell.entry": "udp:nowhere"}, ["[cell]", "entry endpoint 'udp:nowhere'",
                                     "e.g. tcp/127.0.0.1:7447"]),
], ids=["field typo", "unknown field", "table typo", "no table", "wrong type", "unstable kp",
        "no cycles", "unknown service", "bad endpoint"])
def test_a_bad_override_is_refused_naming_the_file_the_field_and_the_fix(
        launch, overrides, fragments) -> None:
    with pytest.raises(ConfigError) as info:
        launch.with_overrides(overrides)
    message = str(info.value)
    assert str(LAUNCH_FILE) in message
    for fragment in fragments:
        assert fragment in message, f"{fragment!r} not in: {message}"


def test_a_written_launch_file_reads_back_as_the_overridden_one(launch, tmp_path) -> None:
    changed = launch.with_overrides({"rc.kp": 0.5, "faults.camera_bump_at_s": 3.25,
                                     "faults.camera_bump_m": [0.008, 0.0, 0.0],
                                     "rc.save_learned": tmp_path / "learned.json"})
    back = load_launch_file(changed.write(tmp_path / "copy.toml"))
    assert back.summary_header() == changed.summary_header()
    assert (back.safety, back.faults, back.services) == (changed.safety, changed.faults,
                                                          changed.services)
    assert back.cell_config.path == changed.cell_config.path  # relative paths made absolute
    assert tomllib.loads((tmp_path / "copy.toml").read_text()) == back.raw


def test_the_command_line_overrides_are_launch_file_overrides(launch, tmp_path) -> None:
    args = argparse.Namespace(n=30, T=0.1, kp=None, degree=None, mode=None, seed=4,
                              camera_rate_hz=None, cell="cell7", entry=None,
                              zenoh_config=Path("services/zenoh-multihost.json5"))
    changed = with_cli_overrides(launch, args)
    assert changed.raw["scenario"]["n"] == 30 and changed.cell_config.T == 0.1
    assert (changed.seed, changed.cell) == (4, "cell7")
    # a path on the command line is relative to the working directory
    assert changed.zenoh_config == Path("services/zenoh-multihost.json5").absolute()
    assert with_cli_overrides(launch, argparse.Namespace()) is launch
    with pytest.raises(ConfigError, match="integer multiple"):
        with_cli_overrides(launch, argparse.Namespace(T=0.00015))
