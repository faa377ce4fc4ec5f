"""Bad input on disk (issue 7): every calib, cell and launch file with one field broken.

Each case copies the real ``calib/`` (and ``services/cell.toml``) into tmp, breaks one
field of one file, and asserts that the loaders the services use refuse it at start with
a :class:`ConfigError` naming the file, the field and what would be right. The learning
gain is checked twice: the cell file against the nominal range ``0 < kp < 2``, and a
robot's own gain against the stability_report of cycles recorded on it.
"""

from __future__ import annotations

import re
import shutil
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from vision_rc.apps.lagdemo import closed_yz_path
from vision_rc.apps.preflight import check_cell, check_kp, check_launch_file, main
from vision_rc.config.calib import load_transform
from vision_rc.config.cell import (
    DEFAULT_CELL_FILE,
    KP_NOMINAL_MAX,
    load_cell_config,
    validate_cell_config,
)
from vision_rc.core import BSplineGenerator, BSplineRC, sample_periodic, stability_report
from vision_rc.errors import ConfigError
from vision_rc.plants.lagged import LaggedPlant, LaggedPlantConfig
from vision_rc.sim.truth import load_sim_truth
from vision_rc.task.schedule import Schedule

pytestmark = pytest.mark.faults

CALIB = DEFAULT_CELL_FILE.parent
LAUNCH_FILE = CALIB.parent / "services" / "cell.toml"


@pytest.fixture
def calib(tmp_path: Path) -> Path:
    """A copy of the checkout's calib/ (the cell file's relative paths still resolve)."""
    dest = tmp_path / "calib"
    shutil.copytree(CALIB, dest)
    return dest


def break_line(path: Path, pattern: str, replacement: str) -> Path:
    """Replace the one line of ``path`` matching ``pattern`` (a regex) by ``replacement``."""
    text = path.read_text()
    new, count = re.subn(pattern, replacement, text, count=1, flags=re.MULTILINE)
    assert count == 1, f"{pattern!r} not found in {path}"
    path.write_text(new)
    return path


def refused(load: Callable[[], object], *fragments: str) -> str:
    """Assert ``load()`` raises ConfigError whose message holds every fragment."""
    with pytest.raises(ConfigError) as info:
        load()
    message = str(info.value)
    for fragment in fragments:
        assert fragment in message, f"{fragment!r} not in: {message}"
    return message


def test_the_shipped_files_pass_every_check() -> None:
    cfg = check_cell(DEFAULT_CELL_FILE, truth=True)
    assert cfg.N * cfg.Ts == pytest.approx(cfg.T)
    check_launch_file(LAUNCH_FILE, truth=True)
    assert main([str(DEFAULT_CELL_FILE), str(LAUNCH_FILE), "--truth"]) == 0


# ------------------------------------------------------------------ the cell file

