"""Loading and validating the files in ``calib/``: transforms and the cell configuration.

Transform YAML layout (one rigid transform ``parent_T_child`` per file)::

    parent: base
    child: camera
    translation_m: [x, y, z]
    quaternion_xyzw: [x, y, z, w]

The cell configuration is TOML (``calib/cell.toml``): which URDF, which link is the
flange, where the robot starts, the controller rate, the scenario and the other calib
files (paths relative to the TOML file). The simulator's truth (``calib/sim_truth.yaml``)
is loaded by :func:`load_sim_truth`; only :mod:`vision_rc.sim` and scoring code call it,
never the tracker or the rc.

Every error is a :class:`~vision_rc.errors.ConfigError` naming the file, the field and
what would be right. Beyond types and shapes the loaders refuse what is almost surely a
slip of units (a translation of kilometres written in millimetres, ``Ts = 1`` meant as
1 ms, a joint angle beyond a turn written in degrees), fields they do not know (a typo
would otherwise fall back to a default silently), a knot span that is not a whole
number of controller periods, and a learning gain outside the nominal stable range
``0 < kp < 2`` (eq. 19 with the ideal loop ``H G = 1``). A gain for a particular robot
is checked against its measured :func:`~vision_rc.core.rc.stability_report` by
:func:`check_kp`; a report recorded on the robot is saved with
:func:`save_stability_report` and named in the cell file (``[rc] stability_report``), so
a gain that robot would not take is refused at start.
"""

from __future__ import annotations

import difflib
import json
import math
import tomllib
from collections.abc import Iterable
from dataclasses import dataclass, field, fields
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from numpy.typing import NDArray

from vision_rc.config.paths import DEFAULT_CELL_FILE
from vision_rc.core.rc import StabilityReport
from vision_rc.errors import ConfigError
from vision_rc.transforms import pos_quat_from_transform, transform_from_pos_quat

__all__ = [
    "DEFAULT_CELL_FILE",
    "KP_NOMINAL_MAX",
    "CellConfig",
    "DriveConfig",
    "EncoderConfig",
    "JointPlacementConfig",
    "PayloadConfig",
    "RecordedStability",
    "SimTruth",
    "check_kp",
    "load_cell_config",
    "load_sim_truth",
    "load_stability_report",
    "load_transform",
    "resolve_urdf",
    "save_stability_report",
    "save_transform",
    "transform_from_mapping",
    "transform_to_mapping",
    "validate_cell_config",
]


_QUAT_NORM_TOL = 1e-6
_TRANSFORM_FIELDS = ("parent", "child", "translation_m", "quaternion_xyzw")
#: a calibrated transform in a robot cell spans at most this (m); beyond, it is mm
_MAX_TRANSLATION_M = 10.0
#: the nominal stable range of the learning gain is 0 < kp < KP_NOMINAL_MAX (eq. 19, HG = 1)
KP_NOMINAL_MAX = 2.0
#: plausible ranges of the cell file's numbers, in the units the fields name
_TS_RANGE_S = (1e-5, 0.1)
_T_MAX_S = 60.0
_CAMERA_RATE_MAX_HZ = 1000.0
_ENCODER_MAX_RAD = 0.01
#: the sim truth's robot errors: beyond these they are unit slips, not errors
_MAX_PLACEMENT_M = 0.05
_MAX_PLACEMENT_RAD = math.radians(10.0)
_MAX_PAYLOAD_KG = 100.0


def _finite_vector(value: Any, size: int, where: str, name: str) -> NDArray[np.float64]:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{where}: {name} must be a list of {size} numbers, got "
                          f"{value!r}") from exc
    if arr.shape != (size,):
        raise ConfigError(f"{where}: {name} must be a list of {size} numbers, got "
                          f"{value!r}")
    if not np.all(np.isfinite(arr)):
        raise ConfigError(f"{where}: {name} must be finite, got {value!r}")
    return arr


