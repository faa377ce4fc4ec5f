from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from vision_rc.config.learned import LearnedControlPoints, load_learned, save_learned
from vision_rc.errors import ConfigError


def _learned() -> LearnedControlPoints:
    rng = np.random.default_rng(0)
    via = rng.normal(size=(12, 6))
    return LearnedControlPoints(via + 0.001, via, 3, 1.0, "workspace", 8, {"seed": 0})


def test_round_trip_and_match(tmp_path: Path) -> None:
    learned = _learned()
    save_learned(tmp_path / "cp.json", learned)
    back = load_learned(tmp_path / "cp.json")
    np.testing.assert_array_equal(back.control_points, learned.control_points)
    back.check_matches(learned.via_points, 3, 1.0)
    with pytest.raises(ConfigError, match="degree: learned with 3, asked for 5"):
        back.check_matches(learned.via_points, 5, 1.0)
    with pytest.raises(ConfigError, match="different path"):
        back.check_matches(learned.via_points + 0.01, 3, 1.0)
    with pytest.raises(ConfigError, match=r"T: learned with T=1\.0"):
        back.check_matches(learned.via_points, 3, 0.5)


def test_corrupt_files_are_refused_by_name(tmp_path: Path) -> None:
    path = tmp_path / "cp.json"
    save_learned(path, _learned())
    doc = json.loads(path.read_text())
    del doc["degree"]
    path.write_text(json.dumps(doc))
    with pytest.raises(ConfigError, match="field 'degree' is missing"):
        load_learned(path)
    path.write_text("{not json")
    with pytest.raises(ConfigError, match="not JSON"):
        load_learned(path)
    with pytest.raises(ConfigError, match="no such file"):
        load_learned(tmp_path / "absent.json")
