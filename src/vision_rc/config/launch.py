"""The launch file (``services/cell.toml``) and what every service derives from it.

A launch file names the cell (zenoh prefix, entry endpoint), the cell file in calib/
(robot, rates, calib files) with the scenario's overrides (n, T, degree, kp, mode,
camera rate), the seed, and the process set. Every service reads the same file, so the
sim, the tracker and the rc agree on the via-points (:class:`~vision_rc.task.path.Task`)
and on the :class:`~vision_rc.task.schedule.Schedule` -- the one place that says which
sample is via-point ``i`` of cycle ``j``.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from vision_rc.config.calib import load_transform
from vision_rc.config.cell import CellConfig, load_cell_config, validate_cell_config
from vision_rc.config.validate import (
    apply_overrides,
    check_fields,
    check_tables,
    get_field,
    number,
    read_toml,
    table,
)
from vision_rc.core.gain import GainSchedule
from vision_rc.errors import ConfigError
from vision_rc.task.path import Task
from vision_rc.task.schedule import Schedule
from vision_rc.wire.messages import DEFAULT_CELL_NAME
from vision_rc.wire.transport import DEFAULT_ENTRY, TransportConfig

__all__ = [
    "CLI_OVERRIDES",
    "LAUNCH_FIELDS",
    "RESTARTABLE_BY_DEFAULT",
    "SERVICE_NAMES",
    "STOP_ORDER",
    "FaultInjection",
    "LaunchFile",
    "RcSafety",
    "ServiceSpec",
    "load_launch_file",
    "with_cli_overrides",
]

FloatArray = NDArray[np.float64]

SERVICE_NAMES = ("recorder", "sim", "tracker", "rc", "camera")
#: the set a launch file without [[service]] runs (the sim is the camera)
DEFAULT_SERVICES = ("recorder", "sim", "tracker", "rc")
#: launch stops the set in this order (the recorder last, so it logs everything)
STOP_ORDER = ("rc", "tracker", "camera", "sim", "recorder")
#: which services a service must see alive before it publishes (its consumers)
CONSUMERS = {
    "sim": ("tracker", "rc", "recorder"),
    "tracker": ("rc", "recorder"),
    "rc": ("sim", "tracker", "recorder"),
    "recorder": (),
    "camera": ("tracker", "recorder"),
}

DEFAULT_LAUNCH_FILE = Path("services/cell.toml")


#: the services launch restarts after a crash unless the launch file says
#: ``restartable = false``: they hold no state a restart loses (the tracker measures each
#: frame on its own, a camera streams, a restarted recorder writes a new segment). The
#: sim (the robot) and the rc (its learned control points) stay fatal.
RESTARTABLE_BY_DEFAULT = ("tracker", "camera", "recorder")


@dataclass(frozen=True)
class ServiceSpec:
    """One process of the set; ``restartable`` None takes :data:`RESTARTABLE_BY_DEFAULT`."""

    name: str
    required: bool = True
    restartable: bool | None = None
    args: tuple[str, ...] = ()
    #: runs on another host: launch does not start it, the others still wait for it
    remote: bool = False

    def __post_init__(self) -> None:
        if self.restartable is None:
            object.__setattr__(self, "restartable", self.name in RESTARTABLE_BY_DEFAULT)


@dataclass(frozen=True)
class RcSafety:
    """The rc's safety limits, measurement gate and learned-control-point options
    (``[rc]`` fields of the launch file; SI units unless the name says otherwise).

    ``max_deviation_m`` / ``max_deviation_rad`` bound every control point's distance from
    its nominal value (position norm, rotation-vector norm). ``joint_acceleration_limit``
    (rad/s^2 per joint) bounds the generated setpoints' second difference; ``None`` takes
    it from the robot model (URDF effort over the joint's own inertia at home, pinocchio
    CRBA). ``divergence_patience`` cycles of growing via-point error (RMS of the measured
    position errors; growth below ``divergence_floor_m`` is noise) freeze learning.
    The outlier gate holds back a via-point error that jumps, against what the last
    trusted error of that via-point and the control-point change since predict, by more
    than ``gate_position_m`` / ``gate_rotation_rad`` (scaled norm > 1); ``step_persist``
    consecutive aligned jumps are a lasting step, reported and then accepted.
    ``gain_schedule`` (:class:`vision_rc.core.gain.GainSchedule`): ``"decreasing"`` lowers
    each via-point's learning gain from 1 to ``1/m`` once its error is noise and raises it
    again on a lasting change (:class:`vision_rc.core.gain.DecreasingGain`);
    ``"constant"`` keeps the paper's ``Kp`` on every cycle.
    """

    max_deviation_m: float = 0.05
    max_deviation_rad: float = math.radians(5.0)
    joint_acceleration_limit: tuple[float, ...] | None = None
    divergence_patience: int = 2
    divergence_floor_m: float = 0.001
    gate_position_m: float = 0.005
    gate_rotation_rad: float = math.radians(2.0)
    step_persist: int = 4
    learned: Path | None = None
    learning: bool = True
    save_learned: Path | None = None
    gain_schedule: GainSchedule = GainSchedule.DECREASING


@dataclass(frozen=True)
class FaultInjection:
    """Measurement faults injected on purpose (``[faults]``; every one off by default).

    In the sim (through the cell): ``marker_hidden_share`` of the rendered frames show no
    marker (a seeded random share); at ``camera_bump_at_s`` of sim time the true camera
    pose jumps by ``camera_bump_m`` (translation, camera frame) and ``camera_bump_rad``
    (rotation vector, camera frame). At the tracker: ``tracker_outlier_share`` of the
    accepted via-point errors are replaced by wrong ones (an offset or a flip), chosen by
    :func:`vision_rc.services.tracker.injected_outlier` from the seed and (cycle, via).
    """

    marker_hidden_share: float = 0.0
    camera_bump_at_s: float | None = None
    camera_bump_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    camera_bump_rad: tuple[float, float, float] = (0.0, 0.0, 0.0)
    tracker_outlier_share: float = 0.0

    @property
    def any(self) -> bool:
        return (self.marker_hidden_share > 0 or self.camera_bump_at_s is not None
                or self.tracker_outlier_share > 0)


@dataclass(frozen=True)
class LaunchFile:
    """A parsed launch file; ``cell_config`` already carries the launch file's overrides."""

    path: Path
    cell: str
    entry: str
    zenoh_config: Path | None
    cell_config: CellConfig
    seed: int
    scenario: str
    scale: float
    lead_in_s: float
    warm_up_s: float
    cycles: int
    error_timeout_s: float
    startup_timeout_s: float
    truth_rate_hz: float
    compression: str
    services: tuple[ServiceSpec, ...]
    raw: dict[str, Any]
    safety: RcSafety = RcSafety()
    faults: FaultInjection = FaultInjection()
    #: ``[sim] camera``: the sim renders and publishes ``camera/*`` (False: a camera
    #: service in the set is the cell's camera)
    sim_camera: bool = True

    @property
    def transport(self) -> TransportConfig:
        return TransportConfig(cell=self.cell, entry=self.entry, zenoh_config=self.zenoh_config)

    @property
    def schedule(self) -> Schedule:
        cfg = self.cell_config
        lead = max(1, math.ceil(self.lead_in_s / cfg.T - 1e-9))
        warm = min(cfg.n, math.ceil(self.warm_up_s / cfg.T - 1e-9))
        return Schedule(cfg.n, cfg.N, cfg.degree, lead, round(cfg.Ts * 1e9), warm)

    def task(self) -> Task:
        """The via-points of the run: the cell file's ``[scenario] path`` (the Fig. 15 curve
        or a task-frame path file) times ``[scenario] scale``, through the nominal
        calibration."""
        from vision_rc.task.path import base_targets, task_via_points

        cfg = self.cell_config
        vias = task_via_points(cfg.path_file, cfg.n, self.scale, degree=cfg.degree, r=cfg.r)
        base_T_camera = load_transform(cfg.base_T_camera, "base", "camera")
        camera_T_task = load_transform(cfg.camera_T_task, "camera", "task")
        flange_T_marker = load_transform(cfg.flange_T_marker, "flange", "marker")
        base = base_targets(vias, base_T_camera, camera_T_task)
        return Task(vias, base, base_T_camera, camera_T_task, flange_T_marker,
                    base[0, :3, :3].copy())

    def summary_header(self) -> dict[str, Any]:
        cfg = self.cell_config
        header = {"scenario": self.scenario, "space": "workspace", "degree": cfg.degree,
                  "n": cfg.n, "T": cfg.T, "Ts": cfg.Ts, "kp": cfg.kp, "seed": self.seed}
        if cfg.path_file is not None:  # the Fig. 15 run's header (and summary) is unchanged
            header["path"] = cfg.path_file.name
        window = self.raw.get("tracker", {}).get("via_window_ms")
        if window:  # without a window the header (and summary) is unchanged
            header["via_window_ms"] = window
        return header

    def with_overrides(self, overrides: Mapping[str, Any]) -> LaunchFile:
        """This launch file with ``overrides`` applied, validated as if the file held them.

        Keys are ``"table.field"`` (``{"rc.kp": 0.5, "faults.marker_hidden_share": 0.2}``)
        or ``"service"`` with a list of tables; ``None`` removes a field (its default
        applies); relative paths are relative to the file. An unknown table or field is
        refused with the closest known one. The copy is parsed from :attr:`raw`: a change
        made in code with ``dataclasses.replace`` does not carry over.
        """
        if not overrides:
            return self
        data = apply_overrides(self.raw, overrides, LAUNCH_FIELDS, str(self.path))
        return _parse(data, self.path)

    def write(self, path: str | Path) -> Path:
        """Write :attr:`raw` (the file with its overrides) as a launch file at ``path``,
        its relative paths made absolute, so that processes started on it (``vision-rc
        launch``) read this launch file."""
        data = {name: dict(value) if isinstance(value, dict) else value
                for name, value in self.raw.items()}
        for name, key in _PATH_FIELDS:
            value = data.get(name, {}).get(key)
            if isinstance(value, str) and not Path(value).is_absolute():
                data[name][key] = str(self.path.parent / value)
        out = Path(path)
        out.write_text(_toml_text(data))
        return out


