"""Checks before a cell starts: every file it will read, and the learning gain.

:func:`check_cell` loads the cell file and every file it names with the loader the
services use (transforms with their frame names, the camera intrinsics, the marker, the
URDF and its home pose, optionally the sim's truth) and raises one
:class:`~vision_rc.errors.ConfigError` listing every problem, each naming its file, its
field and what would be right -- so a broken calibration is refused before any process
starts, not found one service at a time. :func:`check_launch_file` does the same for a
launch file (``services/cell.toml``) with its overrides applied.

:func:`check_kp` (from :mod:`vision_rc.config.stability`) checks a learning gain against a robot's
recorded loop: the :func:`~vision_rc.core.stability.stability_report` of two or more cycles run
on it. Without one the cell file only knows the nominal range ``0 < kp < 2`` (an ideal
loop ``H G = 1``); a new robot's lag or resonance lowers the bound, and only its
recorded cycles say by how much.

``vision-rc cell check CELL.toml [--json]`` (:func:`main_check`) runs these file checks
and then :func:`vision_rc.cellsetup.check.check_cell_usable` on every via-point (reach,
joint-limit margin, manipulability, joint speeds and accelerations at ``T``, what the
camera sees), printing a table and a verdict (or, with ``--json``, one object with a list
entry per via-point): exit 0 when every via-point is usable, 1 with what to change for
each failure, 2 when a file does not load. ``vision-rc launch`` runs the same check
(:func:`check_before_start`) before it starts any service.

Command line (exit 0 when everything passes, 2 with the problems on stderr)::

    python -m vision_rc.apps.preflight services/cell.toml            # launch file
    python -m vision_rc.apps.preflight calib/cell.toml --truth       # cell file + sim truth
    python -m vision_rc.apps.preflight calib/cell.toml --kp-max 1.3  # kp against a measured bound
    python -m vision_rc.apps.preflight calib/cell.toml --stability robot-stability.json
"""

from __future__ import annotations

import argparse
import functools
import json
import sys
import tomllib
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from vision_rc.apps.cli import describe
from vision_rc.config.calib import load_transform
from vision_rc.config.cell import CellConfig, load_cell_config, validate_cell_config
from vision_rc.config.stability import check_kp, load_stability_report
from vision_rc.errors import ConfigError, VisionRCError
from vision_rc.sim.truth import load_sim_truth

if TYPE_CHECKING:
    from vision_rc.cellsetup.check import CellCheck
    from vision_rc.config.launch import LaunchFile

__all__ = ["check_before_start", "check_cell", "check_kp", "check_launch_file", "main",
           "main_check"]

def _collect(problems: list[str], path: Path, check: Callable[[], Any]) -> Any:
    """Run one file's check; a refusal (or a loader's crash on it) becomes a problem line."""
    try:
        return check()
    except ConfigError as exc:
        problems.append(str(exc) if str(path) in str(exc) else f"{path}: {exc}")
    except Exception as exc:  # any loader's crash on bad input is a refusal too
        problems.append(f"{path}: the loader failed on this file with {type(exc).__name__}: "
                        f"{exc} (it did not say which field; compare the file with the one "
                        f"in the checkout's calib/)")
    return None


def _check_camera(path: Path) -> None:
    from vision_rc.vision.intrinsics import load_camera

    load_camera(path)  # the loader refuses what cannot be right, naming field and fix


def _check_marker(path: Path) -> None:
    from vision_rc.vision.markers import MarkerSpec

    MarkerSpec.from_yaml(path).aruco_dictionary()  # readable, and the dictionary holds the id


def _check_robot(cfg: CellConfig) -> None:
    from vision_rc.kinematics.model import RobotModel

    model = RobotModel(cfg.urdf, cfg.flange_link)
    if cfg.home is None:
        return
    home = np.asarray(cfg.home, dtype=float)
    where = f"{cfg.path} [robot] home"
    if home.shape != (model.nq,):
        raise ConfigError(f"{where}: {home.size} joint angles, but {cfg.urdf.name} has "
                          f"{model.nq} joints ({', '.join(model.joint_names)}); give {model.nq}")
    lo, hi = model.limits.lower, model.limits.upper
    bad = np.flatnonzero((home < lo) | (home > hi))
    if bad.size:
        j = int(bad[0])
        raise ConfigError(f"{where}: joint {model.joint_names[j]!r} = {home[j]:g} rad is "
                          f"outside its URDF limits [{lo[j]:g}, {hi[j]:g}] rad")


