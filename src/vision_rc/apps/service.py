"""``vision-rc service NAME [ARGS...]``: run one service of the cell in this process."""

from __future__ import annotations

import importlib
import sys
from collections.abc import Sequence

from vision_rc.services import SERVICES

__all__ = ["main"]


def main(argv: Sequence[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    if not args or args[0] in {"-h", "--help"}:
        print("usage: vision-rc service NAME [ARGS...]\n\nservices: " + ", ".join(SERVICES)
              + "\n\nvision-rc service NAME --help shows the options of one service.")
        return 0 if args else 2
    name, rest = args[0], args[1:]
    if name not in SERVICES:
        print(f"vision-rc service: unknown service {name!r}; expected one of "
              f"{', '.join(SERVICES)}", file=sys.stderr)
        return 2
    code: int = importlib.import_module(SERVICES[name]).main(rest)
    return code


if __name__ == "__main__":
    raise SystemExit(main())