def transform_from_mapping(data: Any, where: str, parent: str | None = None,
                           child: str | None = None) -> NDArray[np.float64]:
    """``parent_T_child`` from a parsed transform mapping (layout in the module doc).

    ``parent``/``child``, when given, must match the mapping's frame names.
    """
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: expected a mapping with parent, child, translation_m "
                          f"and quaternion_xyzw, got {type(data).__name__}")
    unknown = sorted(set(data) - set(_TRANSFORM_FIELDS))
    if unknown:
        raise ConfigError(f"{where}: unknown field(s) {unknown}"
                          f"{_did_you_mean(unknown, _TRANSFORM_FIELDS)}; a transform has "
                          "parent, child, translation_m [x, y, z] (m) and quaternion_xyzw "
                          "[x, y, z, w]")
    for key in ("parent", "child", "translation_m", "quaternion_xyzw"):
        if key not in data:
            raise ConfigError(f"{where}: missing field {key!r} (a transform needs parent, "
                              "child, translation_m [x, y, z] and quaternion_xyzw [x, y, z, w])")
    for key, want in (("parent", parent), ("child", child)):
        if want is not None and str(data[key]) != want:
            raise ConfigError(f"{where}: field {key!r} is {data[key]!r}, expected {want!r}")
    t = _finite_vector(data["translation_m"], 3, where, "translation_m")
    q = _finite_vector(data["quaternion_xyzw"], 4, where, "quaternion_xyzw")
    if float(np.linalg.norm(t)) > _MAX_TRANSLATION_M:
        raise ConfigError(
            f"{where}: translation_m {[float(x) for x in t]} is "
            f"{np.linalg.norm(t):.1f} m long, more than a cell spans "
            f"({_MAX_TRANSLATION_M:g} m); translation_m is in metres -- if these are "
            f"millimetres write {[round(float(x) / 1000.0, 6) for x in t]}")
    norm = float(np.linalg.norm(q))
    if abs(norm - 1.0) > _QUAT_NORM_TOL:
        raise ConfigError(f"{where}: quaternion_xyzw must have unit norm (within "
                          f"{_QUAT_NORM_TOL}), got norm {norm:.9f}; normalise it")
    return transform_from_pos_quat(t, q / norm)


def transform_to_mapping(T: NDArray[np.float64], parent: str, child: str) -> dict[str, Any]:
    """The mapping :func:`transform_from_mapping` reads (full float precision)."""
    t, q = pos_quat_from_transform(T)
    if q[3] < 0:  # one canonical sign, so files diff cleanly
        q = -q
    return {"parent": parent, "child": child,
            "translation_m": [float(x) for x in t],
            "quaternion_xyzw": [float(x) for x in q]}


def _read_yaml(path: Path) -> Any:
    try:
        return yaml.safe_load(path.read_text())
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read: {exc.strerror or exc}") from exc
    except yaml.YAMLError as exc:
        raise ConfigError(f"{path}: not valid YAML: {exc}") from exc


def load_transform(path: str | Path, parent: str | None = None,
                   child: str | None = None) -> NDArray[np.float64]:
    """Read ``parent_T_child`` from a transform YAML file."""
    p = Path(path)
    return transform_from_mapping(_read_yaml(p), str(p), parent, child)


def save_transform(path: str | Path, T: NDArray[np.float64], parent: str, child: str,
                   comment: str = "") -> None:
    """Write a transform YAML file (with an optional ``#`` comment header)."""
    text = "".join(f"# {line}\n" for line in comment.splitlines())
    text += yaml.safe_dump(transform_to_mapping(T, parent, child), sort_keys=False)
    Path(path).write_text(text)


# ------------------------------------------------------------------ the cell file