CELL_FAULTS = [
    # (id, line pattern, replacement, fragments the message must hold)
    ("missing flange_link", r"^flange_link = .*$", "",
     ["[robot]", "missing field 'flange_link'"]),
    ("typo in a field name", r"^kp = 1.0$", "kP = 1.0",
     ["[rc]", "unknown field(s) ['kP'] (did you mean 'kp' for 'kP'?)", "takes degree, kp, r"]),
    ("unknown table", r"^\[timing\]$", "[timings]",
     ["['timings'] at the top level (did you mean 'timing' for 'timings'?)", "[timing]"]),
    ("Ts in ms", r"^Ts = 0.001 .*$", "Ts = 1",
     ["[timing] Ts = 1 s", "Ts is in seconds (1 ms is Ts = 0.001)"]),
    ("T in ms", r"^T = 0.5 .*$", "T = 500",
     ["[scenario] T = 500 s", "T is in seconds (500 ms is T = 0.5)"]),
    ("T/Ts not an integer", r"^T = 0.5 .*$", "T = 0.2505",
     ["[scenario] T = 0.2505 s", "T/Ts = 250.5, not an integer", "use T = 0.25 s or T = 0.251 s"]),
    ("T as a string", r"^T = 0.5 .*$", 'T = "0.5"',
     ["[scenario]", "field 'T' must be"]),
    ("kp at the nominal bound", r"^kp = 1.0$", "kp = 2.0",
     ["[rc] kp = 2.0", "nominal stable range 0 < kp < 2", "[rc] stability_report"]),
    ("kp negative", r"^kp = 1.0$", "kp = -0.5",
     ["[rc] kp = -0.5", "0 < kp < 2"]),
    ("even degree", r"^degree = 3$", "degree = 4",
     ["[rc] degree must be odd", "got 4"]),
    ("r wider than the path", r"^r = 4 .*$", "r = 40",
     ["[rc] r = 40 spans 81 via-points", "n = 60", "use r <= 29"]),
    ("n too small", r"^n = 60 .*$", "n = 3",
     ["[scenario] n = 3", "need an integer n >= 4"]),
    ("n not an integer", r"^n = 60 .*$", "n = 60.5",
     ["[scenario]", "field 'n' must be int"]),
    ("home in degrees", r"^home = .*$", "home = [0.0, 20.0, -31.5, 0.0, 11.5, 0.0]",
     ["[robot] home", "home is in rad", "if these are degrees write [0.0, 0.349066, -0.549779"]),
    ("home not numbers", r"^home = .*$", 'home = [0.0, "up", 0.0, 0.0, 0.0, 0.0]',
     ["[robot]", "home must be a list of 6 numbers"]),
    ("unknown sim mode", r'^mode = "lockstep" .*$', 'mode = "fast"',
     ["[sim] mode must be 'lockstep' or 'realtime'", "'fast'"]),
    ("camera rate out of range", r"^camera_rate_hz = 10.0 .*$", "camera_rate_hz = 10000.0",
     ["[sim] camera_rate_hz = 10000.0", "0..1000 Hz"]),
    ("encoder resolution in degrees", r"^resolution_rad = 6e-8 .*$", "resolution_rad = 0.5",
     ["[sim.encoder] resolution_rad = 0.5", "0..0.01 rad"]),
    ("missing URDF", r'^urdf = .*$', 'urdf = "robots/nowhere.urdf"',
     ["[robot] urdf", "does not exist", "vision_rc:urdf/<file>"]),
    ("path neither fig15 nor a CSV file", r"^n = 60 .*$", 'path = "curve.txt"',
     ["[scenario]", "path = 'curve.txt'", 'expected "fig15"', '"<file>.csv"']),
    ("missing path file", r"^n = 60 .*$", 'path = "nowhere.csv"',
     ["[scenario] path", "nowhere.csv", "cannot read the path file"]),
    ("n disagrees with the path file", r"^n = 60 .*$",
     'n = 60\npath = "paths/rounded_rectangle.csv"',
     ["[scenario] n = 60 but the path file", "holds 40 via-points", "set n = 40 or leave n out"]),
    ("unknown path space", r"^n = 60 .*$", 'space = "cartesian"',
     ["[scenario] space = 'cartesian'", "'workspace' or 'joint'"]),
    ("joint space without a joint path", r"^n = 60 .*$", 'space = "joint"',
     ["space = 'joint' needs a joint-space path file", "q1,...,qN"]),
    ("a task path where the cell says joint", r"^n = 60 .*$",
     'path = "paths/rounded_rectangle.csv"\nspace = "joint"',
     ["[scenario] path", "a workspace path", "where a joint path is needed"]),
]


@pytest.mark.parametrize(("pattern", "replacement", "fragments"),
                         [c[1:] for c in CELL_FAULTS], ids=[c[0] for c in CELL_FAULTS])
def test_a_broken_cell_file_is_refused_naming_file_field_and_fix(
        calib: Path, pattern: str, replacement: str, fragments: list[str]) -> None:
    path = break_line(calib / "cell.toml", pattern, replacement)
    refused(lambda: load_cell_config(path), str(path), *fragments)
    assert main([str(path)]) == 2


def test_a_config_changed_in_code_is_held_to_the_same_rules() -> None:
    import dataclasses

    cfg = load_cell_config()
    validate_cell_config(cfg)
    refused(lambda: validate_cell_config(dataclasses.replace(cfg, kp=KP_NOMINAL_MAX)),
            str(cfg.path), "0 < kp < 2")
    refused(lambda: validate_cell_config(dataclasses.replace(cfg, T=0.3333)),
            "T/Ts = 333.3", "use T = 0.333 s or T = 0.334 s")


