"""The ``vision-rc`` command line: usage, help texts, ``--json`` and ``log recover``."""

from __future__ import annotations

import ast
import json
import re
import subprocess
import sys
from pathlib import Path

import pytest
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from vision_rc.apps.cli import COMMANDS, describe
from vision_rc.apps.cli import main as cli_main
from vision_rc.apps.logtools import recover, source_compression

ROOT = Path(__file__).resolve().parents[2]
SRC = ROOT / "src" / "vision_rc"
RECORDED = ROOT / "tests" / "data" / "cell_n12.mcap"
#: reST a terminal shows literally: ``literal``, :role:`target`
REST = re.compile(r"``|:[a-z]+:`")
#: every command and subcommand that has a --help of its own
HELP_COMMANDS = [[name] for name in COMMANDS] + [
    ["bench", "servo"], ["log", "recover"], ["cell", "init"], ["cell", "check"],
    ["service", "sim"], ["service", "tracker"], ["service", "rc"], ["service", "recorder"],
    ["service", "camera"],
]


def _vision_rc(*args: str, timeout: float = 120) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "vision_rc.apps.cli", *args],
                          capture_output=True, text=True, timeout=timeout, cwd=ROOT)


def test_a_bare_vision_rc_prints_its_usage_to_stderr_and_exits_2() -> None:
    done = _vision_rc()
    assert done.returncode == 2
    assert done.stdout == ""
    assert done.stderr.startswith("usage: vision-rc")


def test_the_usage_lists_version_and_every_command(capsys: pytest.CaptureFixture[str]) -> None:
    assert cli_main(["--help"]) == 0
    out = capsys.readouterr().out
    assert "[--version]" in out.splitlines()[0] and "  --version " in out
    for name in COMMANDS:
        assert f"  {name} " in out
    assert cli_main(["--version"]) == 0
    assert re.fullmatch(r"\d+\.\d+\.\d+\S*\n", capsys.readouterr().out)


def test_every_flag_in_the_source_has_a_plain_help_text() -> None:
    missing = []
    for path in sorted(SRC.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Call) and getattr(node.func, "attr", "") == "add_argument":
                where = f"{path.relative_to(ROOT)}:{node.lineno}"
                help_ = next((k.value for k in node.keywords if k.arg == "help"), None)
                if help_ is None:
                    missing.append(f"{where}: no help")
                elif isinstance(help_, ast.Constant) and REST.search(str(help_.value)):
                    missing.append(f"{where}: reST in help")
    assert missing == []


@pytest.mark.parametrize("command", HELP_COMMANDS, ids=" ".join)
def test_every_help_page_is_plain_text(command: list[str],
                                       capsys: pytest.CaptureFixture[str]) -> None:
    try:  # argparse exits, a dispatcher of subcommands returns
        code = cli_main([*command, "--help"])
    except SystemExit as exit_:
        code = exit_.code  # type: ignore[assignment]
    assert code == 0
    out = capsys.readouterr().out
    assert out.startswith(f"usage: vision-rc {' '.join(command)}")
    assert not REST.search(out), out


def test_describe_reduces_rest_to_its_text() -> None:
    doc = ("``vision-rc x``: uses :class:`~vision_rc.core.rc.BSplineRC`, :mod:`vision_rc.task`"
           " and :meth:`in_process <vision_rc.task.schedule.Schedule.in_process>`.\n\nMore.")
    assert describe(doc) == ("vision-rc x: uses BSplineRC, vision_rc.task and in_process.")
    assert describe(doc, paragraphs=None).endswith("\n\nMore.")


def _one_json_object(stdout: str) -> dict[str, object]:
    value = json.loads(stdout)
    assert isinstance(value, dict) and stdout.count("\n") == 1
    return value


def test_report_json_puts_the_summary_on_stdout_and_the_table_on_stderr(tmp_path: Path) -> None:
    done = _vision_rc("report", str(RECORDED), "--out", str(tmp_path), "--no-plot", "--json")
    assert done.returncode == 0, done.stderr
    printed = _one_json_object(done.stdout)
    assert printed == json.loads((tmp_path / "summary.json").read_text())
    assert done.stderr.splitlines()[0].split()[:2] == ["cycle", "meas"]


def test_cell_check_json_is_one_object_on_stdout() -> None:
    done = _vision_rc("cell", "check", "calib/cell.toml", "--json", timeout=300)
    assert done.returncode in (0, 1), done.stderr
    assert isinstance(json.loads(done.stdout), dict)


@pytest.mark.slow
def test_run_json_puts_the_summary_on_stdout_and_the_table_on_stderr(tmp_path: Path) -> None:
    done = _vision_rc("run", "--cycles", "1", "--n", "12", "--json", "--summary",
                      str(tmp_path / "summary.json"), timeout=600)
    assert done.returncode == 0, done.stderr
    printed = _one_json_object(done.stdout)
    assert printed == json.loads((tmp_path / "summary.json").read_text())
    assert [c["cycle"] for c in printed["cycles"]] == [0]  # type: ignore[index]
    assert "knot rms" in done.stderr


@pytest.mark.slow
def test_bench_servo_json_alone_prints_the_results_on_stdout(tmp_path: Path) -> None:
    done = _vision_rc("bench", "servo", "--json", "--iterations", "1", "--repeats", "1",
                      timeout=600)
    assert done.returncode == 0, done.stderr
    printed = _one_json_object(done.stdout)
    assert printed["iterations"] == 1 and "bspline_rc" in printed["controllers"]  # type: ignore[operator]
    assert "controller" in done.stderr


def _chunk_compressions(path: Path) -> set[str]:
    with open(path, "rb") as f:
        return {r.compression for r in StreamReader(f, emit_chunks=True).records
                if hasattr(r, "compression")}


def _small_log(path: Path, compression: CompressionType, messages: int = 50) -> Path:
    with open(path, "wb") as f:
        writer = Writer(f, compression=compression, chunk_size=512)
        writer.start(profile="vision_rc", library="test")
        sid = writer.register_schema("raw", "", b"")
        cid = writer.register_channel("a", "raw", sid)
        for k in range(messages):
            writer.add_message(cid, k, bytes(range(64)) * 4, k)
        writer.finish()  # type: ignore[no-untyped-call]
    return path


@pytest.mark.parametrize(("compression", "field"), [(CompressionType.ZSTD, "zstd"),
                                                     (CompressionType.LZ4, "lz4"),
                                                     (CompressionType.NONE, "")])
def test_log_recover_keeps_the_sources_compression(tmp_path: Path,
                                                   compression: CompressionType,
                                                   field: str) -> None:
    src = _small_log(tmp_path / "src.mcap", compression)
    assert source_compression(src) == compression
    stats = recover(src, tmp_path / "out.mcap")
    assert stats.messages == 50 and stats.complete
    assert _chunk_compressions(tmp_path / "out.mcap") == {field}
