"""``vision-rc cell init``: write a complete cell folder for a robot description.

:func:`init_cell` prepares the URDF (:mod:`vision_rc.cellsetup.urdf`), places task,
marker and camera (:mod:`vision_rc.cellsetup.placement`) and writes, in ``DIR``:

* ``cell.toml`` -- the cell file (``vision_rc.config.cell.load_cell_config``), with the
  checkout's rates, scenario, rc and encoder settings and this robot's URDF, flange link
  and home;
* ``base_T_camera.yaml``, ``camera_T_task.yaml``, ``flange_T_marker.yaml`` -- the
  system's beliefs (docs/architecture.md §3), ``camera_info.yaml`` and ``marker.yaml``
  -- the checkout's Xtion-class camera and 150 mm marker;
* ``sim_truth.yaml`` -- the simulator's truth with the checkout's deliberate errors
  (:data:`CAMERA_ERROR`, :data:`MARKER_MOUNT_ERROR`, joint placement 1 mm / 0.1 deg, a
  3 kg payload 80 mm out along the tool axis, the same drive);
* ``launch.toml`` -- the process set for ``vision-rc launch`` (services/cell.toml with
  this cell file);
* ``robot.urdf`` -- only when the description needed changes (joints held fixed);
* ``placement.json`` -- what the placement found, per via-point.

The system believes the designed camera pose (``base_T_camera.yaml``), so the robot is
asked for exactly the via-points the placement checked; the camera the simulator
renders with is 21.5 mm and 2.5 deg away from it (the same error, in the camera frame,
as calib/), and the placement checked what that camera sees. Learning does the rest.
"""

from __future__ import annotations

import json
import math
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from vision_rc.cellsetup.placement import Placement, PlacementOptions, place_cell, tool_axis
from vision_rc.cellsetup.urdf import PreparedURDF, prepare_urdf
from vision_rc.config.calib import save_transform, transform_to_mapping
from vision_rc.errors import ConfigError
from vision_rc.kinematics import RobotModel
from vision_rc.task.path import PathSpace, fig15_via_points, load_path_file
from vision_rc.vision.intrinsics import CameraIntrinsics

__all__ = [
    "CAMERA_ERROR",
    "MARKER_MOUNT_ERROR",
    "CellInit",
    "init_cell",
    "marker_intrinsics",
]

FloatArray = NDArray[np.float64]

#: belief of the camera pose relative to its truth, ``inv(true) @ nominal`` in the camera
#: frame: the checkout's calib (12, -16, 8) mm = 21.5 mm, 2.5 deg about the optical axis
CAMERA_ERROR = (np.array([0.012, -0.016, 0.008]), np.array([0.0, 0.0, math.radians(2.5)]))
#: the true marker mounting relative to the nominal, ``inv(nominal) @ true`` in the marker
#: frame: the checkout's calib (0.6, -0.5, 0.4) mm and (0.18, 0, 0.24) deg
MARKER_MOUNT_ERROR = (np.array([0.0006, -0.0005, 0.0004]),
                      np.array([math.radians(0.18), 0.0, math.radians(0.24)]))
#: the checkout's camera (calib/camera_info.yaml): ASUS Xtion PRO Live class
CAMERA = CameraIntrinsics(640, 480, 570.0, 570.0, 319.5, 239.5, name="xtion_rgb")
MARKER: dict[str, Any] = {"dictionary": "DICT_6X6_250", "id": 42, "side_m": 0.150}
_PAYLOAD_KG = 3.0
_PAYLOAD_COM_M = 0.08
_PAYLOAD_INERTIA = (0.01, 0.006)  #: about axes across the tool axis, about the tool axis


def marker_intrinsics() -> tuple[CameraIntrinsics, float]:
    """The camera and marker side a new cell gets (the checkout's)."""
    return CAMERA, float(MARKER["side_m"])


def _transform(translation: FloatArray, rotvec: FloatArray) -> FloatArray:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(rotvec).as_matrix()
    T[:3, 3] = translation
    return T