def resolve_urdf(spec: str, base_dir: Path, where: str = "robot.urdf") -> Path:
    """Resolve a URDF name from the cell file.

    ``vision_rc:urdf/arm6.urdf`` is a file shipped in ``vision_rc/data``;
    ``pybullet_data:kuka_iiwa/model.urdf`` one of PyBullet's bundled models; anything
    else a path, relative to the cell file's folder.
    """
    if spec.startswith("vision_rc:"):
        path = Path(str(resources.files("vision_rc") / "data" / spec.split(":", 1)[1]))
    elif spec.startswith("pybullet_data:"):
        import pybullet_data

        path = Path(pybullet_data.getDataPath()) / spec.split(":", 1)[1]
    else:
        path = Path(spec)
        if not path.is_absolute():
            path = base_dir / path
    if not path.is_file():
        raise ConfigError(f"{where}: URDF {spec!r} resolves to {path}, which does not exist "
                          "(use vision_rc:urdf/<file>, pybullet_data:<path> or a path "
                          "relative to the cell file)")
    return path


@dataclass(frozen=True)
class EncoderConfig:
    """Motor-side encoder model (link-side units, rad)."""

    resolution_rad: float = 0.0  #: quantization step, 0 = none
    noise_rad: float = 0.0  #: standard deviation of white noise, 0 = none


@dataclass(frozen=True)
class CellConfig:
    """Everything the cell file says. Paths are absolute once loaded."""

    path: Path
    urdf: Path
    flange_link: str
    home: NDArray[np.float64] | None
    Ts: float
    n: int
    T: float
    degree: int
    kp: float
    r: int
    mode: str
    camera_rate_hz: float
    encoder: EncoderConfig
    base_T_camera: Path
    camera_T_task: Path
    flange_T_marker: Path
    camera_info: Path
    marker: Path
    sim_truth: Path
    #: a recorded stability report of this robot (``[rc] stability_report``); when set,
    #: ``kp`` must be inside the bound it measured
    stability_report: Path | None = None

    @property
    def N(self) -> int:
        """Samples per knot span, ``T / Ts``."""
        return round(self.T / self.Ts)


def _get(table: dict[str, Any], key: str, kind: type | tuple[type, ...], where: str,
         default: Any = ...) -> Any:
    if key not in table:
        if default is ...:
            raise ConfigError(f"{where}: missing field {key!r}")
        return default
    value = table[key]
    kinds = kind if isinstance(kind, tuple) else (kind,)
    names = {int: "int", float: "float", str: "str", list: "list", bool: "bool"}
    want = " or ".join(names.get(k, k.__name__) for k in kinds)
    if (isinstance(value, bool) and bool not in kinds) or not isinstance(value, kind):
        raise ConfigError(f"{where}: field {key!r} must be {want}, got {value!r}")
    return value


#: the cell file's tables and their fields (anything else is refused: a typo would
#: otherwise fall back to a default without a word)
_CELL_FIELDS: dict[str, frozenset[str]] = {
    "robot": frozenset({"urdf", "flange_link", "home"}),
    "timing": frozenset({"Ts"}),
    "scenario": frozenset({"n", "T"}),
    "rc": frozenset({"degree", "kp", "r", "stability_report"}),
    "sim": frozenset({"mode", "camera_rate_hz", "encoder"}),
    "sim.encoder": frozenset({"resolution_rad", "noise_rad"}),
    "files": frozenset({"base_T_camera", "camera_T_task", "flange_T_marker", "camera_info",
                        "marker", "sim_truth"}),
}


def _did_you_mean(unknown: list[str], known: Iterable[str]) -> str:
    """`` (did you mean 'kp'?)`` for the first unknown name with a close known one."""
    for name in unknown:
        close = difflib.get_close_matches(name, list(known), n=1, cutoff=0.6)
        if not close:
            close = [k for k in known if k.lower() == name.lower()]
        if close:
            return f" (did you mean {close[0]!r} for {name!r}?)"
    return ""


def _check_known(table: dict[str, Any], name: str, where: str) -> None:
    known = _CELL_FIELDS[name]
    unknown = sorted(k for k in table if k not in known and not (name == "sim" and k == "encoder"))
    if unknown:
        raise ConfigError(f"{where} [{name}]: unknown field(s) {unknown}"
                          f"{_did_you_mean(unknown, known)}; [{name}] takes "
                          f"{', '.join(sorted(known))}")


