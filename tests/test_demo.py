"""``vision-rc demo``: the README's main job dispatches to the right run."""

from __future__ import annotations

import json
from pathlib import Path

from vision_rc.apps.cli import main as cli_main
from vision_rc.apps.demo import main


def test_core_demo_writes_a_run_folder_with_a_falling_error(tmp_path: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    assert main(["--core", "--cycles", "3", "--out", str(tmp_path / "run")]) == 0
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    rms = [c["measured"]["knot_pos_rms"] for c in summary["cycles"]]
    assert len(rms) == 3 and rms[2] < rms[0] / 100
    assert "knot rms mm" in capsys.readouterr().out


def test_a_missing_launch_file_is_named(tmp_path: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    assert main(["--launch-file", str(tmp_path / "absent.toml")]) == 2
    assert "absent.toml" in capsys.readouterr().out


def test_the_cli_lists_every_command(capsys) -> None:  # type: ignore[no-untyped-def]
    assert cli_main(["--help"]) == 0
    out = capsys.readouterr().out
    for name in ("demo", "run", "detect", "bench", "launch", "service", "play", "report", "log"):
        assert f"  {name} " in out
    assert cli_main(["nonsense"]) == 2
