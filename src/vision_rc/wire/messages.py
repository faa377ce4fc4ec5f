"""Every message of the cell: zenoh keys, MCAP topics and schemas, encoders, decoders.

One module holds the wire format so a reader finds it in one place. The bytes a service
puts on zenoh are exactly the bytes the recorder writes into the MCAP file (the recorder
never re-encodes), so a log replays bit for bit and Foxglove opens it without any
configuration.

Encoding: protobuf, for everything.

- What Foxglove draws uses the **official Foxglove schemas** from
  ``foxglove-schemas-protobuf`` (``foxglove.RawImage``, ``foxglove.CameraCalibration``,
  ``foxglove.FrameTransforms``, ``foxglove.PoseInFrame``, ``foxglove.SceneUpdate``,
  ``foxglove.JointStates``). We use that package rather than ``foxglove-sdk`` because
  the generated ``*_pb2`` classes are plain protobuf messages: the same object serialises
  for zenoh and is described for MCAP by ``mcap_protobuf.schema.build_file_descriptor_set``,
  with no server, no SDK runtime and no second copy of the schema. It is already a
  dependency of the project; ``foxglove-sdk`` is not.
- The project's own messages (setpoint chunks, pose errors with cycle/via/quality, rc
  status, ...) are protobuf too. Their ``.proto`` is built here at import time with
  ``google.protobuf.descriptor_pb2`` and turned into classes with ``message_factory``:
  no ``protoc`` binary, no generated file to keep in sync, and the MCAP schema record
  is the same ``FileDescriptorSet`` Foxglove needs to decode and plot every field.
  Protobuf over JSON because a 640x480 depth image must cross the wire in well under a
  millisecond, and one encoding for all channels keeps the recorder a pure pass-through.
  Errors are flat named fields (``error.x`` ... ``error.rz``) so Foxglove's plot panel
  takes ``/tracker/error.error.y`` directly.

Keys are ``vrc/<cell>/<name>`` (DESIGN §5); the MCAP topic of ``<name>`` is ``/<name>``
(cell-independent, so ``vision-rc play`` can republish a log into any cell).

Decoders validate: shapes, sizes, NaN/inf, ranges. Any bad input raises
:class:`vision_rc.errors.DecodeError` with the reason -- never another exception, never
a NaN in the result (a hypothesis fuzz test over every decoder holds them to that).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Final, cast

import numpy as np
from foxglove_schemas_protobuf.CameraCalibration_pb2 import CameraCalibration
from foxglove_schemas_protobuf.Color_pb2 import Color
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.JointStates_pb2 import JointStates as FoxgloveJointStates
from foxglove_schemas_protobuf.LinePrimitive_pb2 import LinePrimitive
from foxglove_schemas_protobuf.PoseInFrame_pb2 import PoseInFrame
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from google.protobuf.message import DecodeError as ProtobufDecodeError
from google.protobuf.message import Message
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from vision_rc.errors import DecodeError

__all__ = [
    "CAMERA_DEPTH",
    "CAMERA_INFO",
    "CAMERA_RGB",
    "RC_CONTROL_POINTS",
    "RC_DESIRED_POSE",
    "RC_STATUS",
    "ROBOT_JOINT_STATES",
    "ROBOT_SETPOINTS",
    "SCENE",
    "SIM_STATUS",
    "TF",
    "TOPICS",
    "TRACKER_ERROR",
    "TRACKER_POSE",
    "TRUTH_ERROR",
    "TRUTH_MARKER_POSE",
    "CameraInfo",
    "ControlPoints",
    "DepthImage",
    "JointStates",
    "PoseError",
    "PoseStamped",
    "RcStatus",
    "RgbImage",
    "Scene",
    "SceneEntity",
    "SetpointChunk",
    "SimStatus",
    "Topic",
    "Transform",
    "Transforms",
    "TruthError",
    "alive_key",
    "key",
    "liveliness_prefix",
    "name_from_key",
    "topic_of",
]

DEFAULT_CELL_NAME: Final = "cell0"
KEY_ROOT: Final = "vrc"
#: image sides beyond this are refused (no camera of this cell is that large)
MAX_IMAGE_SIDE: Final = 8192
#: poses beyond this distance from their frame's origin (m) are refused as garbage
MAX_POSITION_M: Final = 100.0
#: the rc/tracker reason strings are short identifiers, not prose
MAX_REASON_LEN: Final = 200

FloatArray = NDArray[np.float64]


# --------------------------------------------------------------------------- protobuf

def _build_project_pool() -> descriptor_pool.DescriptorPool:
    """The ``vision_rc`` protobuf package, built without ``protoc``."""
    F = descriptor_pb2.FieldDescriptorProto
    fdp = descriptor_pb2.FileDescriptorProto(
        name="vision_rc/messages.proto", package="vision_rc", syntax="proto3"
    )

    def message(name: str, fields: Sequence[tuple[str, int, str | None]]) -> None:
        msg = fdp.message_type.add(name=name)
        for number, (field_name, ftype, type_name) in enumerate(fields, start=1):
            repeated = field_name.endswith("[]")
            entry = msg.field.add(
                name=field_name.removesuffix("[]"),
                number=number,
                type=cast(Any, ftype),
                label=F.LABEL_REPEATED if repeated else F.LABEL_OPTIONAL,
            )
            if type_name is not None:
                entry.type_name = type_name

    D, U64, U32, I64, I32 = F.TYPE_DOUBLE, F.TYPE_UINT64, F.TYPE_UINT32, F.TYPE_INT64, F.TYPE_INT32
    S, B, BYTES, MSG = F.TYPE_STRING, F.TYPE_BOOL, F.TYPE_BYTES, F.TYPE_MESSAGE
    del I64, BYTES
    message("Pose6", [("x", D, None), ("y", D, None), ("z", D, None),
                      ("rx", D, None), ("ry", D, None), ("rz", D, None)])
    message("Count", [("reason", S, None), ("count", U32, None)])
    message("SetpointChunk", [
        ("start_sample", U64, None), ("sample_period_ns", U64, None),
        ("n_samples", U32, None), ("n_joints", U32, None), ("positions[]", D, None),
        ("cycle", I32, None), ("knot", I32, None)])
    message("PoseError", [
        ("stamp_ns", U64, None), ("cycle", U32, None), ("via_index", U32, None),
        ("error", MSG, ".vision_rc.Pose6"), ("quality", D, None), ("accepted", B, None),
        ("reason", S, None), ("position_norm", D, None), ("rotation_angle", D, None)])
    message("TruthError", [
        ("stamp_ns", U64, None), ("cycle", U32, None), ("via_index", U32, None),
        ("error", MSG, ".vision_rc.Pose6"), ("position_norm", D, None),
        ("rotation_angle", D, None), ("span_pos_max", D, None), ("span_rot_max", D, None)])
    message("ControlPoints", [
        ("stamp_ns", U64, None), ("cycle", U32, None), ("frame_id", S, None),
        ("n_points", U32, None), ("dim", U32, None), ("values[]", D, None)])
    message("RcStatus", [
        ("stamp_ns", U64, None), ("cycle", U32, None), ("knot", U64, None),
        ("kp", D, None), ("degree", U32, None), ("mode", S, None), ("health", S, None),
        ("learning", B, None), ("used", U32, None), ("missing", U32, None),
        ("rejected", U32, None), ("refused[]", MSG, ".vision_rc.Count"),
        ("message", S, None)])
    message("SimStatus", [
        ("stamp_ns", U64, None), ("sample", U64, None), ("knot", U64, None),
        ("health", S, None), ("underruns", U32, None), ("refused[]", MSG, ".vision_rc.Count"),
        ("message", S, None), ("buffer_end", U64, None)])
    del U32, S, B, MSG, D, U64, I32
    pool = descriptor_pool.DescriptorPool()
    pool.Add(fdp)
    return pool


_POOL: Final = _build_project_pool()


def _project_class(name: str) -> Any:
    return message_factory.GetMessageClass(_POOL.FindMessageTypeByName(f"vision_rc.{name}"))


SetpointChunkMsg: Final = _project_class("SetpointChunk")
PoseErrorMsg: Final = _project_class("PoseError")
TruthErrorMsg: Final = _project_class("TruthError")
ControlPointsMsg: Final = _project_class("ControlPoints")
RcStatusMsg: Final = _project_class("RcStatus")
SimStatusMsg: Final = _project_class("SimStatus")


# ------------------------------------------------------------------------------ keys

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


# --------------------------------------------------------------------------- helpers

def _parse(cls: type[Message], data: bytes | bytearray | memoryview, what: str) -> Any:
    msg = cls()
    try:
        msg.ParseFromString(bytes(data) if not isinstance(data, bytes) else data)
    except (ProtobufDecodeError, RuntimeError, ValueError, TypeError) as exc:
        raise DecodeError(f"{what}: not a valid {cls.DESCRIPTOR.full_name} ({exc})") from None
    return msg


def _serialize(msg: Any) -> bytes:
    return bytes(msg.SerializeToString())


def _stamp_to_proto(stamp_ns: int, ts: Any) -> None:
    if stamp_ns < 0:
        raise ValueError(f"stamp_ns must be >= 0, got {stamp_ns}")
    ts.seconds, ts.nanos = divmod(int(stamp_ns), 1_000_000_000)


def _stamp_from_proto(ts: Any, what: str) -> int:
    seconds, nanos = int(ts.seconds), int(ts.nanos)
    if seconds < 0 or not 0 <= nanos < 1_000_000_000:
        raise DecodeError(f"{what}: timestamp {seconds}s {nanos}ns is not a valid "
                          f"non-negative time")
    return seconds * 1_000_000_000 + nanos


def _finite(values: FloatArray, what: str) -> FloatArray:
    if not np.all(np.isfinite(values)):
        raise DecodeError(f"{what} contains NaN or inf")
    return values


def _check_finite_out(values: FloatArray, what: str) -> FloatArray:
    """Encoders refuse NaN too: a NaN never leaves a service."""
    if not np.all(np.isfinite(values)):
        raise ValueError(f"{what} contains NaN or inf; refusing to encode it")
    return values


def _pose6_to_proto(vec: FloatArray, msg: Any) -> None:
    msg.x, msg.y, msg.z, msg.rx, msg.ry, msg.rz = (float(v) for v in vec)


def _pose6_from_proto(msg: Any, what: str) -> FloatArray:
    vec = np.array([msg.x, msg.y, msg.z, msg.rx, msg.ry, msg.rz], dtype=np.float64)
    return _finite(vec, what)


def _transform_to_pose(T: FloatArray, pose: Any) -> None:
    quat = Rotation.from_matrix(T[:3, :3]).as_quat()
    pose.position.x, pose.position.y, pose.position.z = (float(v) for v in T[:3, 3])
    q = pose.orientation
    q.x, q.y, q.z, q.w = (float(v) for v in quat)


def _transform_from_parts(position: Sequence[float], quat_xyzw: Sequence[float],
                          what: str) -> FloatArray:
    p = _finite(np.asarray(position, dtype=np.float64), f"{what} position")
    q = _finite(np.asarray(quat_xyzw, dtype=np.float64), f"{what} quaternion")
    if np.any(np.abs(p) > MAX_POSITION_M):
        raise DecodeError(f"{what} position {p.tolist()} is more than {MAX_POSITION_M} m "
                          "from its frame's origin")
    norm = float(np.linalg.norm(q))
    if abs(norm - 1.0) > 1e-3:
        raise DecodeError(f"{what} quaternion has norm {norm:.6g}; expected a unit quaternion")
    out = np.eye(4)
    out[:3, :3] = Rotation.from_quat(q / norm).as_matrix()
    out[:3, 3] = p
    return out


def _transform_from_pose(pose: Any, what: str) -> FloatArray:
    p, q = pose.position, pose.orientation
    return _transform_from_parts((p.x, p.y, p.z), (q.x, q.y, q.z, q.w), what)


def _as_transform_arg(T: Any, what: str) -> FloatArray:
    arr = np.asarray(T, dtype=np.float64)
    if arr.shape != (4, 4):
        raise ValueError(f"{what} must have shape (4, 4), got {arr.shape}")
    return _check_finite_out(arr, what)


def _text(value: str, what: str, max_len: int = MAX_REASON_LEN) -> str:
    if len(value) > max_len:
        raise DecodeError(f"{what} is {len(value)} characters long; at most {max_len} allowed")
    return value


def _counts_to_proto(counts: Mapping[str, int], repeated: Any) -> None:
    for reason, count in sorted(counts.items()):
        repeated.add(reason=reason, count=int(count))


def _counts_from_proto(repeated: Any, what: str) -> dict[str, int]:
    out: dict[str, int] = {}
    for entry in repeated:
        reason = _text(str(entry.reason), f"{what} reason")
        if not reason or reason in out:
            raise DecodeError(f"{what}: empty or repeated reason {reason!r}")
        out[reason] = int(entry.count)
    return out


# -------------------------------------------------------------------------- images

@dataclass(frozen=True)
class RgbImage:
    """An RGB frame (``pixels``: (H, W, 3) uint8) at sim time ``stamp_ns``."""

    stamp_ns: int
    pixels: NDArray[np.uint8]
    frame_id: str = "camera"

    def encode(self) -> bytes:
        px = self.pixels
        if px.ndim != 3 or px.shape[2] != 3 or px.dtype != np.uint8:
            raise ValueError(f"rgb pixels must be (H, W, 3) uint8, got {px.shape} {px.dtype}")
        return _encode_raw_image(self.stamp_ns, self.frame_id, px.shape[1], px.shape[0],
                                 "rgb8", 3 * px.shape[1], px)

    @classmethod
    def decode(cls, data: bytes) -> RgbImage:
        msg, payload = _parse_raw_image(data, CAMERA_RGB)
        width, height = _image_size(msg, CAMERA_RGB)
        if msg.encoding != "rgb8":
            raise DecodeError(f"{CAMERA_RGB}: encoding {msg.encoding!r}; expected 'rgb8'")
        pixels = _image_pixels(msg, payload, width, height, 3, np.dtype(np.uint8), CAMERA_RGB)
        return cls(_stamp_from_proto(msg.timestamp, CAMERA_RGB),
                   cast(NDArray[np.uint8], pixels), str(msg.frame_id))


@dataclass(frozen=True)
class DepthImage:
    """A depth frame in metres (``depth_m``: (H, W) float32; 0 = no return)."""

    stamp_ns: int
    depth_m: NDArray[np.float32]
    frame_id: str = "camera"

    def encode(self) -> bytes:
        d = self.depth_m
        if d.ndim != 2 or d.dtype != np.float32:
            raise ValueError(f"depth must be (H, W) float32 metres, got {d.shape} {d.dtype}")
        return _encode_raw_image(self.stamp_ns, self.frame_id, d.shape[1], d.shape[0],
                                 "32FC1", 4 * d.shape[1], d.astype("<f4", copy=False))

    @classmethod
    def decode(cls, data: bytes) -> DepthImage:
        msg, payload = _parse_raw_image(data, CAMERA_DEPTH)
        width, height = _image_size(msg, CAMERA_DEPTH)
        if msg.encoding != "32FC1":
            raise DecodeError(f"{CAMERA_DEPTH}: encoding {msg.encoding!r}; expected '32FC1' "
                              "(float32 metres)")
        depth = _image_pixels(msg, payload, width, height, 1, np.dtype("<f4"), CAMERA_DEPTH)
        depth = depth.reshape(height, width)
        # one reduction finds NaN, inf and negatives at once (min of a NaN array is NaN)
        low = float(depth.min()) if depth.size else 0.0
        high = float(depth.max()) if depth.size else 0.0
        if not (np.isfinite(low) and np.isfinite(high)) or low < 0.0:
            raise DecodeError(f"{CAMERA_DEPTH}: depth must be finite and >= 0 m "
                              f"(0 = no return), got range [{low}, {high}]")
        return cls(_stamp_from_proto(msg.timestamp, CAMERA_DEPTH),
                   cast(NDArray[np.float32], depth), str(msg.frame_id))


_RAW_IMAGE_DATA_NUMBER: Final = int(RawImage.DESCRIPTOR.fields_by_name["data"].number)
_RAW_IMAGE_DATA_TAG: Final = bytes([(_RAW_IMAGE_DATA_NUMBER << 3) | 2])


def _varint(value: int) -> bytes:
    out = bytearray()
    while True:
        byte, value = value & 0x7F, value >> 7
        out.append(byte | (0x80 if value else 0))
        if not value:
            return bytes(out)


def _encode_raw_image(stamp_ns: int, frame_id: str, width: int, height: int, encoding: str,
                      step: int, pixels: NDArray[Any]) -> bytes:
    """A foxglove.RawImage, byte for byte what ``SerializeToString`` gives, with one copy
    of the pixels instead of three.

    Protobuf copies a bytes field into its arena and again into the output; for a 1 MB
    frame each fresh buffer costs page faults, which is most of the time of a naive
    encode. The small fields go through protobuf; the pixel field (number 6, length
    delimited) is framed per the protobuf wire format and joined in field order, so the
    result equals the canonical serialisation (tests check that).
    """
    head = RawImage(width=width, height=height, encoding=encoding, step=step)
    _stamp_to_proto(stamp_ns, head.timestamp)
    tail = RawImage(frame_id=frame_id).SerializeToString()
    view = np.ascontiguousarray(pixels).data.cast("B")
    return b"".join((head.SerializeToString(), _RAW_IMAGE_DATA_TAG, _varint(view.nbytes),
                     view, tail))


def _image_size(msg: Any, what: str) -> tuple[int, int]:
    width, height = int(msg.width), int(msg.height)
    if not (0 < width <= MAX_IMAGE_SIDE and 0 < height <= MAX_IMAGE_SIDE):
        raise DecodeError(f"{what}: image size {width}x{height}; expected 1..{MAX_IMAGE_SIDE} "
                          "pixels a side")
    return width, height


def _read_varint(data: bytes, pos: int, what: str) -> tuple[int, int]:
    value = shift = 0
    while True:
        if pos >= len(data) or shift > 63:
            raise DecodeError(f"{what}: truncated or overlong varint at byte {pos}")
        byte = data[pos]
        pos += 1
        value |= (byte & 0x7F) << shift
        shift += 7
        if not byte & 0x80:
            return value, pos


def _parse_raw_image(data: bytes, what: str) -> tuple[Any, memoryview]:
    """Parse a foxglove.RawImage without copying its pixels.

    Python protobuf copies a bytes field twice on the way out (into its arena, then into
    a ``bytes``), about 0.7 ms for a depth frame. Here the top-level fields are walked
    per the protobuf wire format, the pixel field (6) is kept as a view into ``data``,
    and everything else is parsed -- and validated -- by protobuf itself.
    """
    data = bytes(data)
    pos, payload, rest = 0, None, []
    while pos < len(data):
        start = pos
        tag, pos = _read_varint(data, pos, what)
        number, wire = tag >> 3, tag & 7
        if wire == 0:
            _, pos = _read_varint(data, pos, what)
        elif wire == 1:
            pos += 8
        elif wire == 5:
            pos += 4
        elif wire == 2:
            length, pos = _read_varint(data, pos, what)
            if number == _RAW_IMAGE_DATA_NUMBER:
                if payload is not None:
                    raise DecodeError(f"{what}: the pixel field appears twice")
                payload = memoryview(data)[pos:pos + length]
                pos += length
                if pos > len(data):
                    raise DecodeError(f"{what}: pixel field runs past the end of the message")
                continue
            pos += length
        else:
            raise DecodeError(f"{what}: wire type {wire} at byte {start}; not a RawImage")
        if pos > len(data):
            raise DecodeError(f"{what}: field at byte {start} runs past the end of the message")
        rest.append(data[start:pos])
    msg = _parse(RawImage, b"".join(rest), what)
    return msg, payload if payload is not None else memoryview(b"")


def _image_pixels(msg: Any, data: memoryview, width: int, height: int, channels: int,
                  dtype: np.dtype[Any], what: str) -> NDArray[Any]:
    row = width * channels * dtype.itemsize
    if int(msg.step) != row:
        raise DecodeError(f"{what}: step {msg.step} for width {width}; expected {row} "
                          "(packed rows)")
    if len(data) != row * height:
        raise DecodeError(f"{what}: {len(data)} data bytes for {width}x{height}; expected "
                          f"{row * height}")
    arr = np.frombuffer(data, dtype=dtype)
    shape = (height, width, channels) if channels > 1 else (height, width)
    return arr.reshape(shape)


@dataclass(frozen=True)
class CameraInfo:
    """Pinhole intrinsics: ``K`` (3, 3), distortion ``D`` (plumb_bob, 5 values)."""

    stamp_ns: int
    width: int
    height: int
    K: FloatArray
    D: FloatArray
    frame_id: str = "camera"
    distortion_model: str = "plumb_bob"

    def encode(self) -> bytes:
        K = np.asarray(self.K, dtype=np.float64)
        D = np.asarray(self.D, dtype=np.float64).ravel()
        if K.shape != (3, 3):
            raise ValueError(f"K must have shape (3, 3), got {K.shape}")
        _check_finite_out(K, "K")
        _check_finite_out(D, "D")
        P = np.zeros((3, 4))
        P[:, :3] = K
        msg = CameraCalibration(frame_id=self.frame_id, width=self.width, height=self.height,
                                distortion_model=self.distortion_model, D=D.tolist(),
                                K=K.ravel().tolist(), R=np.eye(3).ravel().tolist(),
                                P=P.ravel().tolist())
        _stamp_to_proto(self.stamp_ns, msg.timestamp)
        return _serialize(msg)

    @classmethod
    def decode(cls, data: bytes) -> CameraInfo:
        msg = _parse(CameraCalibration, data, CAMERA_INFO)
        width, height = _image_size(msg, CAMERA_INFO)
        if len(msg.K) != 9:
            raise DecodeError(f"{CAMERA_INFO}: K has {len(msg.K)} values; expected 9")
        K = _finite(np.array(msg.K, dtype=np.float64).reshape(3, 3), f"{CAMERA_INFO} K")
        D = _finite(np.array(msg.D, dtype=np.float64), f"{CAMERA_INFO} D")
        if not (K[0, 0] > 0 and K[1, 1] > 0 and K[2, 2] == 1.0):
            raise DecodeError(f"{CAMERA_INFO}: K needs fx > 0, fy > 0 and K[2,2] = 1, got "
                              f"{K.ravel().tolist()}")
        model = str(msg.distortion_model)
        if model not in {"plumb_bob", "rational_polynomial", ""}:
            raise DecodeError(f"{CAMERA_INFO}: distortion model {model!r}; expected plumb_bob "
                              "or rational_polynomial")
        return cls(_stamp_from_proto(msg.timestamp, CAMERA_INFO), width, height, K, D,
                   str(msg.frame_id), model or "plumb_bob")


# --------------------------------------------------------------------------- poses

@dataclass(frozen=True)
class PoseStamped:
    """``frame_id_T_child`` at ``stamp_ns`` (foxglove.PoseInFrame)."""

    stamp_ns: int
    frame_id: str
    T: FloatArray

    def encode(self) -> bytes:
        msg = PoseInFrame(frame_id=self.frame_id)
        _stamp_to_proto(self.stamp_ns, msg.timestamp)
        _transform_to_pose(_as_transform_arg(self.T, "pose"), msg.pose)
        return _serialize(msg)

    @classmethod
    def decode(cls, data: bytes) -> PoseStamped:
        msg = _parse(PoseInFrame, data, "pose")
        if not msg.frame_id:
            raise DecodeError("pose: frame_id is empty; expected the frame the pose is in")
        return cls(_stamp_from_proto(msg.timestamp, "pose"), _text(str(msg.frame_id), "frame"),
                   _transform_from_pose(msg.pose, "pose"))


@dataclass(frozen=True)
class Transform:
    """One edge of the TF tree: ``parent_T_child``."""

    parent: str
    child: str
    T: FloatArray


@dataclass(frozen=True)
class Transforms:
    """A set of TF edges at ``stamp_ns`` (foxglove.FrameTransforms)."""

    stamp_ns: int
    transforms: tuple[Transform, ...]

    def encode(self) -> bytes:
        msg = FrameTransforms()
        for tf in self.transforms:
            entry = msg.transforms.add(parent_frame_id=tf.parent, child_frame_id=tf.child)
            _stamp_to_proto(self.stamp_ns, entry.timestamp)
            T = _as_transform_arg(tf.T, f"{tf.parent}_T_{tf.child}")
            quat = Rotation.from_matrix(T[:3, :3]).as_quat()
            entry.translation.x, entry.translation.y, entry.translation.z = (
                float(v) for v in T[:3, 3])
            r = entry.rotation
            r.x, r.y, r.z, r.w = (float(v) for v in quat)
        return _serialize(msg)

    @classmethod
    def decode(cls, data: bytes) -> Transforms:
        msg = _parse(FrameTransforms, data, TF)
        out: list[Transform] = []
        stamp = 0
        for entry in msg.transforms:
            parent, child = str(entry.parent_frame_id), str(entry.child_frame_id)
            if not parent or not child or parent == child:
                raise DecodeError(f"{TF}: edge {parent!r} -> {child!r}; expected two "
                                  "different non-empty frame names")
            stamp = max(stamp, _stamp_from_proto(entry.timestamp, TF))
            t, r = entry.translation, entry.rotation
            out.append(Transform(_text(parent, "frame"), _text(child, "frame"),
                                 _transform_from_parts((t.x, t.y, t.z), (r.x, r.y, r.z, r.w),
                                                       f"{TF} {parent}_T_{child}")))
        return cls(stamp, tuple(out))


# ---------------------------------------------------------------------------- robot

@dataclass(frozen=True)
class JointStates:
    """Joint positions (rad) and velocities (rad/s) at ``stamp_ns`` (foxglove.JointStates)."""

    stamp_ns: int
    names: tuple[str, ...]
    positions: FloatArray
    velocities: FloatArray

    def encode(self) -> bytes:
        q = _check_finite_out(np.asarray(self.positions, dtype=np.float64), "positions")
        dq = _check_finite_out(np.asarray(self.velocities, dtype=np.float64), "velocities")
        if not (q.shape == dq.shape == (len(self.names),)):
            raise ValueError(f"positions {q.shape} and velocities {dq.shape} must both have "
                             f"shape ({len(self.names)},), one per joint name")
        msg = FoxgloveJointStates()
        _stamp_to_proto(self.stamp_ns, msg.timestamp)
        for name, p, v in zip(self.names, q, dq, strict=True):
            msg.joints.add(name=name, position=float(p), velocity=float(v))
        return _serialize(msg)

    @classmethod
    def decode(cls, data: bytes) -> JointStates:
        msg = _parse(FoxgloveJointStates, data, ROBOT_JOINT_STATES)
        names = tuple(_text(str(j.name), "joint name") for j in msg.joints)
        if not names or len(set(names)) != len(names):
            raise DecodeError(f"{ROBOT_JOINT_STATES}: joint names {names}; expected at least "
                              "one, all different")
        q = _finite(np.array([j.position for j in msg.joints], dtype=np.float64),
                    f"{ROBOT_JOINT_STATES} positions")
        dq = _finite(np.array([j.velocity for j in msg.joints], dtype=np.float64),
                     f"{ROBOT_JOINT_STATES} velocities")
        return cls(_stamp_from_proto(msg.timestamp, ROBOT_JOINT_STATES), names, q, dq)


@dataclass(frozen=True)
class SetpointChunk:
    """Joint setpoints for samples ``start_sample .. start_sample + len(positions) - 1``.

    ``positions`` is (n_samples, n_joints) rad, one row per controller period
    ``sample_period_ns``. ``knot`` is the knot span the chunk starts (start_sample / N) and
    ``cycle`` the rc cycle it belongs to (-1 during the lead-in).
    """

    start_sample: int
    sample_period_ns: int
    positions: FloatArray
    cycle: int = -1
    knot: int = 0

    def encode(self) -> bytes:
        q = np.asarray(self.positions, dtype=np.float64)
        if q.ndim != 2 or q.shape[0] == 0 or q.shape[1] == 0:
            raise ValueError(f"setpoints must be (n_samples, n_joints), got {q.shape}")
        _check_finite_out(q, "setpoints")
        if self.sample_period_ns <= 0 or self.start_sample < 0:
            raise ValueError("sample_period_ns must be > 0 and start_sample >= 0")
        msg = SetpointChunkMsg(start_sample=self.start_sample,
                               sample_period_ns=self.sample_period_ns, n_samples=q.shape[0],
                               n_joints=q.shape[1], cycle=self.cycle, knot=self.knot)
        cast(Any, msg).positions.extend(q.ravel().tolist())
        return _serialize(msg)

    @classmethod
    def decode(cls, data: bytes) -> SetpointChunk:
        msg = cast(Any, _parse(SetpointChunkMsg, data, ROBOT_SETPOINTS))
        n_samples, n_joints = int(msg.n_samples), int(msg.n_joints)
        if not (0 < n_samples <= 1_000_000 and 0 < n_joints <= 64):
            raise DecodeError(f"{ROBOT_SETPOINTS}: {n_samples} samples x {n_joints} joints; "
                              "expected 1..1e6 samples of 1..64 joints")
        if len(msg.positions) != n_samples * n_joints:
            raise DecodeError(f"{ROBOT_SETPOINTS}: {len(msg.positions)} values; expected "
                              f"{n_samples} x {n_joints} = {n_samples * n_joints}")
        if int(msg.sample_period_ns) <= 0:
            raise DecodeError(f"{ROBOT_SETPOINTS}: sample_period_ns must be > 0")
        q = np.array(msg.positions, dtype=np.float64).reshape(n_samples, n_joints)
        _finite(q, f"{ROBOT_SETPOINTS} positions")
        if np.any(np.abs(q) > 100.0):
            raise DecodeError(f"{ROBOT_SETPOINTS}: joint setpoints beyond 100 rad")
        return cls(int(msg.start_sample), int(msg.sample_period_ns), q, int(msg.cycle),
                   int(msg.knot))


# -------------------------------------------------------------------------- errors

@dataclass(frozen=True)
class PoseError:
    """The tracker's 6-D error (desired minus measured, base frame) at via-point
    ``via_index`` of ``cycle``: position m, rotation vector rad (transforms.pose_error).

    ``accepted`` False means the tracker refused the measurement (``reason`` says why);
    the rc leaves a refused measurement out of the update.
    """

    stamp_ns: int
    cycle: int
    via_index: int
    error: FloatArray
    quality: float
    accepted: bool = True
    reason: str = ""

    def encode(self) -> bytes:
        e = _check_finite_out(np.asarray(self.error, dtype=np.float64), "pose error")
        if e.shape != (6,):
            raise ValueError(f"pose error must have shape (6,), got {e.shape}")
        if not 0.0 <= self.quality <= 1.0:
            raise ValueError(f"quality must be in [0, 1], got {self.quality}")
        msg = cast(Any, PoseErrorMsg(stamp_ns=self.stamp_ns, cycle=self.cycle,
                                     via_index=self.via_index, quality=self.quality,
                                     accepted=self.accepted, reason=self.reason,
                                     position_norm=float(np.linalg.norm(e[:3])),
                                     rotation_angle=float(np.linalg.norm(e[3:]))))
        _pose6_to_proto(e, msg.error)
        return _serialize(msg)

    @classmethod
    def decode(cls, data: bytes) -> PoseError:
        msg = cast(Any, _parse(PoseErrorMsg, data, TRACKER_ERROR))
        error = _pose6_from_proto(msg.error, f"{TRACKER_ERROR} error")
        quality = float(msg.quality)
        if not 0.0 <= quality <= 1.0:
            raise DecodeError(f"{TRACKER_ERROR}: quality {quality}; expected a value in [0, 1]")
        if np.any(np.abs(error[:3]) > MAX_POSITION_M) or np.any(np.abs(error[3:]) > np.pi + 1e-9):
            raise DecodeError(f"{TRACKER_ERROR}: error {error.tolist()} out of range "
                              f"(|position| <= {MAX_POSITION_M} m, |rotation| <= pi)")
        return cls(int(msg.stamp_ns), int(msg.cycle), int(msg.via_index), error, quality,
                   bool(msg.accepted), _text(str(msg.reason), f"{TRACKER_ERROR} reason"))


@dataclass(frozen=True)
class TruthError:
    """The sim's true via-point error (``via_task - true marker``, task frame) and the
    largest true path error over the knot span that starts at this via-point."""

    stamp_ns: int
    cycle: int
    via_index: int
    error: FloatArray
    span_pos_max: float
    span_rot_max: float

    def encode(self) -> bytes:
        e = _check_finite_out(np.asarray(self.error, dtype=np.float64), "truth error")
        if e.shape != (6,):
            raise ValueError(f"truth error must have shape (6,), got {e.shape}")
        spans = np.array([self.span_pos_max, self.span_rot_max])
        _check_finite_out(spans, "span maxima")
        msg = cast(Any, TruthErrorMsg(stamp_ns=self.stamp_ns, cycle=self.cycle,
                                      via_index=self.via_index,
                                      position_norm=float(np.linalg.norm(e[:3])),
                                      rotation_angle=float(np.linalg.norm(e[3:])),
                                      span_pos_max=self.span_pos_max,
                                      span_rot_max=self.span_rot_max))
        _pose6_to_proto(e, msg.error)
        return _serialize(msg)

    @classmethod
    def decode(cls, data: bytes) -> TruthError:
        msg = cast(Any, _parse(TruthErrorMsg, data, TRUTH_ERROR))
        error = _pose6_from_proto(msg.error, f"{TRUTH_ERROR} error")
        spans = _finite(np.array([msg.span_pos_max, msg.span_rot_max], dtype=np.float64),
                        f"{TRUTH_ERROR} span maxima")
        if np.any(spans < 0):
            raise DecodeError(f"{TRUTH_ERROR}: span maxima {spans.tolist()} must be >= 0")
        return cls(int(msg.stamp_ns), int(msg.cycle), int(msg.via_index), error,
                   float(spans[0]), float(spans[1]))


# --------------------------------------------------------------------------- rc/sim

@dataclass(frozen=True)
class ControlPoints:
    """The rc's control points (n_points, dim) in ``frame_id`` for ``cycle``."""

    stamp_ns: int
    cycle: int
    values: FloatArray
    frame_id: str = "base"

    def encode(self) -> bytes:
        v = _check_finite_out(np.asarray(self.values, dtype=np.float64), "control points")
        if v.ndim != 2 or 0 in v.shape:
            raise ValueError(f"control points must be (n_points, dim), got {v.shape}")
        msg = cast(Any, ControlPointsMsg(stamp_ns=self.stamp_ns, cycle=self.cycle,
                                         frame_id=self.frame_id, n_points=v.shape[0],
                                         dim=v.shape[1]))
        msg.values.extend(v.ravel().tolist())
        return _serialize(msg)

    @classmethod
    def decode(cls, data: bytes) -> ControlPoints:
        msg = cast(Any, _parse(ControlPointsMsg, data, RC_CONTROL_POINTS))
        n, dim = int(msg.n_points), int(msg.dim)
        if not (0 < n <= 100_000 and 0 < dim <= 64) or len(msg.values) != n * dim:
            raise DecodeError(f"{RC_CONTROL_POINTS}: {len(msg.values)} values for {n} points "
                              f"of dim {dim}; expected n*dim values, n, dim > 0")
        values = _finite(np.array(msg.values, dtype=np.float64).reshape(n, dim),
                         f"{RC_CONTROL_POINTS} values")
        return cls(int(msg.stamp_ns), int(msg.cycle), values,
                   _text(str(msg.frame_id), "frame"))