def _knot_span_hint(T: float, Ts: float) -> str:
    N = T / Ts
    low, high = max(1, math.floor(N)), max(1, math.ceil(N))
    options = sorted({f"{k * Ts:.12g}" for k in (low, high)}, key=float)
    return " or ".join(f"T = {o} s" for o in options)


def validate_cell_config(cfg: CellConfig, where: str | None = None) -> None:
    """Raise :class:`ConfigError` unless the numbers of ``cfg`` are consistent.

    The checks :func:`load_cell_config` applies after parsing, for a config built or
    changed in code (a launch file's overrides, ``dataclasses.replace``): ``Ts`` and
    ``T`` in seconds and in range, ``T`` a whole number of ``Ts``, ``n`` and ``r``
    enough for ``degree``, ``0 < kp < 2``, known mode, non-negative sim noise.
    """
    w = str(cfg.path) if where is None else where
    Ts, T = cfg.Ts, cfg.T
    if not (math.isfinite(Ts) and Ts > 0):
        raise ConfigError(f"{w}: [timing] Ts must be a controller period > 0 s, got {Ts}")
    if not _TS_RANGE_S[0] <= Ts <= _TS_RANGE_S[1]:
        raise ConfigError(f"{w}: [timing] Ts = {Ts:g} s is outside {_TS_RANGE_S[0]:g}.."
                          f"{_TS_RANGE_S[1]:g} s; Ts is in seconds (1 ms is Ts = 0.001)")
    if not (math.isfinite(T) and T > 0):
        raise ConfigError(f"{w}: [scenario] T must be a knot span > 0 s, got {T}")
    if T > _T_MAX_S:
        raise ConfigError(f"{w}: [scenario] T = {T:g} s is longer than {_T_MAX_S:g} s; T is "
                          f"in seconds (500 ms is T = 0.5)")
    N = T / Ts
    if not (abs(N - round(N)) < 1e-9 * max(1.0, N) and round(N) >= 1):
        raise ConfigError(f"{w}: [scenario] T = {T} s must be a positive integer multiple of "
                          f"Ts = {Ts} s (T/Ts = {N:.6g}, not an integer); use "
                          f"{_knot_span_hint(T, Ts)}")
    if isinstance(cfg.degree, bool) or not isinstance(cfg.degree, int) \
            or cfg.degree < 1 or cfg.degree % 2 == 0:
        raise ConfigError(f"{w}: [rc] degree must be odd (1, 3, 5, ...), got {cfg.degree!r}")
    if isinstance(cfg.n, bool) or not isinstance(cfg.n, int) or cfg.n < cfg.degree + 1:
        raise ConfigError(f"{w}: [scenario] n = {cfg.n!r} via-points is too few for degree "
                          f"{cfg.degree}; need an integer n >= {cfg.degree + 1}")
    if isinstance(cfg.r, bool) or not isinstance(cfg.r, int) or cfg.r < 0:
        raise ConfigError(f"{w}: [rc] r (half-length of the FIR H, eq. 10) must be an integer "
                          f">= 0, got {cfg.r!r}; 4 is the paper's")
    if 2 * cfg.r + 1 > cfg.n:
        raise ConfigError(f"{w}: [rc] r = {cfg.r} spans {2 * cfg.r + 1} via-points but "
                          f"[scenario] n = {cfg.n}; use r <= {(cfg.n - 1) // 2}")
    if not (math.isfinite(cfg.kp) and 0.0 < cfg.kp < KP_NOMINAL_MAX):
        raise ConfigError(
            f"{w}: [rc] kp = {cfg.kp} is outside the nominal stable range 0 < kp < "
            f"{KP_NOMINAL_MAX:g} (eq. 19 with H G = 1); kp = 1 converges in one cycle on an "
            "ideal loop. A robot's own bound comes from its recorded cycles: name its saved "
            "stability report in [rc] stability_report "
            "(vision_rc.config.calib.save_stability_report)")
    if cfg.mode not in {"lockstep", "realtime"}:
        raise ConfigError(f"{w}: [sim] mode must be 'lockstep' or 'realtime', got {cfg.mode!r}")
    if not (math.isfinite(cfg.camera_rate_hz) and 0 <= cfg.camera_rate_hz <= _CAMERA_RATE_MAX_HZ):
        raise ConfigError(f"{w}: [sim] camera_rate_hz = {cfg.camera_rate_hz} must be in "
                          f"0..{_CAMERA_RATE_MAX_HZ:g} Hz (0 = frames at via-points only)")
    for name in ("resolution_rad", "noise_rad"):
        value = getattr(cfg.encoder, name)
        if not (math.isfinite(value) and 0 <= value <= _ENCODER_MAX_RAD):
            raise ConfigError(f"{w}: [sim.encoder] {name} = {value} must be in "
                              f"0..{_ENCODER_MAX_RAD:g} rad (link side; a 20-bit encoder "
                              "through 1:100 is 6e-8)")
    if cfg.home is not None:
        home = np.asarray(cfg.home, dtype=float)
        if home.ndim != 1 or home.size == 0 or not np.all(np.isfinite(home)):
            raise ConfigError(f"{w}: [robot] home must be a list of finite joint angles (rad), "
                              f"got {cfg.home!r}")
        if np.any(np.abs(home) > 2 * math.pi):
            raise ConfigError(f"{w}: [robot] home {[float(x) for x in home]} has angles beyond "
                              "one turn; home is in rad -- if these are degrees write "
                              f"{[round(math.radians(float(x)), 6) for x in home]}")
    if cfg.stability_report is not None:
        recorded = load_stability_report(cfg.stability_report)
        recorded.check_matches(cfg, f"{w} [rc] stability_report")
        check_kp(cfg.kp, recorded.report, f"{w} [rc] kp (against {cfg.stability_report})")