def check_cell(cell: str | Path | CellConfig, *, truth: bool = False) -> CellConfig:
    """Load a cell file and every file it names; raise one ConfigError with every problem.

    ``truth`` also checks the sim's truth file (only the sim host needs it).
    """
    problems: list[str] = []
    if isinstance(cell, CellConfig):
        cfg = cell
        _collect(problems, cfg.path, lambda: validate_cell_config(cfg))
    else:
        cfg = load_cell_config(cell)  # a broken cell file: nothing else can be located
    for path, parent, child in ((cfg.base_T_camera, "base", "camera"),
                                (cfg.camera_T_task, "camera", "task"),
                                (cfg.flange_T_marker, "flange", "marker")):
        _collect(problems, path, functools.partial(load_transform, path, parent, child))
    _collect(problems, cfg.camera_info, lambda: _check_camera(cfg.camera_info))
    _collect(problems, cfg.marker, lambda: _check_marker(cfg.marker))
    _collect(problems, cfg.path, lambda: _check_robot(cfg))
    if truth:
        _collect(problems, cfg.sim_truth, lambda: load_sim_truth(cfg.sim_truth))
    if problems:
        raise ConfigError(f"{cfg.path}: {len(problems)} problem(s) before start:\n"
                          + "\n".join(f"  - {p}" for p in problems))
    return cfg


def check_launch_file(path: str | Path, *, truth: bool = False) -> CellConfig:
    """:func:`check_cell` on a launch file's cell config with its overrides applied."""
    from vision_rc.config.launch import load_launch_file

    return check_cell(load_launch_file(path).cell_config, truth=truth)  # validated there


def _is_launch_file(path: Path) -> bool:
    try:
        data = tomllib.loads(path.read_text())
    except (OSError, tomllib.TOMLDecodeError):
        return False  # let the cell loader word the error
    return isinstance(data.get("cell"), dict)


def check_before_start(launch: LaunchFile) -> CellCheck:
    """The files of a launch file's cell (:func:`check_cell`, raising ConfigError) and then
    every via-point (:func:`~vision_rc.cellsetup.check.check_cell_usable`) with the launch
    file's overrides, acceleration limits and scale."""
    from vision_rc.cellsetup.check import check_cell_usable

    cfg = check_cell(launch.cell_config)
    return check_cell_usable(cfg, acceleration_limit=launch.safety.joint_acceleration_limit,
                             scale=launch.scale, lead_in_s=launch.lead_in_s,
                             warm_up_s=launch.warm_up_s)


def main_check(argv: Sequence[str] | None = None) -> int:
    """``vision-rc cell check``: 0 every via-point usable, 1 not (with the fixes), 2 a file
    does not load."""
    from vision_rc.cellsetup.check import check_cell_usable
    from vision_rc.config.launch import load_launch_file

    parser = argparse.ArgumentParser(
        prog="vision-rc cell check",
        description="Per via-point of a cell: does IK reach it (margin to the joint limits), "
                    "manipulability, the joint speeds and accelerations the path needs at T, "
                    "whether the camera sees the marker; a verdict and what to change. Exit 0 "
                    "when every via-point is usable, 1 when not, 2 when a file does not load.")
    parser.add_argument("cell", type=Path, metavar="CELL.toml",
                        help="a cell file (calib/cell.toml) or a launch file (its cell with "
                             "the launch file's T, n, acceleration limits and scale)")
    parser.add_argument("--json", action="store_true",
                        help="print one JSON object (a list entry per via-point)")
    args = parser.parse_args(argv)
    try:
        if _is_launch_file(args.cell):
            result = check_before_start(load_launch_file(args.cell))
        else:
            result = check_cell_usable(check_cell(args.cell))
    except VisionRCError as exc:
        print(f"vision-rc cell check: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(result.to_json(), indent=1))
    else:
        print(result.text())
    return 0 if result.usable else 1


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m vision_rc.apps.preflight",
                                     description=describe(__doc__))
    parser.add_argument("files", nargs="+", type=Path,
                        help="cell files (calib/cell.toml) or launch files (services/cell.toml)")
    parser.add_argument("--truth", action="store_true", help="also check the sim truth file")
    parser.add_argument("--kp-max", type=float,
                        help="the robot's measured kp_max (stability_report); kp must be below")
    parser.add_argument("--stability", type=Path, metavar="REPORT.json",
                        help="the robot's recorded stability report "
                             "(vision_rc.config.stability.save_stability_report); "
                             "kp must be inside it")
    args = parser.parse_args(argv)
    failed = False
    for path in args.files:
        try:
            cfg = (check_launch_file(path, truth=args.truth) if _is_launch_file(path)
                   else check_cell(path, truth=args.truth))
            line = f"{path}: ok (n={cfg.n}, T={cfg.T:g} s, Ts={cfg.Ts:g} s, N={cfg.N}, " \
                   f"degree {cfg.degree}, kp={cfg.kp:g})"
            if args.kp_max is not None:
                factor = check_kp(cfg.kp, args.kp_max, str(path))
                line += f"; kp/kp_max = {factor:.3f}"
            if args.stability is not None:
                recorded = load_stability_report(args.stability)
                recorded.check_matches(cfg, f"{path} against {args.stability}")
                factor = check_kp(cfg.kp, recorded, f"{path} against {args.stability}")
                line += f"; predicted error factor {factor:.3f} per cycle"
            print(line)
        except ConfigError as exc:
            print(exc, file=sys.stderr)
            failed = True
    return 2 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
