"""Where a source checkout keeps its files (the package lives in ``src/vision_rc/``).

One place for the lookup, so that moving a module does not silently move the path.
"""

from __future__ import annotations

from pathlib import Path

__all__ = ["CHECKOUT", "CHECKOUT_LAUNCH_FILE", "DEFAULT_CELL_FILE"]

#: the root of a source checkout: the folder holding ``src/``, ``calib/`` and ``services/``
CHECKOUT = Path(__file__).resolve().parents[3]
#: the cell description of a checkout (``calib/cell.toml``)
DEFAULT_CELL_FILE = CHECKOUT / "calib" / "cell.toml"
#: the main job's launch file of a checkout (``services/cell.toml``)
CHECKOUT_LAUNCH_FILE = CHECKOUT / "services" / "cell.toml"