#: the launch file's fields that hold a path relative to the file
_PATH_FIELDS = (("cell", "config"), ("cell", "zenoh_config"), ("rc", "learned"),
                ("rc", "save_learned"))


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int | float):
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value)  # a TOML basic string
    if isinstance(value, list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    raise ConfigError(f"cannot write {value!r} to a launch file (a number, a string, a bool "
                      "or a list of them)")


def _toml_text(data: Mapping[str, Any]) -> str:
    """A launch file's TOML text: its tables, then its arrays of tables."""
    lines: list[str] = []
    arrays = {k: v for k, v in data.items() if isinstance(v, list)}
    for name, value in data.items():
        if isinstance(value, dict):
            lines += [f"[{name}]", *(f"{k} = {_toml_value(v)}" for k, v in value.items()), ""]
    for name, entries in arrays.items():
        for entry in entries:
            lines += [f"[[{name}]]", *(f"{k} = {_toml_value(v)}" for k, v in entry.items()), ""]
    return "\n".join(lines)


def _check_cell(cfg: CellConfig, where: str) -> None:
    """The cell file's own checks on the overridden config, then the one the services
    need on top: enough via-points for the rc to send setpoints ahead of the errors."""
    validate_cell_config(cfg, f"{where} (with its overrides of {cfg.path.name})")
    m = (cfg.degree + 1) // 2
    if cfg.n <= cfg.r + m + 1:
        raise ConfigError(f"{where}: n = {cfg.n} via-points is too few for r = {cfg.r} and "
                          f"degree {cfg.degree}; the rc needs n > r + m + 1 = {cfg.r + m + 1} "
                          "to send setpoints ahead of the errors it waits for")
    if cfg.path_file is not None:
        from vision_rc.task.path import PathSpace, load_path_file

        path = load_path_file(cfg.path_file, degree=cfg.degree, r=cfg.r)
        if path.space is not PathSpace.WORKSPACE:
            raise ConfigError(f"{where}: the cell's path {cfg.path_file} is a joint-space path "
                              f"(header {','.join(path.header)}); the workspace cell needs "
                              "task-frame via-points (header x,y,z,rx,ry,rz) -- run a "
                              "joint-space path with `vision-rc run --space joint`")


#: every table and field a launch file may hold (anything else is refused: a typo such as
#: ``kP`` must not fall back to the default silently)
LAUNCH_FIELDS: dict[str, tuple[str, ...]] = {
    "cell": ("name", "config", "entry", "zenoh_config", "seed", "startup_timeout_s"),
    "scenario": ("name", "n", "T", "scale", "lead_in_s", "warm_up_s", "cycles"),
    "rc": ("degree", "kp", "r", "error_timeout_s", "max_deviation_m", "max_deviation_deg",
           "joint_acceleration_limit", "divergence_patience", "divergence_floor_m",
           "outlier_gate_m",
           "outlier_gate_deg", "step_persist", "learned", "learning", "save_learned",
           "gain_schedule"),
    "sim": ("mode", "camera_rate_hz", "truth_rate_hz", "camera", "via_frame_rate_hz"),
    "tracker": ("via_tolerance_ms", "via_window_ms"),  # read by vision_rc.config.via_window
    "recorder": ("compression",),
    "faults": ("marker_hidden_share", "camera_bump_at_s", "camera_bump_m", "camera_bump_deg",
               "tracker_outlier_share"),
    "service": ("name", "required", "restartable", "args", "remote"),
}


#: launch-file fields a command line may override: argparse ``dest`` -> ``"table.field"``
CLI_OVERRIDES: dict[str, str] = {
    "n": "scenario.n", "T": "scenario.T", "degree": "rc.degree", "kp": "rc.kp",
    "mode": "sim.mode", "camera_rate_hz": "sim.camera_rate_hz", "seed": "cell.seed",
    "lead_in_s": "scenario.lead_in_s", "warm_up_s": "scenario.warm_up_s", "cell": "cell.name",
    "entry": "cell.entry", "zenoh_config": "cell.zenoh_config",
    "via_window_ms": "tracker.via_window_ms"}


def with_cli_overrides(launch: LaunchFile, args: Any) -> LaunchFile:
    """``launch`` with every :data:`CLI_OVERRIDES` field ``args`` sets (None = not set).

    A path on the command line is relative to the working directory, not to the file.
    """
    changes: dict[str, Any] = {}
    for name, key in CLI_OVERRIDES.items():
        value = getattr(args, name, None)
        if value is not None:
            changes[key] = str(Path(value).absolute()) if key == "cell.zenoh_config" else value
    return launch.with_overrides(changes)


def load_launch_file(path: str | Path = DEFAULT_LAUNCH_FILE,
                     overrides: Mapping[str, Any] | None = None) -> LaunchFile:
    """Read and validate a launch file; paths in it are relative to the file.

    ``overrides`` change fields before validation (see :meth:`LaunchFile.with_overrides`).
    """
    p = Path(path).resolve()
    data = read_toml(p, "the launch file")
    if overrides:
        data = apply_overrides(data, overrides, LAUNCH_FIELDS, str(p))
    return _parse(data, p)


def _services(data: dict[str, Any], where: str) -> tuple[ServiceSpec, ...]:
    raw_services = data.get("service", [])
    if not isinstance(raw_services, list):
        raise ConfigError(f"{where}: [[service]] must be an array of tables")
    services = []
    for i, entry in enumerate(raw_services):
        w = f"{where} [[service]] #{i + 1}"
        if not isinstance(entry, dict):
            raise ConfigError(f"{w}: must be a table")
        check_fields(entry, LAUNCH_FIELDS["service"], w,
                     f"[[service]] takes {', '.join(LAUNCH_FIELDS['service'])}")
        name = get_field(entry, "name", str, w, None)
        if name not in SERVICE_NAMES:
            raise ConfigError(f"{w}: name {name!r}; expected one of {', '.join(SERVICE_NAMES)}")
        args = get_field(entry, "args", list, w, [])
        services.append(ServiceSpec(name, bool(get_field(entry, "required", bool, w, True)),
                                    bool(get_field(entry, "restartable", bool, w,
                                                   name in RESTARTABLE_BY_DEFAULT)),
                                    tuple(str(a) for a in args),
                                    bool(get_field(entry, "remote", bool, w, False))))
    if len({s.name for s in services}) != len(services):
        raise ConfigError(f"{where}: a service is named twice in [[service]]")
    return tuple(services) or tuple(ServiceSpec(name) for name in DEFAULT_SERVICES)


def _cell_config(data: dict[str, Any], p: Path) -> CellConfig:
    """The cell file the launch file names, with the launch file's overrides of it."""
    where = str(p)
    cell_file = get_field(table(data, "cell", where), "config", str, f"{where} [cell]",
                      "../calib/cell.toml")
    cell_path = Path(cell_file) if Path(cell_file).is_absolute() else p.parent / cell_file
    cfg = load_cell_config(cell_path)
    overrides: dict[str, Any] = {}
    for key_, kinds, name in (("n", (int,), "scenario"), ("T", (int, float), "scenario"),
                              ("degree", (int,), "rc"), ("kp", (int, float), "rc"),
                              ("r", (int,), "rc"), ("mode", (str,), "sim"),
                              ("camera_rate_hz", (int, float), "sim")):
        value = get_field(table(data, name, where), key_, kinds, f"{where} [{name}]", None)
        if value is not None:
            overrides[key_] = float(value) if float in kinds else value
    cfg = dataclasses.replace(cfg, **overrides)
    _check_cell(cfg, where)
    return cfg


def _parse(data: dict[str, Any], p: Path) -> LaunchFile:
    """A :class:`LaunchFile` from the parsed (and overridden) document ``data``."""
    where = str(p)
    check_tables(data, LAUNCH_FIELDS, where, "a launch file", arrays=("service",))
    cell_t, scen_t, rc_t, sim_t = (table(data, name, where)
                                   for name in ("cell", "scenario", "rc", "sim"))
    rec_t = table(data, "recorder", where)
    cfg = _cell_config(data, p)
    zcfg = get_field(cell_t, "zenoh_config", str, f"{where} [cell]", None)
    zpath = None if zcfg is None else (Path(zcfg) if Path(zcfg).is_absolute()
                                       else p.parent / zcfg)
    services = _services(data, where)
    seed = get_field(cell_t, "seed", int, f"{where} [cell]", 0)
    cycles = get_field(scen_t, "cycles", int, f"{where} [scenario]", 5)
    if cycles < 1:
        raise ConfigError(f"{where} [scenario]: cycles must be >= 1, got {cycles}")
    compression = get_field(rec_t, "compression", str, f"{where} [recorder]", "zstd")
    if compression not in {"lz4", "zstd"}:
        raise ConfigError(f"{where} [recorder]: compression {compression!r}; expected lz4 or "
                          "zstd")
    lf = LaunchFile(
        path=p,
        cell=get_field(cell_t, "name", str, f"{where} [cell]", DEFAULT_CELL_NAME),
        entry=get_field(cell_t, "entry", str, f"{where} [cell]", DEFAULT_ENTRY),
        zenoh_config=zpath,
        cell_config=cfg,
        seed=seed,
        scenario=get_field(scen_t, "name", str, f"{where} [scenario]", "workspace"),
        scale=number(scen_t, "scale", 1.0, f"{where} [scenario]", 1e-6),
        lead_in_s=number(scen_t, "lead_in_s", 2.0, f"{where} [scenario]", 0.0),
        warm_up_s=number(scen_t, "warm_up_s", 1.0, f"{where} [scenario]", 0.0),
        cycles=cycles,
        error_timeout_s=number(rc_t, "error_timeout_s", 60.0, f"{where} [rc]", 0.1),
        startup_timeout_s=number(cell_t, "startup_timeout_s", 60.0, f"{where} [cell]", 1.0),
        truth_rate_hz=number(sim_t, "truth_rate_hz", 50.0, f"{where} [sim]", 0.0),
        compression=compression,
        services=services,
        raw=data,
        safety=_safety(rc_t, p, f"{where} [rc]"),
        faults=_faults(table(data, "faults", where), f"{where} [faults]"),
        sim_camera=_sim_camera(sim_t, services, f"{where} [sim]"),
    )
    try:
        lf.transport  # noqa: B018 -- validates cell name and entry endpoint
    except ConfigError as exc:
        raise ConfigError(f"{where} [cell]: {exc}") from None
    from vision_rc.config.via_window import via_frame_period_samples, via_window_ns

    via_window_ns(lf), via_frame_period_samples(lf)  # refused here, not when the services start
    return lf


def _sim_camera(sim_t: dict[str, Any], services: tuple[ServiceSpec, ...], where: str) -> bool:
    """``[sim] camera``: one camera per cell -- the sim's or a camera service."""
    camera = bool(get_field(sim_t, "camera", (bool,), where, True))
    names = {s.name for s in services}
    if camera and "camera" in names:
        raise ConfigError(f"{where}: camera = true (the default) with a camera service in "
                          "[[service]]: both would publish camera/*; set camera = false to "
                          "use the camera service's frames")
    if not camera and "tracker" in names and "camera" not in names:
        raise ConfigError(f"{where}: camera = false and no camera service in [[service]]: "
                          "the tracker would get no frames; add [[service]] name = \"camera\" "
                          "with args = [\"--source\", ...] (remote = true if it runs on "
                          "another host)")
    return camera


def _vector(table_: dict[str, Any], key_: str, size: int, where: str) -> tuple[float, ...] | None:
    value = table_.get(key_)
    if value is None:
        return None
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        value = [value] * size
    if (not isinstance(value, list) or len(value) != size
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)
            or not all(math.isfinite(float(v)) for v in value)):
        raise ConfigError(f"{where}: field {key_!r} must be a number or a list of {size} "
                          f"finite numbers, got {value!r}")
    return tuple(float(v) for v in value)


