"""The cell's channels: zenoh keys, MCAP topics and the protobuf schema of each.

Keys are ``vrc/<cell>/<name>`` (docs/architecture.md §5); the MCAP topic of ``<name>`` is
``/<name>`` (cell-independent, so ``vision-rc play`` can republish a log into any cell).
The schema of a channel is an official Foxglove type where Foxglove draws it, else one of
the project's own types from ``wire/proto/vision_rc.proto``. Read them all through
:mod:`vision_rc.wire.messages`.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Final

from foxglove_schemas_protobuf.CameraCalibration_pb2 import CameraCalibration
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.JointStates_pb2 import JointStates as FoxgloveJointStates
from foxglove_schemas_protobuf.PoseInFrame_pb2 import PoseInFrame
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from google.protobuf.message import Message

from vision_rc.wire.proto.vision_rc_pb2 import ControlPoints as ControlPointsMsg
from vision_rc.wire.proto.vision_rc_pb2 import PoseError as PoseErrorMsg
from vision_rc.wire.proto.vision_rc_pb2 import RcStatus as RcStatusMsg
from vision_rc.wire.proto.vision_rc_pb2 import SetpointChunk as SetpointChunkMsg
from vision_rc.wire.proto.vision_rc_pb2 import SimStatus as SimStatusMsg
from vision_rc.wire.proto.vision_rc_pb2 import TruthError as TruthErrorMsg

__all__ = [
    "CAMERA_DEPTH",
    "CAMERA_INFO",
    "CAMERA_RGB",
    "DEFAULT_CELL_NAME",
    "KEY_ROOT",
    "RC_CONTROL_POINTS",
    "RC_DESIRED_POSE",
    "RC_STATUS",
    "ROBOT_JOINT_STATES",
    "ROBOT_SETPOINTS",
    "SCENE",
    "SIM_STATUS",
    "SIM_WAITING",
    "TF",
    "TOPICS",
    "TRACKER_ERROR",
    "TRACKER_POSE",
    "TRUTH_ERROR",
    "TRUTH_MARKER_POSE",
    "ControlPointsMsg",
    "PoseErrorMsg",
    "RcStatusMsg",
    "SetpointChunkMsg",
    "SimStatusMsg",
    "Topic",
    "TruthErrorMsg",
    "alive_key",
    "key",
    "liveliness_prefix",
    "name_from_key",
    "topic_of",
]

DEFAULT_CELL_NAME: Final = "cell0"
KEY_ROOT: Final = "vrc"


@dataclass(frozen=True)
class Topic:
    """One channel: relative zenoh key ``name``, its protobuf class and MCAP topic."""

    name: str
    schema: type[Message]
    description: str

    @property
    def mcap_topic(self) -> str:
        return "/" + self.name

    @property
    def schema_name(self) -> str:
        return str(self.schema.DESCRIPTOR.full_name)


ROBOT_SETPOINTS: Final = "robot/setpoints"
ROBOT_JOINT_STATES: Final = "robot/joint_states"
CAMERA_RGB: Final = "camera/rgb"
CAMERA_DEPTH: Final = "camera/depth"
CAMERA_INFO: Final = "camera/info"
#: ``sim/status`` message of a sim that has run out of setpoints and waits (lockstep)
SIM_WAITING: Final = "waiting for setpoints"
TRACKER_POSE: Final = "tracker/pose"
TRACKER_ERROR: Final = "tracker/error"
RC_CONTROL_POINTS: Final = "rc/control_points"
RC_STATUS: Final = "rc/status"
RC_DESIRED_POSE: Final = "rc/desired_pose"
SIM_STATUS: Final = "sim/status"
TRUTH_MARKER_POSE: Final = "truth/marker_pose"
TRUTH_ERROR: Final = "truth/error"
TF: Final = "tf"
SCENE: Final = "scene"

TOPICS: Final[Mapping[str, Topic]] = {
    t.name: t
    for t in (
        Topic(ROBOT_SETPOINTS, SetpointChunkMsg, "one chunk of joint setpoints at Ts (rad)"),
        Topic(ROBOT_JOINT_STATES, FoxgloveJointStates, "joint positions/velocities"),
        Topic(CAMERA_RGB, RawImage, "RGB frame, rgb8, stamp = sim time"),
        Topic(CAMERA_DEPTH, RawImage, "depth frame, 32FC1 metres, stamp = sim time"),
        Topic(CAMERA_INFO, CameraCalibration, "intrinsics the tracker believes"),
        Topic(TRACKER_POSE, PoseInFrame, "measured marker pose, base frame"),
        Topic(TRACKER_ERROR, PoseErrorMsg, "6-D pose error at a via-point"),
        Topic(RC_CONTROL_POINTS, ControlPointsMsg, "current control points, base frame"),
        Topic(RC_STATUS, RcStatusMsg, "rc cycle, gain, health"),
        Topic(RC_DESIRED_POSE, PoseInFrame, "reference marker pose, base frame"),
        Topic(SIM_STATUS, SimStatusMsg, "sim progress and health"),
        Topic(TRUTH_MARKER_POSE, PoseInFrame, "true marker pose, task frame (scoring only)"),
        Topic(TRUTH_ERROR, TruthErrorMsg, "true via-point error (scoring only)"),
        Topic(TF, FrameTransforms, "TF tree: task, camera, base, flange, marker"),
        Topic(SCENE, SceneUpdate, "via-points and paths for the 3-D panel"),
    )
}


def _check_cell(cell: str) -> str:
    if not cell or any(c in cell for c in "/*$?#@ ") :
        raise ValueError(f"cell name must be a non-empty key chunk without / * $ ? # @ or "
                         f"spaces, got {cell!r}")
    return cell


def key(cell: str, name: str) -> str:
    """The zenoh key of channel ``name`` in ``cell``: ``vrc/<cell>/<name>``."""
    if name not in TOPICS:
        raise KeyError(f"unknown channel {name!r}; expected one of {', '.join(TOPICS)}")
    return f"{KEY_ROOT}/{_check_cell(cell)}/{name}"


def liveliness_prefix(cell: str) -> str:
    return f"{KEY_ROOT}/{_check_cell(cell)}/@alive"


def alive_key(cell: str, service: str) -> str:
    """The liveliness token a service declares once it is ready."""
    return f"{liveliness_prefix(cell)}/{service}"


def name_from_key(cell: str, full_key: str) -> str | None:
    """``vrc/<cell>/camera/rgb -> camera/rgb``; None for a key outside the cell or unknown."""
    prefix = f"{KEY_ROOT}/{cell}/"
    if not full_key.startswith(prefix):
        return None
    name = full_key[len(prefix):]
    return name if name in TOPICS else None


def topic_of(name: str) -> Topic:
    try:
        return TOPICS[name]
    except KeyError:
        raise KeyError(f"unknown channel {name!r}; expected one of {', '.join(TOPICS)}") from None