@dataclass(frozen=True)
class CellInit:
    """What :func:`init_cell` wrote."""

    folder: Path
    cell_file: Path
    launch_file: Path
    urdf: PreparedURDF
    placement: Placement
    files: tuple[Path, ...]


def _toml_list(values: FloatArray) -> str:
    return "[" + ", ".join(repr(float(v)) for v in values) + "]"


def _cell_toml(urdf: str, flange: str, home: FloatArray, path_file: str | None,
               n: int, note: str) -> str:
    scenario_path = f'path = "{path_file}"   # via-points from this file (task frame)\n' \
        if path_file else ""
    return f"""# The cell configuration written by `vision-rc cell init` ({note}).
# Loaded by vision_rc.config.cell.load_cell_config; paths are relative to this file.

[robot]
urdf = "{urdf}"
flange_link = "{flange}"
# Where the robot starts and what IK seeds from (rad): the placement's centre pose.
home = {_toml_list(home)}

[timing]
Ts = 0.001            # controller period (s)

[scenario]
n = {n}                # via-points per cycle
T = 0.5               # knot span (s) of `vision-rc run --space joint`
{scenario_path}
[rc]
degree = 3
kp = 1.0
r = 4                 # half-length of the FIR H (eq. 10)

[sim]
mode = "lockstep"     # or "realtime"
camera_rate_hz = 10.0 # free-running camera rate; frames at via-point instants on trigger

[sim.encoder]
resolution_rad = 6e-8 # 20-bit motor encoder through a 1:100 gear, link side
noise_rad = 0.0

[files]
base_T_camera = "base_T_camera.yaml"
camera_T_task = "camera_T_task.yaml"
flange_T_marker = "flange_T_marker.yaml"
camera_info = "camera_info.yaml"
marker = "marker.yaml"
sim_truth = "sim_truth.yaml"   # the simulator's truth: vision_rc.sim only
"""


def _launch_toml(name: str, n: int) -> str:
    return f"""# The process set of this cell, written by `vision-rc cell init`:
#     vision-rc launch launch.toml [--cycles K] [--out DIR] [--summary PATH]
# Every service reads this file. Paths are relative to this file.

[cell]
name = "{name}"                      # zenoh keys vrc/{name}/...
config = "cell.toml"                # robot, Ts, calib files (the system's beliefs)
entry = "tcp/127.0.0.1:7447"        # the cell's entry endpoint (docs/architecture.md §5)
seed = 0
startup_timeout_s = 120.0           # launch waits this long for every liveliness token

[scenario]
name = "workspace"                  # the paper's Scenario B
n = {n}                              # via-points per cycle
T = 0.25                            # knot span (s)
scale = 1.0
lead_in_s = 2.0                     # home -> start of the path (joint move + hold)
warm_up_s = 1.0                     # then on the path before cycle 0 is measured
cycles = 5                          # cycle 0 (before learning) + 4 learning cycles

[rc]
degree = 3
kp = 1.0
r = 4
error_timeout_s = 60.0

[sim]
mode = "lockstep"
camera_rate_hz = 10.0
truth_rate_hz = 50.0

[recorder]
compression = "zstd"

[[service]]
name = "recorder"

[[service]]
name = "sim"

[[service]]
name = "tracker"

[[service]]
name = "rc"
"""


def _payload(a_f: FloatArray) -> dict[str, Any]:
    k = int(np.argmax(np.abs(a_f)))
    inertia = [_PAYLOAD_INERTIA[0]] * 3
    if abs(abs(a_f[k]) - 1.0) < 1e-6:  # else (a tool axis off the flange axes) a round body
        inertia[k] = _PAYLOAD_INERTIA[1]
    return {"mass_kg": _PAYLOAD_KG, "com_m": [float(x) for x in _PAYLOAD_COM_M * a_f],
            "inertia_kg_m2": inertia}