@dataclass(frozen=True)
class RcStatus:
    """What the rc is doing: cycle, gain, health and what it left out (counted reasons)."""

    stamp_ns: int
    cycle: int
    knot: int
    kp: float
    degree: int
    mode: str
    health: str = "ok"
    learning: bool = True
    used: int = 0
    missing: int = 0
    rejected: int = 0
    refused: Mapping[str, int] = field(default_factory=dict)
    message: str = ""

    def encode(self) -> bytes:
        if not np.isfinite(self.kp):
            raise ValueError("kp is NaN or inf")
        msg = cast(Any, RcStatusMsg(stamp_ns=self.stamp_ns, cycle=self.cycle, knot=self.knot,
                                    kp=self.kp, degree=self.degree, mode=self.mode,
                                    health=self.health, learning=self.learning,
                                    used=self.used, missing=self.missing,
                                    rejected=self.rejected, message=self.message))
        _counts_to_proto(self.refused, msg.refused)
        return _serialize(msg)

    @classmethod
    def decode(cls, data: bytes) -> RcStatus:
        msg = cast(Any, _parse(RcStatusMsg, data, RC_STATUS))
        kp = float(msg.kp)
        if not np.isfinite(kp):
            raise DecodeError(f"{RC_STATUS}: kp is NaN or inf")
        return cls(int(msg.stamp_ns), int(msg.cycle), int(msg.knot), kp, int(msg.degree),
                   _text(str(msg.mode), "mode"), _text(str(msg.health), "health"),
                   bool(msg.learning), int(msg.used), int(msg.missing), int(msg.rejected),
                   _counts_from_proto(msg.refused, RC_STATUS),
                   _text(str(msg.message), "message", 2000))