def test_home_with_the_wrong_number_of_joints_is_refused_before_start(calib: Path) -> None:
    path = break_line(calib / "cell.toml", r"^home = .*$", "home = [0.0, 0.35, -0.55, 0.0, 0.2]")
    load_cell_config(path)  # a shape only the URDF can judge
    refused(lambda: check_cell(path), str(path), "[robot] home", "5 joint angles",
            "has 6 joints", "give 6")


def test_home_outside_the_joint_limits_is_refused_before_start(calib: Path) -> None:
    path = break_line(calib / "cell.toml", r"^home = .*$",
                      "home = [0.0, 0.35, -0.55, 0.0, 6.0, 0.0]")
    refused(lambda: check_cell(path), "[robot] home", "6 rad is outside its URDF limits")


def test_a_cell_file_naming_a_missing_calib_file_is_refused_before_start(calib: Path) -> None:
    (calib / "flange_T_marker.yaml").unlink()
    refused(lambda: check_cell(calib / "cell.toml"), str(calib / "flange_T_marker.yaml"),
            "cannot read")


def test_every_problem_is_listed_at_once(calib: Path) -> None:
    break_line(calib / "base_T_camera.yaml", r"^child: camera$", "child: camera_link")
    break_line(calib / "marker.yaml", r"^side_m: 0.150$", "side_m: 150")
    message = refused(lambda: check_cell(calib / "cell.toml"), "2 problem(s) before start",
                      "base_T_camera.yaml", "marker.yaml")
    assert message.count("\n  - ") == 2


# ------------------------------------------------------------------ transform files

TRANSFORM_FAULTS = [
    ("translation in mm", r"^- 2.192$", "- 2192.0",
     ["translation_m [2192.0, 0.012, 1.016]", "translation_m is in metres",
      "if these are millimetres write [2.192, 1.2e-05, 0.001016]"]),
    ("missing child", r"^child: camera$", "",
     ["missing field 'child'", "translation_m [x, y, z]"]),
    ("wrong frame", r"^parent: base$", "parent: world",
     ["field 'parent' is 'world', expected 'base'"]),
    ("typo in a field name", r"^translation_m:$", "translation_mm:",
     ["unknown field(s) ['translation_mm'] (did you mean 'translation_m'",
      "translation_m [x, y, z] (m)"]),
    ("quaternion not unit", r"^- 0.4889735710226739$", "- 0.5889735710226739",
     ["quaternion_xyzw must have unit norm", "normalise it"]),
    ("quaternion too short", r"^- -0.510788456057235\n", "",
     ["quaternion_xyzw must be a list of 4 numbers"]),
    ("not a number", r"^- 0.012$", "- .nan",
     ["translation_m must be finite"]),
]


@pytest.mark.parametrize(("pattern", "replacement", "fragments"),
                         [c[1:] for c in TRANSFORM_FAULTS], ids=[c[0] for c in TRANSFORM_FAULTS])
def test_a_broken_transform_file_is_refused_naming_file_field_and_fix(
        calib: Path, pattern: str, replacement: str, fragments: list[str]) -> None:
    path = break_line(calib / "base_T_camera.yaml", pattern, replacement)
    refused(lambda: load_transform(path, "base", "camera"), str(path), *fragments)
    refused(lambda: check_cell(calib / "cell.toml"), str(path), *fragments)


# ------------------------------------------------------------------ the sim's truth

TRUTH_FAULTS = [
    ("missing true transform", lambda d: d.pop("flange_T_marker"),
     ["missing field 'flange_T_marker' (the true transform)"]),
    ("typo in a section", lambda d: d.__setitem__("payloads", d.pop("payload")),
     ["unknown field(s) ['payloads'] (did you mean 'payload'"]),
    ("payload CoM in mm", lambda d: d["payload"].__setitem__("com_m", [80.0, 0.0, 0.0]),
     ["payload: com_m [80.0, 0.0, 0.0]", "com_m is in metres", "write [0.08, 0.0, 0.0]"]),
    ("drive bandwidth zero", lambda d: d["drive"].__setitem__("bandwidth_hz", 0.0),
     ["drive: bandwidth_hz", "must be > 0"]),
    ("unknown drive field", lambda d: d["drive"].__setitem__("bandwith_hz", 8.0),
     ["drive: unknown field(s) ['bandwith_hz'] (did you mean 'bandwidth_hz'"]),
    ("camera in mm", lambda d: d["base_T_camera"].__setitem__("translation_m", [2200, 0, 1000]),
     ["base_T_camera: translation_m [2200.0, 0.0, 1000.0]", "write [2.2, 0.0, 1.0]"]),
    ("joint placement in mm", lambda d: d["joint_placement"].__setitem__("position_m", 1.0),
     ["joint_placement: position_m = 1", "in 0..0.05 m", "1 mm is 0.001"]),
    ("joint placement in degrees", lambda d: d["joint_placement"].__setitem__("rotation_rad", 0.5),
     ["joint_placement: rotation_rad = 0.5", "if this is degrees write 0.00872665"]),
    ("payload in grams", lambda d: d["payload"].__setitem__("mass_kg", 3000.0),
     ["payload: mass_kg = 3000 is more than 100 kg"]),
    ("gravity with a sign", lambda d: d.__setitem__("gravity", -9.81),
     ["gravity = -9.81 must be the magnitude in m/s^2"]),
]