def _sim_truth(placement: Placement, a_f: FloatArray) -> str:
    true_camera = placement.true_base_T_camera
    true_mount = placement.flange_T_marker @ _transform(*MARKER_MOUNT_ERROR)
    data = {
        "base_T_camera": transform_to_mapping(true_camera, "base", "camera"),
        "flange_T_marker": transform_to_mapping(true_mount, "flange", "marker"),
        "joint_placement": {"position_m": 0.001, "rotation_rad": math.radians(0.1), "seed": 7},
        "payload": _payload(a_f),
        "drive": {"bandwidth_hz": 8.0, "damping_ratio": 0.9, "integral_time_s": 0.0,
                  "motor_inertia_ratio": 1.0, "motor_inertia_min_kg_m2": 0.05,
                  "transmission_hz": 25.0, "transmission_damping_ratio": 0.05,
                  "torque_limit_scale": 1.0},
        "gravity": 9.81,
    }
    head = ("# The simulated cell's truth (written by `vision-rc cell init`). Read by\n"
            "# vision_rc.sim (and by scoring code) only: the tracker and the rc never read it.\n"
            "# The deliberate errors are the checkout's (calib/sim_truth.yaml): the camera is\n"
            "# 21.5 mm and 2.5 deg about its optical axis from what base_T_camera.yaml says,\n"
            "# the marker mounting 0.9 mm and 0.3 deg off, every joint origin 1 mm and 0.1 deg\n"
            "# off (seed 7), a 3 kg payload 80 mm out along the tool axis, the same drive.\n")
    return head + str(yaml.safe_dump(data, sort_keys=False))


def _placement_json(placement: Placement, prepared: PreparedURDF) -> dict[str, Any]:
    return {
        "urdf": str(prepared.path),
        "urdf_changes": list(prepared.changes),
        "arm_joints": list(prepared.chain.joints),
        "held_fixed": list(prepared.chain.held_fixed),
        "home": [float(x) for x in placement.home],
        "task_origin_m": [float(x) for x in placement.base_T_task[:3, 3]],
        "camera_position_m": [float(x) for x in placement.base_T_camera[:3, 3]],
        "tool_tilt_deg": placement.tool_tilt_deg,
        "score": placement.score,
        "candidates_tried": placement.tried,
        "worst": {"conditioning": placement.worst_conditioning,
                  "limit_margin_rad": placement.worst_limit_margin_rad,
                  "view_angle_deg": max(v.view_angle_deg for v in placement.vias),
                  "corner_margin_px": min(v.corner_margin_px for v in placement.vias),
                  "distance_m": [min(v.distance_m for v in placement.vias),
                                 max(v.distance_m for v in placement.vias)],
                  "side_px": min(v.side_px for v in placement.vias)},
        "vias": [{"index": v.index, "q": [float(x) for x in v.q],
                  "limit_margin_rad": v.limit_margin_rad,
                  "conditioning": v.conditioning, "view_angle_deg": v.view_angle_deg,
                  "distance_m": v.distance_m, "side_px": v.side_px,
                  "corner_margin_px": v.corner_margin_px, "occluded_by": v.occluded_by}
                 for v in placement.vias],
    }


def _check_written(out: Path) -> None:
    """Load what was written with the loaders the run and the services use."""
    from vision_rc.config.cell import load_cell_config
    from vision_rc.config.launch import load_launch_file
    from vision_rc.sim.truth import load_sim_truth

    for name, load in (("cell.toml", load_cell_config), ("launch.toml", load_launch_file),
                       ("sim_truth.yaml", load_sim_truth)):
        try:
            load(out / name)
        except ConfigError as exc:
            raise ConfigError(f"cell init wrote {out / name}, which its loader refuses "
                              f"(a bug of cell init; please report it): {exc}") from exc