@dataclass(frozen=True)
class SimStatus:
    """Sim progress: last simulated sample and knot, health, underruns, refused chunks.

    ``buffer_end`` is the first sample the sim has no setpoint for: in realtime, once the
    clock passes it the robot holds the setpoint of sample ``buffer_end - 1`` (an
    underrun), and a chunk that resumes the stream must start from that setpoint.
    """

    stamp_ns: int
    sample: int
    knot: int
    health: str = "ok"
    underruns: int = 0
    refused: Mapping[str, int] = field(default_factory=dict)
    message: str = ""
    buffer_end: int = 0

    def encode(self) -> bytes:
        msg = cast(Any, SimStatusMsg(stamp_ns=self.stamp_ns, sample=self.sample,
                                     knot=self.knot, health=self.health,
                                     underruns=self.underruns, message=self.message,
                                     buffer_end=self.buffer_end))
        _counts_to_proto(self.refused, msg.refused)
        return _serialize(msg)

    @classmethod
    def decode(cls, data: bytes) -> SimStatus:
        msg = cast(Any, _parse(SimStatusMsg, data, SIM_STATUS))
        return cls(int(msg.stamp_ns), int(msg.sample), int(msg.knot),
                   _text(str(msg.health), "health"), int(msg.underruns),
                   _counts_from_proto(msg.refused, SIM_STATUS),
                   _text(str(msg.message), "message", 2000), int(msg.buffer_end))


