"""The simulator's truth (``calib/sim_truth.yaml``): what the sim knows and nobody else.

The true ``base_T_camera`` and ``flange_T_marker``, the joint placement errors, the
payload, the drive and what makes the robot not perfectly repeatable
(:class:`RepeatabilityConfig`). Only :mod:`vision_rc.sim` and scoring code read it, never the
tracker or the rc.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from vision_rc.config.calib import transform_from_mapping
from vision_rc.config.validate import check_fields, finite_vector, read_yaml
from vision_rc.errors import ConfigError

__all__ = [
    "DriveConfig",
    "JointPlacementConfig",
    "PayloadConfig",
    "RepeatabilityConfig",
    "SimTruth",
    "load_sim_truth",
]

#: the sim truth's robot errors: beyond these they are unit slips, not errors
_MAX_PLACEMENT_M = 0.05
_MAX_PLACEMENT_RAD = math.radians(10.0)
_MAX_PAYLOAD_KG = 100.0
#: the repeatability effects' sizes: beyond these they are unit slips or a broken robot
_MAX_FRICTION_RAD = math.radians(0.1)  # Coulomb level, as the position loop's error
_MAX_BACKLASH_RAD = math.radians(0.1)
_MAX_THERMAL_M = 0.005


# ------------------------------------------------------------------ the sim's truth


@dataclass(frozen=True)
class JointPlacementConfig:
    """Joint placement errors of the true robot: each revolute joint's origin moves by
    ``position_m`` in a random direction and turns by ``rotation_rad`` about a random
    axis, drawn from ``seed``."""

    position_m: float = 0.001
    rotation_rad: float = math.radians(0.1)
    seed: int = 0


@dataclass(frozen=True)
class PayloadConfig:
    """A rigid payload on the flange of the true robot only (paper: a 3 kg hand)."""

    mass_kg: float = 3.0
    com_m: tuple[float, float, float] = (0.08, 0.0, 0.0)  #: in the flange frame
    inertia_kg_m2: tuple[float, float, float] = (0.006, 0.01, 0.01)  #: principal, at the CoM


@dataclass(frozen=True)
class DriveConfig:
    """The robot's own joint controller and drive train (nobody may change it).

    Per joint: a motor with reflected inertia ``B = motor_inertia_ratio * M_jj +
    motor_inertia_min_kg_m2`` (``M_jj`` the link-side mass-matrix diagonal at the home
    configuration), an elastic transmission of stiffness ``K = (2 pi transmission_hz)^2
    / (M^-1)_jj`` and damping ratio ``transmission_damping_ratio``, and a
    decentralised PID on the motor-side position tuned to ``bandwidth_hz`` with
    ``damping_ratio`` on ``B + M_jj`` (integral time ``integral_time_s``, 0 = none), no
    gravity compensation, torque limited to ``torque_limit_scale`` times the URDF effort.
    """

    bandwidth_hz: float = 8.0
    damping_ratio: float = 0.9
    integral_time_s: float = 0.0
    motor_inertia_ratio: float = 1.0
    motor_inertia_min_kg_m2: float = 0.2
    transmission_hz: float = 25.0
    transmission_damping_ratio: float = 0.05
    torque_limit_scale: float = 1.0


@dataclass(frozen=True)
class RepeatabilityConfig:
    """What makes the true robot not perfectly repeatable (ISO 9283 pose repeatability).

    Per joint, on the motor side (:mod:`vision_rc.sim.drive`):

    * Coulomb friction of level ``Kp friction_rad`` (N m: the friction expressed as the
      position error it leaves the drive's position loop, ``Kp`` the drive's gain), the
      level scaled by ``1 + v(t)`` where ``v`` is a slow random walk (Ornstein-Uhlenbeck:
      standard deviation ``friction_variation``, correlation time ``friction_time_s``),
      one per joint -- lubricant temperature and load history;
    * backlash: a dead band of total width ``backlash_rad`` in the transmission, in which
      the gear is ``backlash_stiffness_ratio`` times as stiff (the lost-motion region of a
      gear's torsional stiffness curve), then its full stiffness.

    And one link: the longest one (the largest joint-origin offset of the URDF) grows by
    ``thermal_drift_m (1 - exp(-t / thermal_time_s))`` from the start of the run (a
    first-order warm-up); everything beyond it moves with it along the link.

    The draws come from the run's seed (the cell's generator): the same seed, the same
    numbers. The defaults give the simulated arm6 (6 kg class) an ISO 9283 pose
    repeatability RP of about 0.03 mm (``benchmarks/bench_repeatability.py``), the figure
    the manufacturer's data sheet of a 6 kg payload industrial arm of this size gives
    (KUKA KR 6 R900 sixx, KR AGILUS: pose repeatability +-0.03 mm, ISO 9283); the
    paper's Comau Smart5 Six (6 kg) is rated 0.05 mm (paper section IV-B). ``None`` in
    the truth file (``repeatability: null``) turns every effect off: the robot then
    repeats each cycle exactly (only the encoder quantisation differs).
    """

    friction_rad: float = 7e-5
    friction_variation: float = 0.15
    friction_time_s: float = 2.0
    backlash_rad: float = 2e-5
    backlash_stiffness_ratio: float = 0.3
    thermal_drift_m: float = 5e-5
    thermal_time_s: float = 600.0


def _check_repeatability(rep: RepeatabilityConfig, where: str) -> None:
    """Sizes of the repeatability effects: within physical ranges, else a unit slip."""
    w = f"{where} repeatability"
    checks = (
        ("friction_rad", rep.friction_rad, 0.0, _MAX_FRICTION_RAD,
         "the friction as the position error it leaves the drive, in rad (1e-4 is 0.0057 "
         "deg)"),
        ("friction_variation", rep.friction_variation, 0.0, 1.0,
         "the relative standard deviation of the friction level (15 % is 0.15)"),
        ("backlash_rad", rep.backlash_rad, 0.0, _MAX_BACKLASH_RAD,
         "in rad (1 arcmin is 2.9e-4)"),
        ("backlash_stiffness_ratio", rep.backlash_stiffness_ratio, 1e-3, 1.0,
         "the gear's stiffness inside the dead band as a share of its full stiffness"),
        ("thermal_drift_m", rep.thermal_drift_m, 0.0, _MAX_THERMAL_M,
         "in metres (0.05 mm is 5e-5)"),
    )
    for name, value, lo, hi, hint in checks:
        if not lo <= value <= hi:
            raise ConfigError(f"{w}: {name} = {value:g} must be in {lo:g}..{hi:g}; {hint}")
    for name, value in (("friction_time_s", rep.friction_time_s),
                        ("thermal_time_s", rep.thermal_time_s)):
        if not value > 0:
            raise ConfigError(f"{w}: {name} = {value:g} must be > 0 s (a time constant)")


@dataclass(frozen=True)
class SimTruth:
    """What the simulated cell knows and the rest of the system does not."""

    path: Path | None
    base_T_camera: NDArray[np.float64]
    flange_T_marker: NDArray[np.float64]
    joint_placement: JointPlacementConfig = field(default_factory=JointPlacementConfig)
    payload: PayloadConfig | None = field(default_factory=PayloadConfig)
    drive: DriveConfig = field(default_factory=DriveConfig)
    gravity: float = 9.81
    #: None: a perfectly repeatable robot
    repeatability: RepeatabilityConfig | None = field(default_factory=RepeatabilityConfig)


def _dataclass_from(cls: type, data: Any, where: str) -> Any:
    """``cls(**data)`` with each field checked against the kind of its default.

    A tuple default takes a list of as many finite numbers, an int default a whole
    number, a float default any finite number.
    """
    if data is None:
        return cls()
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: must be a mapping of {cls.__name__} fields, got "
                          f"{data!r}")
    defaults = {f.name: getattr(cls(), f.name) for f in fields(cls)}
    check_fields(data, defaults, where, f"{cls.__name__} takes {', '.join(defaults)}")
    kwargs: dict[str, Any] = {}
    for key, value in data.items():
        default = defaults[key]
        if isinstance(default, tuple):
            if not isinstance(value, list):
                raise ConfigError(f"{where}: field {key!r} must be a list of {len(default)} "
                                  f"numbers, got {value!r}")
            arr = finite_vector(value, len(default), where, key)
            kwargs[key] = tuple(float(x) for x in arr)
        elif isinstance(default, int) and not isinstance(default, bool):
            if isinstance(value, bool) or not isinstance(value, int):
                raise ConfigError(f"{where}: field {key!r} must be a whole number, got "
                                  f"{value!r}")
            kwargs[key] = value
        elif isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{where}: field {key!r} must be a number, got {value!r}")
        else:
            if not math.isfinite(value):
                raise ConfigError(f"{where}: field {key!r} must be finite, got {value!r}")
            kwargs[key] = float(value)
    return cls(**kwargs)


def load_sim_truth(path: str | Path) -> SimTruth:
    """Load the simulator's truth file (``calib/sim_truth.yaml``)."""
    p = Path(path)
    data = read_yaml(p)
    where = str(p)
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: expected a mapping")
    known = ("base_T_camera", "drive", "flange_T_marker", "gravity", "joint_placement",
             "payload", "repeatability")
    check_fields(data, known, where, f"the sim truth has {', '.join(known)}")
    for key in ("base_T_camera", "flange_T_marker"):
        if key not in data:
            raise ConfigError(f"{where}: missing field {key!r} (the true transform)")
    base_T_camera = transform_from_mapping(data["base_T_camera"], f"{where} base_T_camera",
                                           "base", "camera")
    flange_T_marker = transform_from_mapping(data["flange_T_marker"],
                                             f"{where} flange_T_marker", "flange", "marker")
    placement = _dataclass_from(JointPlacementConfig, data.get("joint_placement"),
                                f"{where} joint_placement")
    payload = (None if data.get("payload", {}) is None
               else _dataclass_from(PayloadConfig, data.get("payload"), f"{where} payload"))
    drive = _dataclass_from(DriveConfig, data.get("drive"), f"{where} drive")
    repeatability = (None if "repeatability" in data and data["repeatability"] is None
                     else _dataclass_from(RepeatabilityConfig, data.get("repeatability"),
                                          f"{where} repeatability"))
    if repeatability is not None:
        _check_repeatability(repeatability, where)
    if payload is not None and (payload.mass_kg < 0 or len(payload.com_m) != 3
                                or len(payload.inertia_kg_m2) != 3):
        raise ConfigError(f"{where} payload: need mass_kg >= 0, com_m [x, y, z] and "
                          "inertia_kg_m2 [ixx, iyy, izz]")
    if payload is not None and float(np.linalg.norm(payload.com_m)) > 2.0:
        raise ConfigError(f"{where} payload: com_m {list(payload.com_m)} is more than 2 m from "
                          "the flange; com_m is in metres -- if these are millimetres write "
                          f"{[x / 1000.0 for x in payload.com_m]}")
    if drive.bandwidth_hz <= 0 or drive.transmission_hz <= 0 or drive.damping_ratio <= 0:
        raise ConfigError(f"{where} drive: bandwidth_hz, transmission_hz and damping_ratio "
                          "must be > 0")
    if not 0 <= placement.position_m <= _MAX_PLACEMENT_M:
        raise ConfigError(f"{where} joint_placement: position_m = {placement.position_m:g} must "
                          f"be in 0..{_MAX_PLACEMENT_M:g} m (a joint origin error); position_m "
                          f"is in metres -- 1 mm is 0.001")
    if not 0 <= placement.rotation_rad <= _MAX_PLACEMENT_RAD:
        raise ConfigError(f"{where} joint_placement: rotation_rad = {placement.rotation_rad:g} "
                          f"must be in 0..{_MAX_PLACEMENT_RAD:.3g} rad; rotation_rad is in rad "
                          f"-- if this is degrees write {math.radians(placement.rotation_rad):.6g}")
    if isinstance(placement.seed, bool) or not isinstance(placement.seed, int):
        raise ConfigError(f"{where} joint_placement: seed must be an integer, got "
                          f"{placement.seed!r}")
    if payload is not None and not payload.mass_kg <= _MAX_PAYLOAD_KG:
        raise ConfigError(f"{where} payload: mass_kg = {payload.mass_kg:g} is more than "
                          f"{_MAX_PAYLOAD_KG:g} kg; mass_kg is in kilograms (3 kg is 3.0)")
    gravity = data.get("gravity", 9.81)
    if isinstance(gravity, bool) or not isinstance(gravity, (int, float)):
        raise ConfigError(f"{where}: gravity must be a number (m/s^2), got {gravity!r}")
    if not (math.isfinite(gravity) and 0 <= gravity <= 20):
        raise ConfigError(f"{where}: gravity = {gravity} must be the magnitude in m/s^2 "
                          "(0..20, 9.81 on Earth; the sim points it along -z)")
    return SimTruth(path=p, base_T_camera=base_T_camera, flange_T_marker=flange_T_marker,
                    joint_placement=placement, payload=payload, drive=drive,
                    gravity=float(gravity), repeatability=repeatability)