def load_cell_config(path: str | Path = DEFAULT_CELL_FILE) -> CellConfig:
    """Load and validate a cell TOML file (checks: :func:`validate_cell_config`)."""
    p = Path(path).resolve()
    try:
        data = tomllib.loads(p.read_text())
    except OSError as exc:
        raise ConfigError(f"{p}: cannot read: {exc.strerror or exc}") from exc
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{p}: not valid TOML: {exc}") from exc
    base = p.parent
    where = str(p)
    unknown_tables = sorted(k for k in data if k not in _CELL_FIELDS)
    if unknown_tables:
        raise ConfigError(f"{where}: unknown table(s) or field(s) {unknown_tables} at the top "
                          f"level{_did_you_mean(unknown_tables, _CELL_FIELDS)}; a cell file "
                          "has the tables "
                          f"{', '.join(f'[{t}]' for t in _CELL_FIELDS if '.' not in t)}")

    def table(name: str) -> dict[str, Any]:
        value = data.get(name, {})
        if not isinstance(value, dict):
            raise ConfigError(f"{where}: [{name}] must be a table")
        _check_known(value, name, where)
        return value

    robot, timing, scenario, rc = table("robot"), table("timing"), table("scenario"), table("rc")
    sim, files = table("sim"), table("files")
    urdf = resolve_urdf(_get(robot, "urdf", str, f"{where} [robot]"), base,
                        f"{where} [robot] urdf")
    flange = _get(robot, "flange_link", str, f"{where} [robot]")
    home_raw = _get(robot, "home", list, f"{where} [robot]", None)
    home = None
    if home_raw is not None:
        home = _finite_vector(home_raw, len(home_raw), f"{where} [robot]", "home")
    Ts = float(_get(timing, "Ts", (int, float), f"{where} [timing]", 0.001))
    T = float(_get(scenario, "T", (int, float), f"{where} [scenario]", 0.5))
    n = _get(scenario, "n", int, f"{where} [scenario]", 60)
    degree = _get(rc, "degree", int, f"{where} [rc]", 3)
    kp = float(_get(rc, "kp", (int, float), f"{where} [rc]", 1.0))
    r = _get(rc, "r", int, f"{where} [rc]", 4)
    mode = _get(sim, "mode", str, f"{where} [sim]", "lockstep")
    rate = float(_get(sim, "camera_rate_hz", (int, float), f"{where} [sim]", 0.0))
    enc = sim.get("encoder", {})
    if not isinstance(enc, dict):
        raise ConfigError(f"{where}: [sim.encoder] must be a table")
    _check_known(enc, "sim.encoder", where)
    encoder = EncoderConfig(
        resolution_rad=float(_get(enc, "resolution_rad", (int, float), f"{where} [sim.encoder]",
                                  0.0)),
        noise_rad=float(_get(enc, "noise_rad", (int, float), f"{where} [sim.encoder]", 0.0)))

    def file(key: str, default: str) -> Path:
        name = _get(files, key, str, f"{where} [files]", default)
        fp = Path(name)
        return fp if fp.is_absolute() else base / fp

    report_name = _get(rc, "stability_report", str, f"{where} [rc]", None)
    report_path = None
    if report_name is not None:
        report_path = Path(report_name) if Path(report_name).is_absolute() else base / report_name
    cfg = CellConfig(
        path=p, urdf=urdf, flange_link=flange, home=home, Ts=Ts, n=n, T=T, degree=degree,
        kp=kp, r=r, mode=mode, camera_rate_hz=rate, encoder=encoder,
        base_T_camera=file("base_T_camera", "base_T_camera.yaml"),
        camera_T_task=file("camera_T_task", "camera_T_task.yaml"),
        flange_T_marker=file("flange_T_marker", "flange_T_marker.yaml"),
        camera_info=file("camera_info", "camera_info.yaml"),
        marker=file("marker", "marker.yaml"),
        sim_truth=file("sim_truth", "sim_truth.yaml"),
        stability_report=report_path,
    )
    validate_cell_config(cfg, where)
    return cfg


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
class SimTruth:
    """What the simulated cell knows and the rest of the system does not."""

    path: Path | None
    base_T_camera: NDArray[np.float64]
    flange_T_marker: NDArray[np.float64]
    joint_placement: JointPlacementConfig = field(default_factory=JointPlacementConfig)
    payload: PayloadConfig | None = field(default_factory=PayloadConfig)
    drive: DriveConfig = field(default_factory=DriveConfig)
    gravity: float = 9.81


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
    unknown = set(data) - set(defaults)
    if unknown:
        raise ConfigError(f"{where}: unknown field(s) {sorted(unknown)}"
                          f"{_did_you_mean(sorted(unknown), defaults)}; known: "
                          f"{sorted(defaults)}")
    kwargs: dict[str, Any] = {}
    for key, value in data.items():
        default = defaults[key]
        if isinstance(default, tuple):
            if not isinstance(value, list):
                raise ConfigError(f"{where}: field {key!r} must be a list of {len(default)} "
                                  f"numbers, got {value!r}")
            arr = _finite_vector(value, len(default), where, key)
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
    data = _read_yaml(p)
    where = str(p)
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: expected a mapping")
    known = {"base_T_camera", "flange_T_marker", "joint_placement", "payload", "drive",
             "gravity"}
    unknown = sorted(set(data) - known)
    if unknown:
        raise ConfigError(f"{where}: unknown field(s) {unknown}{_did_you_mean(unknown, known)}; "
                          f"the sim truth has {', '.join(sorted(known))}")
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
                    gravity=float(gravity))