def _path(table_: dict[str, Any], key_: str, base: Path, where: str) -> Path | None:
    value = get_field(table_, key_, str, where, None)
    if value is None:
        return None
    return Path(value) if Path(value).is_absolute() else base.parent / value


def _safety(rc_t: dict[str, Any], p: Path, where: str) -> RcSafety:
    acc = rc_t.get("joint_acceleration_limit")
    if acc is not None:
        size = len(acc) if isinstance(acc, list) else 1
        limits = _vector(rc_t, "joint_acceleration_limit", size, where)
        if limits is None or not all(v > 0 for v in limits):
            raise ConfigError(f"{where}: joint_acceleration_limit must be positive (rad/s^2), "
                              f"got {acc!r}")
    else:
        limits = None
    patience = get_field(rc_t, "divergence_patience", (int,), where, 2)
    persist = get_field(rc_t, "step_persist", (int,), where, 4)
    if patience < 1:
        raise ConfigError(f"{where}: divergence_patience must be >= 1 cycle, got {patience}")
    if persist < 2:
        raise ConfigError(f"{where}: step_persist must be >= 2 via-points, got {persist}")
    return RcSafety(
        max_deviation_m=number(rc_t, "max_deviation_m", 0.05, where, 1e-6),
        max_deviation_rad=math.radians(number(rc_t, "max_deviation_deg", 5.0, where, 1e-6)),
        joint_acceleration_limit=limits,
        divergence_patience=patience,
        divergence_floor_m=number(rc_t, "divergence_floor_m", 0.001, where, 0.0),
        gate_position_m=number(rc_t, "outlier_gate_m", 0.005, where, 1e-6),
        gate_rotation_rad=math.radians(number(rc_t, "outlier_gate_deg", 2.0, where, 1e-6)),
        step_persist=persist,
        learned=_path(rc_t, "learned", p, where),
        learning=bool(get_field(rc_t, "learning", (bool,), where, True)),
        save_learned=_path(rc_t, "save_learned", p, where),
        gain_schedule=_gain_schedule(rc_t, where),
    )