@pytest.mark.parametrize(("mutate", "fragments"), [c[1:] for c in TRUTH_FAULTS],
                         ids=[c[0] for c in TRUTH_FAULTS])
def test_a_broken_sim_truth_is_refused_naming_file_field_and_fix(
        calib: Path, mutate: Callable[[dict], object], fragments: list[str]) -> None:
    path = calib / "sim_truth.yaml"
    data = yaml.safe_load(path.read_text())
    mutate(data)
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    refused(lambda: load_sim_truth(path), str(path), *fragments)
    refused(lambda: check_cell(calib / "cell.toml", truth=True), str(path), *fragments)
    check_cell(calib / "cell.toml")  # the tracker's and rc's hosts never read it


# ------------------------------------------------------------------ camera and marker
# (the loaders are vision_rc.vision's; these check them from outside, through preflight)

CAMERA_FAULTS = [
    ("camera matrix of 8 numbers", r"^  data: \[570.0, 0.0, 319.5, 0.0, 570.0, 239.5, 0.0, 0.0, "
     r"1.0\]$", "  data: [570.0, 0.0, 319.5, 0.0, 570.0, 239.5, 0.0, 0.0]",
     ["camera_matrix.data must have 9 numbers"]),
    ("missing image width", r"^image_width: 640$", "",
     ["image_width", "camera_matrix.data (9 numbers, row-major)"]),
    ("negative focal length", r"^  data: \[570.0, 0.0, 319.5, 0.0, 570.0,", "  data: [-570.0, 0.0, "
     "319.5, 0.0, 570.0,", ["fx, fy > 0", "fx=-570.0"]),
    ("principal point outside the image", r"319.5, 0.0, 570.0, 239.5,",
     "3195.0, 0.0, 570.0, 2395.0,",
     ["principal point (cx, cy) = (3195, 2395) px", "outside the 640x480 image",
      "expected about (319.5, 239.5)"]),
    ("unknown distortion model", r"^distortion_model: plumb_bob$", "distortion_model: fisheye9",
     ["distortion_model 'fisheye9' is not supported", "plumb_bob or rational_polynomial"]),
    ("distortion of 2 numbers", r"^  data: \[0.0, 0.0, 0.0, 0.0, 0.0\]$", "  data: [0.1, 0.2]",
     ["distortion_coefficients.data has 2 numbers", "OpenCV takes 4, 5"]),
    ("image width not whole pixels", r"^image_width: 640$", "image_width: 640.7",
     ["image_width must be a whole number of pixels, got 640.7"]),
    ("projection disagrees with K", r"^  data: \[570.0, 0.0, 319.5, 0.0, 0.0, 570.0,",
     "  data: [600.0, 0.0, 319.5, 0.0, 0.0, 570.0,",
     ["projection_matrix.data", "disagrees with camera_matrix.data", "must equal K: [570.0"]),
]


@pytest.mark.parametrize(("pattern", "replacement", "fragments"),
                         [c[1:] for c in CAMERA_FAULTS], ids=[c[0] for c in CAMERA_FAULTS])
def test_a_broken_camera_file_is_refused_before_start(
        calib: Path, pattern: str, replacement: str, fragments: list[str]) -> None:
    path = break_line(calib / "camera_info.yaml", pattern, replacement)
    refused(lambda: check_cell(calib / "cell.toml"), str(path), *fragments)