# ------------------------------------------------------------------ a robot's recorded loop

#: format tag of a saved stability report
STABILITY_FORMAT = "vision_rc.stability_report/1"


@dataclass(frozen=True)
class RecordedStability:
    """A :class:`~vision_rc.core.rc.StabilityReport` with what it was measured on.

    The loop ``H G`` depends on the spline degree, the FIR half-length ``r``, the number
    of via-points ``n`` (the frequency bins) and the knot span ``T`` (the plant's
    response per knot), so a report applies to a cell only when all four match.
    """

    report: StabilityReport
    degree: int
    r: int | None
    n: int
    T: float
    kp: float  #: the gain the recorded cycles ran with
    path: Path | None = None
    metadata: dict[str, Any] = field(default_factory=dict)

    def check_matches(self, cfg: CellConfig, where: str) -> None:
        """Raise :class:`ConfigError` unless ``cfg`` runs the loop this report measured."""
        source = f"recorded in {self.path}" if self.path else "recorded"
        for name, mine, theirs in (("degree", self.degree, cfg.degree), ("r", self.r, cfg.r),
                                   ("n", self.n, cfg.n)):
            if mine != theirs:
                raise ConfigError(f"{where}: {source} with {name} = {mine}, but the cell runs "
                                  f"{name} = {theirs}; record the robot again with this cell's "
                                  "settings or set them back")
        if not math.isclose(self.T, cfg.T, rel_tol=1e-9):
            raise ConfigError(f"{where}: {source} with T = {self.T} s, but the cell runs "
                              f"T = {cfg.T} s; the loop depends on T: record again")


