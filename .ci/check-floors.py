"""Check .ci/constraints-lowest.txt against pyproject.toml's floors (and what is installed).

    python .ci/check-floors.py              # every direct dependency has a line name==floor
    python .ci/check-floors.py --installed  # ... and this environment has exactly those

A floor is the version of a dependency's ``>=`` specifier; the direct dependencies are
[project] dependencies and every optional extra. With ``--installed`` (run in the venv
installed with ``pip install -c .ci/constraints-lowest.txt -e '.[test]'``) each one must
be installed at its floor, so the tests that follow really run on the lowest versions.
Exit 0 when everything matches, 1 with one line per mismatch.
"""

from __future__ import annotations

import sys
import tomllib
from importlib import metadata
from pathlib import Path

from packaging.requirements import Requirement
from packaging.utils import canonicalize_name
from packaging.version import Version

ROOT = Path(__file__).resolve().parents[1]
CONSTRAINTS = ROOT / ".ci" / "constraints-lowest.txt"


def floors(pyproject: Path = ROOT / "pyproject.toml") -> dict[str, Version | None]:
    """Direct dependency (canonical name) -> its ``>=`` floor (None: it has none)."""
    project = tomllib.loads(pyproject.read_text())["project"]
    specs = list(project.get("dependencies", []))
    for extra in project.get("optional-dependencies", {}).values():
        specs += extra
    out: dict[str, Version | None] = {}
    for spec in specs:
        req = Requirement(spec)
        lows = [Version(s.version) for s in req.specifier if s.operator == ">="]
        out[canonicalize_name(req.name)] = max(lows) if lows else None
    return out


def pins(path: Path = CONSTRAINTS) -> dict[str, Version]:
    """Constraint (canonical name) -> its ``==`` version."""
    out = {}
    for line in path.read_text().splitlines():
        line = line.split("#", 1)[0].strip()
        if line:
            name, _, version = line.partition("==")
            out[canonicalize_name(name)] = Version(version)
    return out


def problems(installed: bool = False) -> list[str]:
    """One sentence per mismatch (none: the constraints are the floors)."""
    want, have = floors(), pins()
    out = []
    for name, floor in sorted(want.items()):
        if floor is None:
            out.append(f"{name}: pyproject.toml gives it no >= floor")
        elif name not in have:
            out.append(f"{name}: no line in {CONSTRAINTS.name} (expected {name}=={floor})")
        elif have[name] != floor:
            out.append(f"{name}: {CONSTRAINTS.name} pins {have[name]}, pyproject.toml's "
                       f"floor is {floor}")
    out += [f"{name}: pinned in {CONSTRAINTS.name} but not a direct dependency"
            for name in sorted(set(have) - set(want))]
    if installed:
        for name, version in sorted(have.items()):
            try:
                got = Version(metadata.version(name))
            except metadata.PackageNotFoundError:
                out.append(f"{name}: not installed (expected {version})")
                continue
            if got != version:
                out.append(f"{name}: {got} installed, the floor is {version}")
    return out


def main(argv: list[str]) -> int:
    found = problems(installed="--installed" in argv)
    for line in found:
        print(f"check-floors: {line}", file=sys.stderr)
    if not found:
        print(f"check-floors: {len(pins())} floors match"
              + (" and are installed" if "--installed" in argv else ""))
    return 1 if found else 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
