"""README.md's "Using the core" snippet runs as written and does what it says."""

from __future__ import annotations

import itertools
import re
import subprocess
import sys
from pathlib import Path

README = Path(__file__).resolve().parents[1] / "README.md"


def core_snippet() -> str:
    """The python block of README's "Using the core" section."""
    section = README.read_text().split("\n## Using the core\n", 1)[1].split("\n## ", 1)[0]
    blocks = re.findall(r"```python\n(.*?)```", section, flags=re.S)
    assert len(blocks) == 1, "the section has one python block"
    return blocks[0]


def test_the_core_snippet_runs_as_written_and_the_error_shrinks_every_cycle(
        tmp_path: Path) -> None:
    script = tmp_path / "snippet.py"
    script.write_text(core_snippet())
    done = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                          timeout=120, cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    errors_line, gain_line = done.stdout.splitlines()
    errors = [float(x) for x in errors_line.split(":", 1)[1].split()]
    assert len(errors) == 6
    assert all(b < a for a, b in itertools.pairwise(errors))
    assert errors[0] > 10 and errors[-1] < 0.1  # mm: from centimetres to under 0.1 mm
    # the toy robot's gain is 0.9: eq. 19 allows kp < 2 / 0.9, and kp = 1 contracts 0.1
    kp_max, contraction = (float(x) for x in re.findall(r"\d+\.\d+", gain_line))
    assert abs(kp_max - 2 / 0.9) < 0.05 and abs(contraction - 0.1) < 0.02