def _complex_pairs(a: Any) -> list[Any]:
    arr = np.asarray(a)
    pairs: list[Any] = np.stack([arr.real, arr.imag], axis=-1).tolist()
    return pairs


def save_stability_report(path: str | Path, report: StabilityReport, *, degree: int,
                          r: int | None, n: int, T: float, kp: float,
                          metadata: dict[str, Any] | None = None) -> None:
    """Write ``report`` (from cycles run at ``kp``) as JSON, with what it was measured on."""
    doc = {"format": STABILITY_FORMAT, "degree": degree, "r": r, "n": n, "T": T, "kp": kp,
           "kp_max": float(report.kp_max), "contraction": float(report.contraction),
           "frequencies": np.asarray(report.frequencies, dtype=float).tolist(),
           "response": _complex_pairs(report.response), "loop": _complex_pairs(report.loop),
           "metadata": metadata or {}}
    Path(path).write_text(json.dumps(doc, indent=1) + "\n")


def load_stability_report(path: str | Path) -> RecordedStability:
    """Read a file :func:`save_stability_report` wrote."""
    p = Path(path)
    where = str(p)
    try:
        doc = json.loads(p.read_text())
    except OSError as exc:
        raise ConfigError(f"{where}: cannot read the stability report: "
                          f"{exc.strerror or exc}") from exc
    except json.JSONDecodeError as exc:
        raise ConfigError(f"{where}: not valid JSON: {exc}") from exc
    if not isinstance(doc, dict) or doc.get("format") != STABILITY_FORMAT:
        raise ConfigError(f"{where}: not a stability report (field 'format' must be "
                          f"{STABILITY_FORMAT!r}; write it with save_stability_report)")
    missing = [k for k in ("degree", "r", "n", "T", "kp", "kp_max", "contraction",
                           "frequencies", "response", "loop") if k not in doc]
    if missing:
        raise ConfigError(f"{where}: missing field(s) {missing}")

    def pairs(name: str) -> NDArray[np.complex128]:
        try:
            arr = np.asarray(doc[name], dtype=float)
        except (TypeError, ValueError) as exc:
            raise ConfigError(f"{where}: {name} must be [re, im] pairs") from exc
        if arr.ndim != 3 or arr.shape[-1] != 2 or not np.all(np.isfinite(arr)):
            raise ConfigError(f"{where}: {name} must be finite [re, im] pairs of shape "
                              f"(frequencies, dim, 2), got {arr.shape}")
        return arr[..., 0] + 1j * arr[..., 1]

    loop, response = pairs("loop"), pairs("response")
    freqs = np.asarray(doc["frequencies"], dtype=float)
    if freqs.ndim != 1 or loop.shape[0] != freqs.size or response.shape != loop.shape:
        raise ConfigError(f"{where}: frequencies {freqs.shape}, response {response.shape} and "
                          f"loop {loop.shape} do not agree")
    for key in ("kp_max", "contraction", "T", "kp"):
        value = doc[key]
        if isinstance(value, bool) or not isinstance(value, (int, float)) \
                or not math.isfinite(value):
            raise ConfigError(f"{where}: {key} must be a finite number, got {value!r}")
    for key in ("degree", "n"):
        if isinstance(doc[key], bool) or not isinstance(doc[key], int):
            raise ConfigError(f"{where}: {key} must be an integer, got {doc[key]!r}")
    if doc["r"] is not None and (isinstance(doc["r"], bool) or not isinstance(doc["r"], int)):
        raise ConfigError(f"{where}: r must be an integer or null, got {doc['r']!r}")
    report = StabilityReport(kp_max=float(doc["kp_max"]), contraction=float(doc["contraction"]),
                             frequencies=freqs, response=response, loop=loop)
    meta = doc.get("metadata", {})
    return RecordedStability(report, doc["degree"], doc["r"], doc["n"], float(doc["T"]),
                             float(doc["kp"]), p, meta if isinstance(meta, dict) else {})