MARKER_FAULTS = [
    ("side in mm", r"^side_m: 0.150$", "side_m: 150",
     ["side_m = 150 is more than 1 m", "side_m is in metres", "write side_m: 0.15"]),
    ("id not in the dictionary", r"^id: 42$", "id: 300",
     ["marker id 300 is not in DICT_6X6_250", "ids 0..249"]),
    ("unknown dictionary", r"^dictionary: DICT_6X6_250$", "dictionary: DICT_6X6_2500",
     ["unknown ArUco dictionary 'DICT_6X6_2500'", "DICT_6X6_250"]),
    ("missing side", r"^side_m: 0.150$", "",
     ["side_m (m)", "KeyError('side_m')"]),
    ("id not a whole number", r"^id: 42$", "id: 42.7",
     ["id must be a whole number (the ArUco marker id), got 42.7"]),
]


@pytest.mark.parametrize(("pattern", "replacement", "fragments"),
                         [c[1:] for c in MARKER_FAULTS], ids=[c[0] for c in MARKER_FAULTS])
def test_a_broken_marker_file_is_refused_before_start(
        calib: Path, pattern: str, replacement: str, fragments: list[str]) -> None:
    path = break_line(calib / "marker.yaml", pattern, replacement)
    refused(lambda: check_cell(calib / "cell.toml"), str(path), *fragments)


# ------------------------------------------------------------------ the launch file

@pytest.fixture
def launch(tmp_path: Path, calib: Path) -> Path:
    services = tmp_path / "services"
    services.mkdir()
    shutil.copy(LAUNCH_FILE, services / "cell.toml")
    return services / "cell.toml"


def test_a_launch_file_override_beyond_the_nominal_kp_range_is_refused(launch: Path) -> None:
    break_line(launch, r"^kp = 1.0 .*$", "kp = 2.5")
    refused(lambda: check_launch_file(launch), str(launch), "kp = 2.5", "0 < kp < 2")
    assert main([str(launch)]) == 2


@pytest.mark.parametrize(("pattern", "replacement"), [(r"^kp = 1.0 .*$", "kp = 2.5"),
                                                      (r"^T = 0.25 .*$", "T = 500")],
                         ids=["kp 2.5", "T in ms"])
def test_the_services_own_loader_refuses_a_bad_launch_override(launch: Path, pattern: str,
                                                               replacement: str) -> None:
    from vision_rc.config.launch import load_launch_file

    break_line(launch, pattern, replacement)
    with pytest.raises(ConfigError):
        load_launch_file(launch)


def test_a_launch_file_knot_span_that_is_not_whole_periods_is_refused(launch: Path) -> None:
    break_line(launch, r"^T = 0.25 .*$", "T = 0.2504")
    refused(lambda: check_launch_file(launch), str(launch), "T = 0.2504 s",
            "positive integer multiple of Ts")


def test_a_launch_file_naming_a_missing_cell_file_is_refused(launch: Path) -> None:
    break_line(launch, r'^config = .*$', 'config = "../calib/cell-nowhere.toml"')
    refused(lambda: check_launch_file(launch), "cell-nowhere.toml", "cannot read")


def test_a_typo_in_a_launch_file_field_is_refused(launch: Path) -> None:
    break_line(launch, r"^kp = 1.0 .*$", "kP = 2.5")
    refused(lambda: check_launch_file(launch), str(launch), "[rc]", "'kP'", "kp")


# ------------------------------------------------------------------ kp and the recorded loop