def init_cell(folder: str | Path, urdf: str | Path, flange_link: str, *,
              home: FloatArray | None = None, path_file: str | Path | None = None,
              options: PlacementOptions | None = None, force: bool = False,
              name: str = "cell0") -> CellInit:
    """Write a cell folder for ``urdf`` (see the module doc); returns what it wrote.

    Refuses a folder that already holds a ``cell.toml`` unless ``force``.
    """
    out = Path(folder)
    if (out / "cell.toml").exists() and not force:
        raise ConfigError(f"{out}/cell.toml exists; pick a new folder or pass --force to "
                          "overwrite the cell there")
    src = Path(urdf)
    if not src.is_file():
        raise ConfigError(f"URDF {src} does not exist")
    out.mkdir(parents=True, exist_ok=True)
    prepared = prepare_urdf(src, flange_link, out / "robot.urdf")
    robot = RobotModel(prepared.path, flange_link)
    vias = (fig15_via_points(60) if path_file is None
            else load_path_file(path_file, space=PathSpace.WORKSPACE).task_T_marker())
    camera, side = marker_intrinsics()
    placement = place_cell(robot, vias, camera, side, home=home, options=options,
                           camera_error=_transform(*CAMERA_ERROR))
    a_f = tool_axis(robot, placement.home)
    written: list[Path] = []

    def write(name_: str, text: str) -> None:
        (out / name_).write_text(text)
        written.append(out / name_)

    save_transform(out / "base_T_camera.yaml", placement.base_T_camera, "base", "camera",
                   "The system's belief of the camera pose in the robot base frame (OpenCV\n"
                   "optical frame), written by `vision-rc cell init`: a rough calibration,\n"
                   "21.5 mm and 2.5 deg about the optical axis away from the truth (which\n"
                   "only the simulator knows, sim_truth.yaml).")
    save_transform(out / "camera_T_task.yaml", placement.camera_T_task, "camera", "task",
                   "The task frame in the camera frame: exact by definition. Task axes: x\n"
                   "toward the camera, y left to right in the image, z up.")
    offset_mm = 1000 * float(placement.flange_T_marker[:3, 3] @ a_f)
    save_transform(out / "flange_T_marker.yaml", placement.flange_T_marker, "flange", "marker",
                   f"Nominal marker pose on the flange: {offset_mm:.0f} mm out along the tool\n"
                   "axis, turned so that it faces the camera along the path (tool axis "
                   f"{placement.tool_tilt_deg:.1f}\ndeg from the marker normal). Marker z = "
                   "out of the printed face.")
    written += [out / "base_T_camera.yaml", out / "camera_T_task.yaml",
                out / "flange_T_marker.yaml"]
    write("camera_info.yaml", "# RGB-D camera intrinsics (ROS camera_info layout): the "
          "checkout's Xtion-class camera.\n" + yaml.safe_dump(CAMERA.to_camera_info(),
                                                               sort_keys=False))
    write("marker.yaml", "# The ArUco marker on the flange: the checkout's 150 mm marker "
          "(calib/marker.yaml says why).\n" + yaml.safe_dump(MARKER, sort_keys=False))
    write("sim_truth.yaml", _sim_truth(placement, a_f))
    path_name = None
    if path_file is not None:
        path_name = Path(path_file).name
        if Path(path_file).resolve() != (out / path_name).resolve():
            shutil.copyfile(path_file, out / path_name)
        written.append(out / path_name)
    urdf_field = prepared.path.name if prepared.is_copy else str(prepared.path)
    if prepared.is_copy:
        written.append(prepared.path)
    write("cell.toml", _cell_toml(urdf_field, flange_link, placement.home, path_name,
                                  len(vias), f"{src.name}, flange {flange_link}"))
    write("launch.toml", _launch_toml(name, len(vias)))
    write("placement.json", json.dumps(_placement_json(placement, prepared), indent=1) + "\n")
    _check_written(out)
    return CellInit(folder=out, cell_file=out / "cell.toml", launch_file=out / "launch.toml",
                    urdf=prepared, placement=placement, files=tuple(written))

