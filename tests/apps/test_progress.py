"""The launcher's table printer (apps.progress.CycleTable) in a log file and on a terminal.

Each test runs the printer in a child process, fed synthetic cycle rows (no cell), with
its stdout and stderr either pipes (a log file) or a pseudo-terminal.
"""

from __future__ import annotations

import fcntl
import os
import pty
import struct
import subprocess
import sys
import termios
import textwrap

import pytest

CYCLES = 6
N = 4

#: the printer fed CYCLES synthetic cycles of N via-points, one via-point at a time
SCRIPT = textwrap.dedent(f"""
    from vision_rc.apps.progress import CycleTable

    def cycle_row(c):
        err = {{"knot_pos_rms": 1e-3 / (c + 1), "knot_pos_max": 2e-3 / (c + 1),
               "knot_rot_max": 0.01}}
        true = dict(err, path_pos_max=3e-3, path_rot_max=0.02)
        return {{"cycle": c, "measured": err, "true": true, "rejected": 0, "missing": 0}}

    shown = CycleTable({N}, {CYCLES}, show=True)
    shown.header()
    scored = 0
    for c in range({CYCLES}):
        for _ in range({N}):
            scored += 1
            shown.progress(scored)
        shown.cycle(cycle_row(c), "warning: cycle 2: few frames" if c == 2 else None)
    drawing = shown.drawing
    shown.close()
    print("drawing" if drawing else "not drawing")
""")


def _row_lines(text: str) -> list[str]:
    """The table's cycle rows: lines whose first field is a cycle number."""
    return [line for line in text.splitlines() if line.split()[:1]
            and line.split()[0].isdigit()]


def test_in_a_log_file_the_printer_writes_the_table_only_one_line_per_cycle() -> None:
    done = subprocess.run([sys.executable, "-c", SCRIPT], capture_output=True, text=True,
                          timeout=60, check=True)
    assert "\r" not in done.stdout and "\r" not in done.stderr
    assert done.stderr == ""
    lines = done.stdout.splitlines()
    assert lines[0].split()[:2] == ["cycle", "meas"]
    assert [line.split()[0] for line in _row_lines(done.stdout)] == \
        [str(c) for c in range(CYCLES)]
    assert lines[1:] == [*_row_lines(done.stdout)[:3], "warning: cycle 2: few frames",
                         *_row_lines(done.stdout)[3:], "not drawing"]


def _on_a_terminal(env: dict[str, str]) -> str:
    """What the printer writes to a pseudo-terminal (stdout and stderr both)."""
    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 160, 0, 0))
    child = subprocess.Popen([sys.executable, "-c", SCRIPT], stdout=slave, stderr=slave,
                             env={**{k: v for k, v in os.environ.items()
                                     if not k.startswith("TQDM_")}, **env})
    os.close(slave)
    chunks = []
    while True:
        try:
            data = os.read(master, 4096)
        except OSError:  # EIO: the child closed the terminal
            break
        if not data:
            break
        chunks.append(data)
    os.close(master)
    assert child.wait(timeout=60) == 0
    return b"".join(chunks).decode()


@pytest.mark.skipif(sys.platform == "win32", reason="needs a pseudo-terminal")
def test_on_a_terminal_the_bar_is_drawn_and_every_row_is_a_line_of_its_own() -> None:
    text = _on_a_terminal({}).replace("\r\n", "\n")
    assert text.splitlines()[-1] == "drawing"
    segments = [seg for line in text.split("\n") for seg in line.split("\r")]
    assert any(seg.startswith("via-points") for seg in segments)  # the bar
    # a row is never glued to the bar: the bar's text always starts its own segment
    assert all(seg.lstrip().startswith("via-points") for seg in segments
               if "via-points" in seg)
    rows = [seg for seg in segments if seg.split()[:1] and seg.split()[0].isdigit()]
    assert [r.split()[0] for r in rows] == [str(c) for c in range(CYCLES)]


@pytest.mark.skipif(sys.platform == "win32", reason="needs a pseudo-terminal")
def test_tqdm_disable_turns_the_bar_off_on_a_terminal_too() -> None:
    text = _on_a_terminal({"TQDM_DISABLE": "1"}).replace("\r\n", "\n")
    assert "\r" not in text
    assert text.splitlines()[-1] == "not drawing"
    assert len(_row_lines(text)) == CYCLES