def run_lagged_axis(kp: float, cycles: int, *, n: int = 30, N: int = 100,
                    f_n: float = 6.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The learning law on a lagging 2-axis plant (6 Hz loop at T = 0.1 s): the control
    points applied and the via-points measured per cycle, and the knot RMS per cycle."""
    d = 3
    clock = Schedule.in_process(n, N, d)
    via = closed_yz_path(n)
    rc = BSplineRC(via, degree=d, kp=kp, r=4, seam="continuous")
    desired = sample_periodic(rc.nominal_control_points, d, N)
    plant = LaggedPlant(LaggedPlantConfig(f_n=f_n, zeta=0.7, gain=0.97, Ts=1e-3), dim=2,
                        initial=desired[clock.path_phase(0)])
    gen = BSplineGenerator.periodic_start(rc.nominal_control_points, N, degree=d)
    applied = np.zeros((cycles, n, 2))
    measured = np.zeros((cycles, n, 2))
    for knot in range(clock.end_knot(cycles)):
        c_point, i_point = divmod(knot, n)
        cp = rc.next_control_point()
        if c_point < cycles:
            applied[c_point, i_point] = cp
        y = plant.step(gen.push(cp))
        at = clock.via_at(knot * N)
        if at is None:
            continue
        c, i = at
        measured[c, i] = y[0]
        rc.observe(c, i, via[i] - y[0])
    rms = np.sqrt(np.mean(np.sum((via[None] - measured) ** 2, axis=2), axis=1))
    return applied, measured, rms


@pytest.fixture(scope="module")
def lagging_robot_report():
    applied, measured, _ = run_lagged_axis(1.0, 2)
    return stability_report(applied, measured, degree=3, r=4, kp=1.0)


def test_kp_inside_the_nominal_range_but_beyond_the_robots_bound_is_refused(
        lagging_robot_report) -> None:
    report = lagging_robot_report
    assert 1.0 < report.kp_max < KP_NOMINAL_MAX  # this robot lowers the bound
    kp_bad = 0.5 * (report.kp_max + KP_NOMINAL_MAX)
    message = refused(lambda: check_kp(kp_bad, report, "new robot"), "new robot: ",
                      f"kp = {kp_bad:g}", f"0 < kp < {report.kp_max:.4g}", "Use kp = ")
    suggested = float(re.search(r"Use kp = ([0-9.]+)", message).group(1))
    assert 0 < suggested < report.kp_max
    assert check_kp(suggested, report) < 1.0
    refused(lambda: check_kp(kp_bad, report.kp_max), f"0 < kp < {report.kp_max:.4g}",
            f"use kp = {0.5 * report.kp_max:.3g}")
    refused(lambda: check_kp(float("nan"), report), "kp must be a finite number")


def test_the_refused_kp_really_diverges_and_the_accepted_one_converges(
        lagging_robot_report) -> None:
    report = lagging_robot_report
    kp_bad = 0.5 * (report.kp_max + KP_NOMINAL_MAX)
    factor = check_kp(1.0, report)
    _, _, rms_good = run_lagged_axis(1.0, 16)
    _, _, rms_bad = run_lagged_axis(kp_bad, 16)
    assert np.all(np.diff(rms_good) < 0)  # decays every cycle
    assert rms_good[-1] < 0.01 * rms_good[0]
    # per-cycle decay no slower than the report's bound, after the first transient cycle
    assert np.max(rms_good[2:] / rms_good[1:-1]) <= factor + 0.05
    assert rms_bad[-1] > 1.5 * np.min(rms_bad)  # grows again: the bound was real
    assert rms_bad[-1] > 100 * rms_good[-1]


def test_the_cli_checks_a_kp_against_a_measured_bound(calib: Path, capsys) -> None:
    assert main([str(calib / "cell.toml"), "--kp-max", "1.3"]) == 0
    assert "kp/kp_max = 0.769" in capsys.readouterr().out
    assert main([str(calib / "cell.toml"), "--kp-max", "0.8"]) == 2
    err = capsys.readouterr().err
    assert "kp = 1 is outside this robot's stable range 0 < kp < 0.8" in err
    assert str(calib / "cell.toml") in err


# ------------------------------------------------------------------ a recorded report on disk

def with_recorded_report(calib: Path, report, kp: str = "1.0") -> Path:
    """The cell file set up for the recorded robot (n = 30, T = 0.1 s) naming its report."""
    from vision_rc.config.stability import save_stability_report

    save_stability_report(calib / "robot-stability.json", report, degree=3, r=4, n=30,
                          T=0.1, kp=1.0, metadata={"plant": "lagged 6 Hz"})
    path = calib / "cell.toml"
    break_line(path, r"^n = 60 .*$", "n = 30")
    break_line(path, r"^T = 0.5 .*$", "T = 0.1")
    break_line(path, r"^kp = 1.0$", f"kp = {kp}")
    break_line(path, r"^r = 4 .*$", 'r = 4\nstability_report = "robot-stability.json"')
    return path


def test_a_recorded_report_round_trips(tmp_path: Path, lagging_robot_report) -> None:
    from vision_rc.config.stability import load_stability_report, save_stability_report

    save_stability_report(tmp_path / "s.json", lagging_robot_report, degree=3, r=4, n=30,
                          T=0.1, kp=1.0)
    recorded = load_stability_report(tmp_path / "s.json")
    assert recorded.report.kp_max == lagging_robot_report.kp_max
    np.testing.assert_array_equal(recorded.report.loop, lagging_robot_report.loop)
    assert check_kp(1.0, recorded) == check_kp(1.0, lagging_robot_report)


def test_a_cell_naming_its_robots_report_refuses_a_kp_that_robot_would_not_take(
        calib: Path, lagging_robot_report) -> None:
    kp_max = lagging_robot_report.kp_max
    cfg = load_cell_config(with_recorded_report(calib, lagging_robot_report))
    assert cfg.stability_report == calib / "robot-stability.json"
    shutil.copytree(calib, calib.parent / "bad")
    bad = calib.parent / "bad" / "cell.toml"
    break_line(bad, r"^kp = 1.0$", "kp = 1.8")  # inside 0 < kp < 2, beyond this robot's bound
    refused(lambda: load_cell_config(bad), str(bad), "[rc] kp (against",
            "robot-stability.json", f"0 < kp < {kp_max:.4g}", "Use kp = 1.02")
    assert main([str(bad)]) == 2


def test_a_recorded_report_from_another_loop_is_refused(calib: Path,
                                                       lagging_robot_report) -> None:
    path = with_recorded_report(calib, lagging_robot_report)
    break_line(path, r"^degree = 3$", "degree = 5")
    refused(lambda: load_cell_config(path), "[rc] stability_report",
            "with degree = 3, but the cell runs degree = 5", "record the robot again")


@pytest.mark.parametrize(("mutate", "fragment"), [
    (lambda text: "{not json", "not valid JSON"),
    (lambda text: text.replace("vision_rc.stability_report/1", "other/1"),
     "field 'format' must be 'vision_rc.stability_report/1'"),
    (lambda text: text.replace('"kp_max"', '"kp_maximum"'), "missing field(s) ['kp_max']"),
], ids=["not json", "wrong format", "missing kp_max"])
def test_a_broken_recorded_report_is_refused(calib: Path, lagging_robot_report, mutate,
                                             fragment: str) -> None:
    path = with_recorded_report(calib, lagging_robot_report)
    report = calib / "robot-stability.json"
    report.write_text(mutate(report.read_text()))
    refused(lambda: load_cell_config(path), str(report), fragment)


def test_the_cli_checks_a_kp_against_a_recorded_report(calib: Path, lagging_robot_report,
                                                       capsys) -> None:
    from vision_rc.config.stability import save_stability_report

    report = calib.parent / "robot.json"
    save_stability_report(report, lagging_robot_report, degree=3, r=4, n=30, T=0.1, kp=1.0)
    path = calib / "cell.toml"
    break_line(path, r"^n = 60 .*$", "n = 30")
    break_line(path, r"^T = 0.5 .*$", "T = 0.1")
    assert main([str(path), "--stability", str(report)]) == 0
    assert "predicted error factor 0.826 per cycle" in capsys.readouterr().out
    break_line(path, r"^kp = 1.0$", "kp = 1.8")
    assert main([str(path), "--stability", str(report)]) == 2
    assert "outside this robot's stable range" in capsys.readouterr().err


# ------------------------------------------------------------------ fuzz: one leaf, any value
# Any single field of any calib file set to any YAML/TOML value: the loaders either accept
# it (the value was valid) or refuse it with a ConfigError naming the file -- never another
# exception, whatever the value. The calib loaders themselves (calib.py) are held to that
# directly; the vision loaders through preflight, which names the file for them.

FUZZ = settings(max_examples=150, deadline=None, derandomize=True,
                suppress_health_check=[HealthCheck.function_scoped_fixture,
                                       HealthCheck.too_slow])

YAML_VALUES = st.one_of(
    st.none(), st.booleans(), st.integers(-10**20, 10**20),
    st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=12),
    st.lists(st.floats(allow_nan=True, allow_infinity=True), max_size=6),
    st.lists(st.one_of(st.none(), st.text(max_size=3), st.integers()), max_size=4),
    st.dictionaries(st.text(max_size=4), st.integers(), max_size=2))


def _leaf_paths(node: object, path: tuple = ()) -> list[tuple]:
    out = []
    if isinstance(node, dict):
        for k, v in node.items():
            out += [(*path, k), *_leaf_paths(v, (*path, k))]
    elif isinstance(node, list):
        for i, v in enumerate(node):
            out += [(*path, i), *_leaf_paths(v, (*path, i))]
    return out


def _mutated_yaml(name: str, data: st.DataObject) -> str:
    doc = yaml.safe_load((CALIB / name).read_text())
    path = data.draw(st.sampled_from(_leaf_paths(doc)), label="field")
    node = doc
    for k in path[:-1]:
        node = node[k]
    if data.draw(st.booleans(), label="delete"):
        del node[path[-1]]
    else:
        node[path[-1]] = data.draw(YAML_VALUES, label="value")
    return yaml.safe_dump(doc)


def _only_config_errors(load: Callable[[], object], path: Path) -> None:
    try:
        load()
    except ConfigError as exc:
        assert str(path) in str(exc)


@pytest.mark.parametrize("name", ["base_T_camera.yaml", "sim_truth.yaml"])
@FUZZ
@given(data=st.data())
def test_fuzz_the_calib_loaders_refuse_with_a_config_error_only(tmp_path: Path, name: str,
                                                               data: st.DataObject) -> None:
    path = tmp_path / name
    path.write_text(_mutated_yaml(name, data))
    load = {"base_T_camera.yaml": lambda: load_transform(path, "base", "camera"),
            "sim_truth.yaml": lambda: load_sim_truth(path)}[name]
    _only_config_errors(load, path)


CELL_VALUES = st.one_of(
    st.sampled_from(["nan", "inf", "-inf", "true", '""', "[]", "{a = 1}", "1979-05-27",
                     '["a"]', "[1.0]", "0", "-1"]),
    st.integers(-10**12, 10**12).map(str),
    st.floats(allow_nan=False, allow_infinity=False).map(repr),
    st.text(alphabet="abcxyz_./:", max_size=10).map(lambda t: f'"{t}"'),
    st.lists(st.floats(-10, 10), max_size=8).map(lambda v: "[" + ", ".join(map(repr, v)) + "]"))


@FUZZ
@given(data=st.data())
def test_fuzz_the_cell_file_refuses_with_a_config_error_only(tmp_path: Path,
                                                            data: st.DataObject) -> None:
    lines = DEFAULT_CELL_FILE.read_text().splitlines()
    fields = [i for i, line in enumerate(lines) if re.match(r"^\w+ = ", line)]
    i = data.draw(st.sampled_from(fields), label="line")
    name = lines[i].split(" = ", 1)[0]
    lines[i] = (f"{name} = {data.draw(CELL_VALUES, label='value')}"
                if data.draw(st.booleans(), label="keep") else "")
    shutil.copytree(CALIB, tmp_path / "calib", dirs_exist_ok=True)
    path = tmp_path / "calib" / "cell.toml"
    path.write_text("\n".join(lines) + "\n")
    try:
        cfg = load_cell_config(path)
    except ConfigError as exc:
        assert str(path) in str(exc)
        return
    validate_cell_config(cfg)  # what loads is consistent
    assert np.isfinite([cfg.Ts, cfg.T, cfg.kp, cfg.camera_rate_hz]).all()


@pytest.mark.parametrize("name", ["camera_info.yaml", "marker.yaml", "flange_T_marker.yaml",
                                  "sim_truth.yaml"])
@FUZZ
@given(data=st.data())
def test_fuzz_preflight_refuses_every_calib_file_with_a_config_error_naming_it(
        tmp_path: Path, name: str, data: st.DataObject) -> None:
    shutil.copytree(CALIB, tmp_path / "calib", dirs_exist_ok=True)
    path = tmp_path / "calib" / name
    path.write_text(_mutated_yaml(name, data))
    _only_config_errors(lambda: check_cell(tmp_path / "calib" / "cell.toml", truth=True), path)


def test_camera_info_with_distortion_as_a_plain_list_is_read_as_that_list(calib: Path) -> None:
    from vision_rc.vision.intrinsics import load_camera

    path = break_line(calib / "camera_info.yaml", r"^distortion_coefficients:$",
                      "distortion_coefficients: [0.01, 0.0, 0.0, 0.0, 0.0]\nunused_block:")
    assert load_camera(path).distortion == (0.01, 0.0, 0.0, 0.0, 0.0)
    path.write_text(path.read_text().replace("[0.01, 0.0, 0.0, 0.0, 0.0]", "[0.01, x]"))
    refused(lambda: load_camera(path), str(path), "distortion_coefficients.data must be a list "
            "of numbers")
