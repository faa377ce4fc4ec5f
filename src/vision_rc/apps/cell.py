"""``vision-rc cell``: set up and check a cell of your own robot.

``vision-rc cell init DIR --urdf PATH --flange LINK [--home q1,q2,...] [--path FILE]``
writes a complete cell folder for a fixed-base serial arm with 6 or 7 revolute joints
(other joints, a gripper's fingers, are held fixed): ``cell.toml``, the calib files,
``sim_truth.yaml`` with the checkout's deliberate errors, ``launch.toml`` for
``vision-rc launch`` and ``placement.json`` (:mod:`vision_rc.cellsetup.init`). Then::

    vision-rc run --space joint --config DIR/cell.toml --cycles 6
    vision-rc launch DIR/launch.toml --cycles 5

Subcommands are listed in :data:`SUBCOMMANDS`; ``check`` (per via-point: IK, margins,
speeds, what the camera sees, a verdict) is added there as
``"check": (<module with main(argv) -> int>, <help>)``.
"""

from __future__ import annotations

import argparse
import importlib
import math
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from vision_rc.errors import ConfigError

__all__ = ["SUBCOMMANDS", "main", "main_init"]


def _home(text: str) -> np.ndarray:
    try:
        values = [float(v) for v in text.replace(" ", "").split(",") if v]
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"--home takes joint angles in rad separated by "
                                         f"commas (q1,q2,...), got {text!r}") from exc
    if not values or not all(math.isfinite(v) for v in values):
        raise argparse.ArgumentTypeError(f"--home needs finite joint angles, got {text!r}")
    return np.array(values)


def _init_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="vision-rc cell init",
        description="Write a cell folder for a robot description: task, marker and camera "
                    "placed where this robot reaches and sees the path comfortably.")
    p.add_argument("folder", type=Path, metavar="DIR", help="the cell folder to write")
    p.add_argument("--urdf", type=Path, required=True, help="the robot's URDF")
    p.add_argument("--flange", required=True, metavar="LINK",
                   help="the link the marker is mounted on (e.g. tool0, panda_hand_tcp)")
    p.add_argument("--home", type=_home, default=None, metavar="q1,q2,...",
                   help="where the robot starts and IK seeds from (rad); default: the "
                        "placement's centre pose")
    p.add_argument("--path", type=Path, default=None, metavar="FILE",
                   help="a path file (CSV, header x,y,z,rx,ry,rz, task frame); default "
                        "the Fig. 15 curve")
    p.add_argument("--seed", type=int, default=0, help="seed of the placement search")
    p.add_argument("--force", action="store_true", help="overwrite a cell in DIR")
    return p


def main_init(argv: Sequence[str] | None = None) -> int:
    """``vision-rc cell init``: exit 0 with the folder written, 2 with the reason not."""
    from vision_rc.cellsetup.init import init_cell
    from vision_rc.cellsetup.placement import PlacementOptions

    args = _init_parser().parse_args(argv)
    try:
        done = init_cell(args.folder, args.urdf, args.flange, home=args.home,
                         path_file=args.path, options=PlacementOptions(seed=args.seed),
                         force=args.force)
    except ConfigError as exc:
        print(f"vision-rc cell init: {exc}", file=sys.stderr)
        return 2
    pl = done.placement
    for change in done.urdf.changes:
        print(f"urdf: {change}")
    print(f"arm joints: {', '.join(done.urdf.chain.joints)}")
    print(f"home: {np.round(pl.home, 4).tolist()}")
    print(f"task origin (base frame): {np.round(pl.base_T_task[:3, 3], 3).tolist()} m; camera "
          f"{np.round(pl.base_T_camera[:3, 3], 3).tolist()} m")
    print(f"worst via-point: conditioning {pl.worst_conditioning:.3f}, joint limit margin "
          f"{pl.worst_limit_margin_rad:.3f} rad, view angle "
          f"{max(v.view_angle_deg for v in pl.vias):.1f} deg, marker "
          f"{min(v.side_px for v in pl.vias):.0f} px at "
          f"{min(v.distance_m for v in pl.vias):.3f}-{max(v.distance_m for v in pl.vias):.3f} m")
    print(f"wrote {done.folder}: {', '.join(sorted(f.name for f in done.files))}")
    print(f"next: vision-rc run --space joint --config {done.cell_file} --cycles 6")
    print(f"      vision-rc launch {done.launch_file} --cycles 5")
    return 0


#: ``vision-rc cell SUB``: (module, attribute with ``(argv) -> int``, one-line help)
SUBCOMMANDS: dict[str, tuple[str, str, str]] = {
    "init": ("vision_rc.apps.cell", "main_init", "write a cell folder for a robot description"),
    "check": ("vision_rc.apps.preflight", "main_check",
              "per via-point: reach, margins, speeds, what the camera sees; a verdict"),
}


def _usage() -> str:
    width = max(len(n) for n in SUBCOMMANDS)
    lines = ["usage: vision-rc cell SUBCOMMAND [ARGS...]", "", "subcommands:"]
    lines += [f"  {n:<{width}}  {h}" for n, (_, _, h) in SUBCOMMANDS.items()]
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    if not args or args[0] in {"-h", "--help"}:
        print(_usage())
        return 0 if args else 2
    if args[0] not in SUBCOMMANDS:
        print(f"vision-rc cell: unknown subcommand {args[0]!r}; expected one of "
              f"{', '.join(SUBCOMMANDS)}", file=sys.stderr)
        return 2
    module, attr, _ = SUBCOMMANDS[args[0]]
    run: Callable[[Sequence[str]], int] = getattr(importlib.import_module(module), attr)
    return run(args[1:])


if __name__ == "__main__":
    raise SystemExit(main())
