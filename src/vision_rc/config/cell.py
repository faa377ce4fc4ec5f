"""The cell configuration (``calib/cell.toml``): robot, rates, scenario, calib files.

Which URDF, which link is the flange, where the robot starts, the controller rate, the
scenario and the other calib files (paths relative to the TOML file). Beyond types and
shapes the loader refuses what is almost surely a slip of units (``Ts = 1`` meant as 1 ms,
a joint angle beyond a turn written in degrees), fields it does not know (a typo would
otherwise fall back to a default silently), a knot span that is not a whole number of
controller periods, and a learning gain outside the nominal stable range ``0 < kp < 2``
(eq. 19 with the ideal loop ``H G = 1``); a gain for a particular robot is checked
against its recorded stability report (:mod:`vision_rc.config.stability`).

``[scenario] path`` is ``"fig15"`` (the built-in curve, the default) or a path file
(``"<file>.csv"``, relative to the cell file; :func:`vision_rc.task.path.load_path_file`
says what it holds and what it refuses). With a file, ``n`` comes from the file: an ``n``
in the cell file (or a launch file's override) that disagrees is refused. ``[scenario]
space`` (optional, ``"workspace"`` or ``"joint"``) states which kind of path the file
must be.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from vision_rc.config.calib import resolve_urdf
from vision_rc.config.paths import DEFAULT_CELL_FILE
from vision_rc.config.stability import check_kp, load_stability_report
from vision_rc.config.validate import check_tables, finite_vector, get_field, read_toml, table
from vision_rc.errors import ConfigError
from vision_rc.task.path import FIG15, PathSpace, load_path_file
from vision_rc.wire.status import Mode

__all__ = [
    "DEFAULT_CELL_FILE",
    "KP_NOMINAL_MAX",
    "CellConfig",
    "EncoderConfig",
    "load_cell_config",
    "validate_cell_config",
]

#: the nominal stable range of the learning gain is 0 < kp < KP_NOMINAL_MAX (eq. 19, HG = 1)
KP_NOMINAL_MAX = 2.0
#: plausible ranges of the cell file's numbers, in the units the fields name
_TS_RANGE_S = (1e-5, 0.1)
_T_MAX_S = 60.0
_CAMERA_RATE_MAX_HZ = 1000.0
_ENCODER_MAX_RAD = 0.01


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
    #: the via-points from a file (``[scenario] path``); None = the Fig. 15 curve
    path_file: Path | None = None

    @property
    def N(self) -> int:
        """Samples per knot span, ``T / Ts``."""
        return round(self.T / self.Ts)


#: the cell file's tables and their fields (anything else is refused: a typo would
#: otherwise fall back to a default without a word)
_CELL_FIELDS: dict[str, tuple[str, ...]] = {
    "robot": ("flange_link", "home", "urdf"),
    "timing": ("Ts",),
    "scenario": ("T", "n", "path", "space"),
    "rc": ("degree", "kp", "r", "stability_report"),
    "sim": ("camera_rate_hz", "encoder", "mode"),
    "sim.encoder": ("noise_rad", "resolution_rad"),
    "files": ("base_T_camera", "camera_T_task", "camera_info", "flange_T_marker", "marker",
              "sim_truth"),
}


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
    if cfg.path_file is not None:
        path = load_path_file(cfg.path_file, degree=cfg.degree)
        if path.n != cfg.n:
            raise ConfigError(f"{w}: [scenario] n = {cfg.n!r} but the path file "
                              f"{cfg.path_file} holds {path.n} via-points; with a path file n "
                              f"comes from the file (n = {path.n}, or leave n out)")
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
            "(vision_rc.config.stability.save_stability_report)")
    if cfg.mode not in set(Mode):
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


def _scenario_path(scenario: dict[str, object], base: Path, degree: int,
                   where: str) -> tuple[Path | None, int]:
    """``[scenario] path`` (None = Fig. 15) and ``n`` (from the file when one is named)."""
    w = f"{where} [scenario]"
    name = get_field(scenario, "path", str, w, FIG15)
    space_raw = get_field(scenario, "space", str, w, None)
    if space_raw is not None and space_raw not in set(PathSpace):
        raise ConfigError(f"{where}: [scenario] space = {space_raw!r}; expected "
                          f"{' or '.join(repr(str(s)) for s in PathSpace)}")
    n_raw = get_field(scenario, "n", int, w, None)
    if name == FIG15:
        if space_raw == PathSpace.JOINT:
            raise ConfigError(f"{where}: [scenario] space = 'joint' needs a joint-space path "
                              "file (path = \"<file>.csv\" with a header q1,...,qN); fig15 "
                              "is a task-frame curve")
        return None, 60 if n_raw is None else n_raw
    if not name.lower().endswith(".csv"):
        raise ConfigError(f"{where}: [scenario] path = {name!r}; expected \"{FIG15}\" (the "
                          "built-in curve) or a path file \"<file>.csv\" relative to the cell "
                          "file")
    file = Path(name) if Path(name).is_absolute() else base / name
    try:
        path = load_path_file(file, degree=degree if isinstance(degree, int) else 3,
                              space=space_raw)
    except ConfigError as exc:
        raise ConfigError(f"{where}: [scenario] path: {exc}") from None
    if n_raw is not None and n_raw != path.n:
        raise ConfigError(f"{where}: [scenario] n = {n_raw} but the path file {file} holds "
                          f"{path.n} via-points; with a path file n comes from the file (set n = "
                          f"{path.n} or leave n out)")
    return file, path.n


def load_cell_config(path: str | Path = DEFAULT_CELL_FILE) -> CellConfig:
    """Load and validate a cell TOML file (checks: :func:`validate_cell_config`)."""
    p = Path(path).resolve()
    data = read_toml(p)
    base = p.parent
    where = str(p)
    check_tables(data, _CELL_FIELDS, where, "a cell file")
    robot, timing, scenario, rc = (table(data, name, where)
                                   for name in ("robot", "timing", "scenario", "rc"))
    sim, files = table(data, "sim", where), table(data, "files", where)
    urdf = resolve_urdf(get_field(robot, "urdf", str, f"{where} [robot]"), base,
                        f"{where} [robot] urdf")
    flange = get_field(robot, "flange_link", str, f"{where} [robot]")
    home_raw = get_field(robot, "home", list, f"{where} [robot]", None)
    home = None
    if home_raw is not None:
        home = finite_vector(home_raw, len(home_raw), f"{where} [robot]", "home")
    Ts = float(get_field(timing, "Ts", (int, float), f"{where} [timing]", 0.001))
    T = float(get_field(scenario, "T", (int, float), f"{where} [scenario]", 0.5))
    degree = get_field(rc, "degree", int, f"{where} [rc]", 3)
    path_file, n = _scenario_path(scenario, base, degree, where)
    kp = float(get_field(rc, "kp", (int, float), f"{where} [rc]", 1.0))
    r = get_field(rc, "r", int, f"{where} [rc]", 4)
    mode = get_field(sim, "mode", str, f"{where} [sim]", "lockstep")
    rate = float(get_field(sim, "camera_rate_hz", (int, float), f"{where} [sim]", 0.0))
    enc = sim.get("encoder", {})
    if not isinstance(enc, dict):
        raise ConfigError(f"{where}: [sim.encoder] must be a table")
    w_enc = f"{where} [sim.encoder]"
    encoder = EncoderConfig(
        resolution_rad=float(get_field(enc, "resolution_rad", (int, float), w_enc, 0.0)),
        noise_rad=float(get_field(enc, "noise_rad", (int, float), w_enc, 0.0)))

    def file(key: str, default: str) -> Path:
        name = get_field(files, key, str, f"{where} [files]", default)
        fp = Path(name)
        return fp if fp.is_absolute() else base / fp

    report_name = get_field(rc, "stability_report", str, f"{where} [rc]", None)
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
        path_file=path_file,
    )
    validate_cell_config(cfg, where)
    return cfg