def _gain_schedule(rc_t: dict[str, Any], where: str) -> GainSchedule:
    value = get_field(rc_t, "gain_schedule", (str,), where, str(GainSchedule.DECREASING))
    if value not in set(GainSchedule):
        raise ConfigError(f"{where}: gain_schedule {value!r}; expected one of "
                          f"{', '.join(GainSchedule)}")
    return GainSchedule(value)


def _faults(f_t: dict[str, Any], where: str) -> FaultInjection:
    hidden = number(f_t, "marker_hidden_share", 0.0, where, 0.0)
    outliers = number(f_t, "tracker_outlier_share", 0.0, where, 0.0)
    for key_, share in (("marker_hidden_share", hidden), ("tracker_outlier_share", outliers)):
        if share > 1.0:
            raise ConfigError(f"{where}: {key_} is a share of frames in [0, 1], got {share}")
    at = f_t.get("camera_bump_at_s")
    bump_at = None if at is None else number(f_t, "camera_bump_at_s", 0.0, where, 0.0)
    move = _vector(f_t, "camera_bump_m", 3, where) or (0.0, 0.0, 0.0)
    turn = _vector(f_t, "camera_bump_deg", 3, where) or (0.0, 0.0, 0.0)
    if bump_at is None and (any(move) or any(turn)):
        raise ConfigError(f"{where}: camera_bump_m/camera_bump_deg need camera_bump_at_s "
                          "(when the camera is bumped, in seconds of sim time)")
    return FaultInjection(hidden, bump_at, (move[0], move[1], move[2]),
                          (math.radians(turn[0]), math.radians(turn[1]), math.radians(turn[2])),
                          outliers)
