"""Robot descriptions to set cells up for: the shipped arm6 and, when the
``example-robot-data`` package is installed (the test extra), its UR5 and Franka Panda."""

from __future__ import annotations

import importlib.metadata
from importlib import resources
from pathlib import Path

import pytest

ARM6 = Path(str(resources.files("vision_rc") / "data" / "urdf" / "arm6.urdf"))


def example_robots() -> Path | None:
    """The ``robots`` folder of example-robot-data, or None if it is not installed."""
    try:
        dist = importlib.metadata.distribution("example-robot-data")
    except importlib.metadata.PackageNotFoundError:
        return None
    folder = Path(str(dist.locate_file("cmeel.prefix/share/example-robot-data/robots")))
    return folder if folder.is_dir() else None


def _robot(rel: str) -> Path:
    folder = example_robots()
    if folder is None:
        pytest.skip("example-robot-data is not installed (pip install example-robot-data)")
    return folder / rel


@pytest.fixture
def ur5_urdf() -> Path:
    return _robot("ur_description/urdf/ur5_robot.urdf")


@pytest.fixture
def panda_urdf() -> Path:
    return _robot("panda_description/urdf/panda.urdf")
