"""The workspace ``rc`` service: 6-D control points, generator and IK at Ts, on zenoh.

The package, by concept: :mod:`~vision_rc.services.rc.intake` (errors in: take, fill,
interpolate, give up; one :class:`~vision_rc.services.rc.state.CycleStats` per cycle),
:mod:`~vision_rc.services.rc.stream` (setpoints out: lead-in, chunks, IK, bounds, stop),
:mod:`~vision_rc.services.rc.reentry` (after an underrun),
:mod:`~vision_rc.services.rc.safety` and :mod:`~vision_rc.services.rc.gate` (the safety
layer), all in :class:`~vision_rc.services.rc.workspace.WorkspaceRC`, driven by
:class:`~vision_rc.services.rc.loop.RcLoop` (one ``step()`` per control point).

The learning loop of the paper's Scenario B (Fig. 22) around :mod:`vision_rc.core`:

- control points are 6-D in the base frame: position and the rotation vector of
  ``R R0^T`` relative to the fixed nominal orientation ``R0``; the via-points are the
  task via-points seen through the *nominal* calibration (docs/architecture.md §3);
- :class:`~vision_rc.core.BSplineGenerator` turns one control point per knot into ``N``
  pose samples, :class:`~vision_rc.kinematics.StreamingIK` turns them into joint
  setpoints at ``Ts`` (through the nominal ``flange_T_marker``), and each knot span goes
  to the sim as one ``robot/setpoints`` chunk, ahead of time;
- errors from ``tracker/error`` are keyed by ``(cycle, via index)`` and fed to
  :meth:`~vision_rc.core.BSplineRC.observe` (eq. 20 on the knot stream, ``seam =
  "continuous"``), ``Kp = kp I6``; a refused measurement (the tracker's ``accepted =
  False``) or one that never came is left out, never a zero error; bad input (does not
  decode, wrong stamp, repeated, out of range, late) is refused and counted by reason.

Safety (the launch file's ``[rc]`` fields, :class:`~vision_rc.config.launch.RcSafety`):

- every control point handed out stays within ``max_deviation_m`` / ``max_deviation_deg``
  of its nominal value (:class:`~vision_rc.core.DeviationLimit`; a bounded point is
  written back, so the learning does not wind up beyond the bound);
- every setpoint chunk is checked against the joint position, velocity and acceleration
  limits (URDF; acceleration: ``joint_acceleration_limit`` or the URDF effort over the
  joint's own inertia at home) and an IK that cannot reach a pose raises
  ``UnreachableError``: either way that chunk is not sent; from the last safe setpoint
  every joint brakes at half its acceleration limit and then holds (a latched fault:
  ``health = "fault:..."`` (:class:`~vision_rc.wire.status.Health`) on ``rc/status`` and
  in the log) and learning stops;
- the divergence guard (:class:`~vision_rc.core.DivergenceGuard`): when the RMS of the
  measured via-point errors of a cycle grows ``divergence_patience`` cycles running
  (growth below ``divergence_floor_m`` does not count), learning freezes and the control
  points of the best cycle come back;
- the outlier gate (:class:`~vision_rc.services.rc.gate.OutlierGate`, the persistence
  rule of :class:`~vision_rc.core.StepDetector`): an error that jumps
  against what the last trusted error of its via-point and the control-point change since
  predict is held back, never used; ``step_persist`` aligned jumps in a row are a lasting
  step (a bumped camera), reported and then accepted as the new level.

Every ``rc/status`` says in ``message`` (JSON) which ``(cycle, via)`` errors went into
the update since the previous status (``used``), which were held back (``held``) or came
while learning was off (``ignored``), and any event (a bound hit, a step, a fault, the
guard). Learned control points (paper §V): ``save_learned`` writes the last cycle's
control points at the end of a run; ``learned`` starts from a saved file (checked
against this path) and ``learning = false`` applies them without adaptation (also
``--learned PATH --no-learning --save-learned PATH``).

Before the first cycle a lead-in of ``lead_in_knots`` knots moves the robot from home
to the start of the path (a quintic joint motion within 80 % of the velocity limits that
arrives with the path's own velocity and acceleration, so the setpoints have no velocity
step), and ``warm_up_knots`` knots of the nominal cycle's last control points put
it on the path, so cycle 0 is measured after the start-up transient has died out.

Lockstep: before handing out cyclic control point ``j`` the rc waits (up to
``error_timeout_s``) for the errors of stream knots up to ``j - n + r`` -- the last ones
eq. (20) needs for it -- so it runs ``n - r - m`` knots ahead of the measurements and the
run is deterministic. Realtime: it keeps ``lookahead`` knots ahead of the sim's progress
(``sim/status``) and uses whatever errors have arrived.
"""

from __future__ import annotations

import argparse
import dataclasses
import threading
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from vision_rc.config.launch import LaunchFile
from vision_rc.services.base import add_secret_arguments, base_parser, run_secret, serve
from vision_rc.services.rc.gate import OutlierGate
from vision_rc.services.rc.limits import SetpointLimits
from vision_rc.services.rc.loop import RcLoop
from vision_rc.services.rc.state import CycleStats
from vision_rc.services.rc.stream import LEAD_IN_SPEED
from vision_rc.services.rc.workspace import WorkspaceRC
from vision_rc.wire.auth import RunSecret
from vision_rc.wire.transport import Transport

__all__ = ["LEAD_IN_SPEED", "CycleStats", "OutlierGate", "RcLoop", "SetpointLimits",
           "WorkspaceRC", "main", "run"]


def run(launch: LaunchFile, transport: Transport, stop: threading.Event, *,
        lookahead: int = 2, learned: Path | None = None, learning: bool | None = None,
        save: Path | None = None, secret: RunSecret | None = None) -> int:
    """The service loop; ``learned``, ``learning`` and ``save`` override the launch
    file's ``[rc] learned``, ``learning`` and ``save_learned``; with ``secret`` every
    chunk is signed (None: unsigned, as ``--insecure`` and the in-memory cell)."""
    changes: dict[str, Any] = {}
    if learned is not None:
        changes["learned"] = learned
    if learning is not None:
        changes["learning"] = learning
    if save is not None:
        changes["save_learned"] = save
    if changes:
        launch = dataclasses.replace(launch, safety=dataclasses.replace(launch.safety,
                                                                        **changes))
    loop = RcLoop(launch, transport, stop, lookahead=lookahead, secret=secret)
    if not loop.open():
        return 0
    loop.begin()
    while not stop.is_set() and loop.step():
        pass
    loop.finish()
    return 0


def _options(args: argparse.Namespace) -> dict[str, Any]:
    return {"lookahead": args.lookahead, "learned": args.learned,
            "learning": False if args.no_learning else None, "save": args.save_learned,
            "secret": run_secret(args, "rc")}


def main(argv: Sequence[str] | None = None) -> int:
    parser = base_parser("rc", __doc__.splitlines()[0] if __doc__ else "rc")
    add_secret_arguments(parser)
    parser.add_argument("--lookahead", type=int, default=2,
                        help="realtime: knots of setpoints kept ahead of the sim")
    parser.add_argument("--learned", type=Path, metavar="PATH",
                        help="start from these learned control points (checked against the "
                             "path)")
    parser.add_argument("--no-learning", action="store_true",
                        help="apply the control points as they are, never update them")
    parser.add_argument("--save-learned", type=Path, metavar="PATH",
                        help="save the last cycle's control points here at the end")
    return serve("rc", argv, parser, run, _options)