# ---------------------------------------------------------------------------- scene

_COLORS: Final[Mapping[str, tuple[float, float, float, float]]] = {
    "via": (0.1, 0.6, 1.0, 1.0),
    "path": (0.2, 0.8, 0.2, 1.0),
    "control": (1.0, 0.5, 0.0, 1.0),
    "measured": (1.0, 0.1, 0.1, 1.0),
}


@dataclass(frozen=True)
class SceneEntity:
    """Points drawn as small spheres (``kind='spheres'``) or a closed line (``'line'``)."""

    id: str
    frame_id: str
    kind: str
    points: FloatArray


@dataclass(frozen=True)
class Scene:
    """A foxglove.SceneUpdate of point sets: via-points, desired path, control points."""

    stamp_ns: int
    entities: tuple[SceneEntity, ...]

    def encode(self) -> bytes:
        msg = SceneUpdate()
        for ent in self.entities:
            pts = _check_finite_out(np.asarray(ent.points, dtype=np.float64), ent.id)
            if pts.ndim != 2 or pts.shape[1] != 3:
                raise ValueError(f"scene entity {ent.id}: points must be (k, 3), got {pts.shape}")
            e = msg.entities.add(id=ent.id, frame_id=ent.frame_id, frame_locked=True)
            _stamp_to_proto(self.stamp_ns, e.timestamp)
            rgba = _COLORS.get(ent.id.split("/")[0], (0.8, 0.8, 0.8, 1.0))
            color = Color(r=rgba[0], g=rgba[1], b=rgba[2], a=rgba[3])
            if ent.kind == "spheres":
                for p in pts:
                    s = e.spheres.add(color=color)
                    s.pose.position.x, s.pose.position.y, s.pose.position.z = (float(v) for v in p)
                    s.pose.orientation.w = 1.0
                    s.size.x = s.size.y = s.size.z = 0.004
            elif ent.kind == "line":
                line = e.lines.add(type=LinePrimitive.LINE_LOOP, thickness=0.002, color=color)
                line.pose.orientation.w = 1.0
                for p in pts:
                    line.points.add(x=float(p[0]), y=float(p[1]), z=float(p[2]))
            else:
                raise ValueError(f"scene entity kind {ent.kind!r}; expected 'spheres' or 'line'")
        return _serialize(msg)

    @classmethod
    def decode(cls, data: bytes) -> Scene:
        msg = _parse(SceneUpdate, data, SCENE)
        out: list[SceneEntity] = []
        stamp = 0
        for e in msg.entities:
            stamp = max(stamp, _stamp_from_proto(e.timestamp, SCENE))
            if e.spheres and not e.lines:
                kind = "spheres"
                pts = [(s.pose.position.x, s.pose.position.y, s.pose.position.z)
                       for s in e.spheres]
            elif e.lines and not e.spheres and len(e.lines) == 1:
                kind = "line"
                pts = [(p.x, p.y, p.z) for p in e.lines[0].points]
            else:
                raise DecodeError(f"{SCENE}: entity {e.id!r} must hold spheres or one line")
            arr = _finite(np.array(pts, dtype=np.float64).reshape(-1, 3), f"{SCENE} {e.id}")
            out.append(SceneEntity(_text(str(e.id), "id"), _text(str(e.frame_id), "frame"),
                                   kind, arr))
        return cls(stamp, tuple(out))