def check_kp(kp: float, report: StabilityReport | RecordedStability | float,
             where: str = "") -> float:
    """Refuse a scalar learning gain the recorded loop of a robot would not take.

    ``report`` is the robot's :class:`~vision_rc.core.rc.StabilityReport` (from
    :func:`~vision_rc.core.rc.stability_report` on recorded cycles), a
    :class:`RecordedStability` read back from disk, or just its ``kp_max``. With a
    report the predicted per-cycle error factor at ``kp`` is ``max |1 - kp H G|`` over
    the excited frequencies (eq. 22); it must be below 1. Returns that factor (or
    ``kp / kp_max`` when only the bound is known).
    """
    prefix = f"{where}: " if where else ""
    if isinstance(report, RecordedStability):
        report = report.report
    if isinstance(kp, bool) or not isinstance(kp, (int, float, np.floating)) \
            or not math.isfinite(kp):
        raise ConfigError(f"{prefix}kp must be a finite number, got {kp!r}")
    kp = float(kp)
    kp_max = float(report.kp_max if isinstance(report, StabilityReport) else report)
    if not (math.isfinite(kp_max) and kp_max > 0):
        raise ConfigError(f"{prefix}the recorded kp_max = {kp_max} is not a positive bound: "
                          "the recorded loop is unstable at every gain; record again with "
                          "learning on at a small kp")
    if not isinstance(report, StabilityReport):
        if not 0.0 < kp < kp_max:
            raise ConfigError(f"{prefix}kp = {kp:g} is outside this robot's stable range "
                              f"0 < kp < {kp_max:.4g} (kp_max of its stability_report); use "
                              f"kp = {0.5 * kp_max:.3g}, half the bound")
        return kp / kp_max
    loop = np.asarray(report.loop)
    if loop.size == 0:
        raise ConfigError(f"{prefix}the stability report excited no frequency; record cycles "
                          "in which the control points changed")
    contraction = float(np.max(np.abs(1.0 - kp * loop)))
    if not 0.0 < kp < kp_max or contraction >= 1.0:
        gains = np.linspace(0.0, kp_max, 201)[1:-1]
        factors = np.max(np.abs(1.0 - gains[:, None, None] * loop[None]), axis=(1, 2))
        best = int(np.argmin(factors))
        raise ConfigError(
            f"{prefix}kp = {kp:g} is outside this robot's stable range 0 < kp < "
            f"{kp_max:.4g} (stability_report of its recorded cycles): the error would change "
            f"by a factor up to {contraction:.3g} per cycle (>= 1 grows). Use kp = "
            f"{gains[best]:.3g} (fastest predicted decay, factor {factors[best]:.3g} per "
            "cycle) or any kp below the bound")
    return contraction
