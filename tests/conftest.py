"""How the suite spreads over the cores (pytest-xdist: ``-n auto --dist loadgroup`` in
pyproject.toml).

``-n auto`` starts one worker more than the machine has cores: a test that runs a cell
of processes waits on it part of the time (the lockstep pipeline), so two workers kept
1.55 of two cores busy (suite 6m00s), three keep them full (5m14s; benchmarks/RESULTS.md).
A test is sent to whichever worker is free, except the tests of a module with a fixture
of module or session scope (a launched cell, a rendered scene, a recorded log): those go
to one worker together, so the fixture is made once, not once per worker.
"""

from __future__ import annotations

import os

import pytest

_SHARED_SCOPES = ("module", "package", "session")


def _shares_a_fixture(item: pytest.Item) -> bool:
    info = getattr(item, "_fixtureinfo", None)
    if info is None:
        return False
    return any(defs[-1].scope in _SHARED_SCOPES
               for defs in info.name2fixturedefs.values() if defs)


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    for item in items:
        if _shares_a_fixture(item):
            item.add_marker(pytest.mark.xdist_group(item.nodeid.split("::", 1)[0]))


@pytest.hookimpl(optionalhook=True)  # pytest-xdist's hook (``-p no:xdist`` leaves it out)
def pytest_xdist_auto_num_workers(config: pytest.Config) -> int:
    return (os.cpu_count() or 1) + 1