#: channel name -> decoder of its bytes
DECODERS: Final[Mapping[str, Callable[[bytes], object]]] = {
    ROBOT_SETPOINTS: SetpointChunk.decode,
    ROBOT_JOINT_STATES: JointStates.decode,
    CAMERA_RGB: RgbImage.decode,
    CAMERA_DEPTH: DepthImage.decode,
    CAMERA_INFO: CameraInfo.decode,
    TRACKER_POSE: PoseStamped.decode,
    TRACKER_ERROR: PoseError.decode,
    RC_CONTROL_POINTS: ControlPoints.decode,
    RC_STATUS: RcStatus.decode,
    RC_DESIRED_POSE: PoseStamped.decode,
    SIM_STATUS: SimStatus.decode,
    TRUTH_MARKER_POSE: PoseStamped.decode,
    TRUTH_ERROR: TruthError.decode,
    TF: Transforms.decode,
    SCENE: Scene.decode,
}


def decode(name: str, data: bytes) -> object:
    """Decode the bytes of channel ``name`` (raises DecodeError on bad input)."""
    return DECODERS[topic_of(name).name](data)


def schema_data(name: str) -> bytes:
    """The MCAP schema record data (a serialised FileDescriptorSet) of channel ``name``."""
    from mcap_protobuf.schema import build_file_descriptor_set

    return cast(bytes, build_file_descriptor_set(topic_of(name).schema).SerializeToString())
