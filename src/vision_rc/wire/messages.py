"""Every message of the cell: zenoh keys, MCAP topics and schemas, encoders, decoders.

This module is the one place a reader finds the wire format: it defines the robot, error,
rc and sim messages and re-exports the rest, so ``from vision_rc.wire import messages as
msg`` and ``msg.X`` reach every key, schema and message type. The pieces live by concept:

- :mod:`~vision_rc.wire.keys`: channel names, :class:`Topic` (key, schema, MCAP topic) and
  the key helpers;
- :mod:`~vision_rc.wire.camera_messages`: RGB, depth and camera info;
- :mod:`~vision_rc.wire.poses`: poses and the TF tree;
- :mod:`~vision_rc.wire.scene`: the 3-D panel's point sets;
- :mod:`~vision_rc.wire.codec`: the conversions they share;
- ``wire/proto/vision_rc.proto``: the project's own protobuf types, with explicit field
  numbers (``vision_rc_pb2`` is generated from it by ``protoc``).

The bytes a service puts on zenoh are exactly the bytes the recorder writes into the MCAP
file (the recorder never re-encodes), so a log replays bit for bit and Foxglove opens it
without any configuration.

Encoding: protobuf, for everything.

- What Foxglove draws uses the **official Foxglove schemas** from
  ``foxglove-schemas-protobuf`` (``foxglove.RawImage``, ``foxglove.CameraCalibration``,
  ``foxglove.FrameTransforms``, ``foxglove.PoseInFrame``, ``foxglove.SceneUpdate``,
  ``foxglove.JointStates``). We use that package rather than ``foxglove-sdk`` because
  the generated ``*_pb2`` classes are plain protobuf messages: the same object serialises
  for zenoh and is described for MCAP by ``mcap_protobuf.schema.build_file_descriptor_set``,
  with no server, no SDK runtime and no second copy of the schema.
- The project's own messages (setpoint chunks, pose errors with cycle/via/quality, rc
  status, ...) are protobuf too, declared in the checked-in ``vision_rc.proto`` with
  explicit field numbers: a field added later takes a new number, so logs written before
  it still decode. The MCAP schema record is the ``FileDescriptorSet`` Foxglove needs to
  decode and plot every field (its file name stays ``vision_rc/messages.proto``, the name
  the records carried before the ``.proto`` was checked in, so old and new logs share one
  schema). Protobuf over JSON because a 640x480 depth image must cross the wire in well
  under a millisecond, and one encoding for all channels keeps the recorder a pure
  pass-through. Errors are flat named fields (``error.x`` ... ``error.rz``) so Foxglove's
  plot panel takes ``/tracker/error.error.y`` directly.

Keys are ``vrc/<cell>/<name>`` (docs/architecture.md §5); the MCAP topic of ``<name>`` is
``/<name>`` (cell-independent, so ``vision-rc play`` can republish a log into any cell).

Decoders validate: shapes, sizes, NaN/inf, ranges. Any bad input raises
:class:`vision_rc.errors.DecodeError` with the reason -- never another exception, never
a NaN in the result (a hypothesis fuzz test over every decoder holds them to that).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, Final, cast

import numpy as np
from foxglove_schemas_protobuf.JointStates_pb2 import JointStates as FoxgloveJointStates

from vision_rc.errors import DecodeError
from vision_rc.wire.camera_messages import CameraInfo, DepthImage, RgbImage
from vision_rc.wire.codec import (
    MAX_IMAGE_SIDE,
    MAX_POSITION_M,
    MAX_REASON_LEN,
    FloatArray,
    check_finite_out,
    counts_from_proto,
    counts_to_proto,
    finite,
    parse_message,
    pose6_from_proto,
    pose6_to_proto,
    serialize,
    stamp_from_proto,
    stamp_to_proto,
    text,
)
from vision_rc.wire.keys import (
    CAMERA_DEPTH,
    CAMERA_INFO,
    CAMERA_RGB,
    DEFAULT_CELL_NAME,
    KEY_ROOT,
    RC_CONTROL_POINTS,
    RC_DESIRED_POSE,
    RC_STATUS,
    ROBOT_JOINT_STATES,
    ROBOT_SETPOINTS,
    SCENE,
    SIM_STATUS,
    SIM_WAITING,
    TF,
    TOPICS,
    TRACKER_ERROR,
    TRACKER_POSE,
    TRUTH_ERROR,
    TRUTH_MARKER_POSE,
    ControlPointsMsg,
    PoseErrorMsg,
    RcStatusMsg,
    SetpointChunkMsg,
    SimStatusMsg,
    Topic,
    TruthErrorMsg,
    alive_key,
    key,
    liveliness_prefix,
    name_from_key,
    topic_of,
)
from vision_rc.wire.poses import PoseStamped, Transform, Transforms
from vision_rc.wire.scene import Scene, SceneEntity

__all__ = [
    "CAMERA_DEPTH",
    "CAMERA_INFO",
    "CAMERA_RGB",
    "DECODERS",
    "DEFAULT_CELL_NAME",
    "KEY_ROOT",
    "MAX_IMAGE_SIDE",
    "MAX_POSITION_M",
    "MAX_REASON_LEN",
    "MAX_RUN_ID_BYTES",
    "MAX_TAG_BYTES",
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
    "CameraInfo",
    "ControlPoints",
    "ControlPointsMsg",
    "DepthImage",
    "FloatArray",
    "JointStates",
    "PoseError",
    "PoseErrorMsg",
    "PoseStamped",
    "RcStatus",
    "RcStatusMsg",
    "RgbImage",
    "Scene",
    "SceneEntity",
    "SetpointChunk",
    "SetpointChunkMsg",
    "SimStatus",
    "SimStatusMsg",
    "Topic",
    "Transform",
    "Transforms",
    "TruthError",
    "TruthErrorMsg",
    "alive_key",
    "decode",
    "key",
    "liveliness_prefix",
    "name_from_key",
    "schema_data",
    "topic_of",
]


# ---------------------------------------------------------------------------- robot

#: the longest ``run_id`` and ``tag`` a setpoint chunk may carry (bytes)
MAX_RUN_ID_BYTES: Final = 64
MAX_TAG_BYTES: Final = 64


@dataclass(frozen=True)
class JointStates:
    """Joint positions (rad) and velocities (rad/s) at ``stamp_ns`` (foxglove.JointStates)."""

    stamp_ns: int
    names: tuple[str, ...]
    positions: FloatArray
    velocities: FloatArray

    def encode(self) -> bytes:
        q = check_finite_out(np.asarray(self.positions, dtype=np.float64), "positions")
        dq = check_finite_out(np.asarray(self.velocities, dtype=np.float64), "velocities")
        if not (q.shape == dq.shape == (len(self.names),)):
            raise ValueError(f"positions {q.shape} and velocities {dq.shape} must both have "
                             f"shape ({len(self.names)},), one per joint name")
        msg = FoxgloveJointStates()
        stamp_to_proto(self.stamp_ns, msg.timestamp)
        for name, p, v in zip(self.names, q, dq, strict=True):
            msg.joints.add(name=name, position=float(p), velocity=float(v))
        return serialize(msg)

    @classmethod
    def decode(cls, data: bytes) -> JointStates:
        msg = parse_message(FoxgloveJointStates, data, ROBOT_JOINT_STATES)
        names = tuple(text(str(j.name), "joint name") for j in msg.joints)
        if not names or len(set(names)) != len(names):
            raise DecodeError(f"{ROBOT_JOINT_STATES}: joint names {names}; expected at least "
                              "one, all different")
        q = finite(np.array([j.position for j in msg.joints], dtype=np.float64),
                    f"{ROBOT_JOINT_STATES} positions")
        dq = finite(np.array([j.velocity for j in msg.joints], dtype=np.float64),
                     f"{ROBOT_JOINT_STATES} velocities")
        return cls(stamp_from_proto(msg.timestamp, ROBOT_JOINT_STATES), names, q, dq)


@dataclass(frozen=True)
class SetpointChunk:
    """Joint setpoints for samples ``start_sample .. start_sample + len(positions) - 1``.

    ``positions`` is (n_samples, n_joints) rad, one row per controller period
    ``sample_period_ns``. ``knot`` is the knot span the chunk starts (start_sample / N) and
    ``cycle`` the rc cycle it belongs to (-1 during the lead-in).

    ``seq``, ``run_id`` and ``tag`` authenticate it (contract v2,
    :mod:`vision_rc.wire.auth`): 0, ``b""`` and ``b""`` in an unsigned chunk. ``encode``
    writes the tag last, so the bytes before it are what the tag covers; a chunk is
    signed by :meth:`vision_rc.wire.auth.ChunkSigner.sign`, never by setting ``tag`` here.
    """

    start_sample: int
    sample_period_ns: int
    positions: FloatArray
    cycle: int = -1
    knot: int = 0
    seq: int = 0
    run_id: bytes = b""
    tag: bytes = b""

    def encode(self) -> bytes:
        q = np.asarray(self.positions, dtype=np.float64)
        if q.ndim != 2 or q.shape[0] == 0 or q.shape[1] == 0:
            raise ValueError(f"setpoints must be (n_samples, n_joints), got {q.shape}")
        check_finite_out(q, "setpoints")
        if self.sample_period_ns <= 0 or self.start_sample < 0:
            raise ValueError("sample_period_ns must be > 0 and start_sample >= 0")
        msg = SetpointChunkMsg(start_sample=self.start_sample,
                               sample_period_ns=self.sample_period_ns, n_samples=q.shape[0],
                               n_joints=q.shape[1], cycle=self.cycle, knot=self.knot,
                               seq=self.seq, run_id=self.run_id, tag=self.tag)
        cast(Any, msg).positions.extend(q.ravel().tolist())
        return serialize(msg)

    @classmethod
    def decode(cls, data: bytes) -> SetpointChunk:
        msg = cast(Any, parse_message(SetpointChunkMsg, data, ROBOT_SETPOINTS))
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
        finite(q, f"{ROBOT_SETPOINTS} positions")
        if np.any(np.abs(q) > 100.0):
            raise DecodeError(f"{ROBOT_SETPOINTS}: joint setpoints beyond 100 rad")
        run_id, tag = bytes(msg.run_id), bytes(msg.tag)
        if len(run_id) > MAX_RUN_ID_BYTES or len(tag) > MAX_TAG_BYTES:
            raise DecodeError(f"{ROBOT_SETPOINTS}: run_id of {len(run_id)} bytes, tag of "
                              f"{len(tag)}; expected at most {MAX_RUN_ID_BYTES} and "
                              f"{MAX_TAG_BYTES}")
        return cls(int(msg.start_sample), int(msg.sample_period_ns), q, int(msg.cycle),
                   int(msg.knot), int(msg.seq), run_id, tag)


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
        e = check_finite_out(np.asarray(self.error, dtype=np.float64), "pose error")
        if e.shape != (6,):
            raise ValueError(f"pose error must have shape (6,), got {e.shape}")
        if not 0.0 <= self.quality <= 1.0:
            raise ValueError(f"quality must be in [0, 1], got {self.quality}")
        msg = cast(Any, PoseErrorMsg(stamp_ns=self.stamp_ns, cycle=self.cycle,
                                     via_index=self.via_index, quality=self.quality,
                                     accepted=self.accepted, reason=self.reason,
                                     position_norm=float(np.linalg.norm(e[:3])),
                                     rotation_angle=float(np.linalg.norm(e[3:]))))
        pose6_to_proto(e, msg.error)
        return serialize(msg)

    @classmethod
    def decode(cls, data: bytes) -> PoseError:
        msg = cast(Any, parse_message(PoseErrorMsg, data, TRACKER_ERROR))
        error = pose6_from_proto(msg.error, f"{TRACKER_ERROR} error")
        quality = float(msg.quality)
        if not 0.0 <= quality <= 1.0:
            raise DecodeError(f"{TRACKER_ERROR}: quality {quality}; expected a value in [0, 1]")
        if np.any(np.abs(error[:3]) > MAX_POSITION_M) or np.any(np.abs(error[3:]) > np.pi + 1e-9):
            raise DecodeError(f"{TRACKER_ERROR}: error {error.tolist()} out of range "
                              f"(|position| <= {MAX_POSITION_M} m, |rotation| <= pi)")
        return cls(int(msg.stamp_ns), int(msg.cycle), int(msg.via_index), error, quality,
                   bool(msg.accepted), text(str(msg.reason), f"{TRACKER_ERROR} reason"))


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
        e = check_finite_out(np.asarray(self.error, dtype=np.float64), "truth error")
        if e.shape != (6,):
            raise ValueError(f"truth error must have shape (6,), got {e.shape}")
        spans = np.array([self.span_pos_max, self.span_rot_max])
        check_finite_out(spans, "span maxima")
        msg = cast(Any, TruthErrorMsg(stamp_ns=self.stamp_ns, cycle=self.cycle,
                                      via_index=self.via_index,
                                      position_norm=float(np.linalg.norm(e[:3])),
                                      rotation_angle=float(np.linalg.norm(e[3:])),
                                      span_pos_max=self.span_pos_max,
                                      span_rot_max=self.span_rot_max))
        pose6_to_proto(e, msg.error)
        return serialize(msg)

    @classmethod
    def decode(cls, data: bytes) -> TruthError:
        msg = cast(Any, parse_message(TruthErrorMsg, data, TRUTH_ERROR))
        error = pose6_from_proto(msg.error, f"{TRUTH_ERROR} error")
        spans = finite(np.array([msg.span_pos_max, msg.span_rot_max], dtype=np.float64),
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
        v = check_finite_out(np.asarray(self.values, dtype=np.float64), "control points")
        if v.ndim != 2 or 0 in v.shape:
            raise ValueError(f"control points must be (n_points, dim), got {v.shape}")
        msg = cast(Any, ControlPointsMsg(stamp_ns=self.stamp_ns, cycle=self.cycle,
                                         frame_id=self.frame_id, n_points=v.shape[0],
                                         dim=v.shape[1]))
        msg.values.extend(v.ravel().tolist())
        return serialize(msg)

    @classmethod
    def decode(cls, data: bytes) -> ControlPoints:
        msg = cast(Any, parse_message(ControlPointsMsg, data, RC_CONTROL_POINTS))
        n, dim = int(msg.n_points), int(msg.dim)
        if not (0 < n <= 100_000 and 0 < dim <= 64) or len(msg.values) != n * dim:
            raise DecodeError(f"{RC_CONTROL_POINTS}: {len(msg.values)} values for {n} points "
                              f"of dim {dim}; expected n*dim values, n, dim > 0")
        values = finite(np.array(msg.values, dtype=np.float64).reshape(n, dim),
                         f"{RC_CONTROL_POINTS} values")
        return cls(int(msg.stamp_ns), int(msg.cycle), values,
                   text(str(msg.frame_id), "frame"))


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
        counts_to_proto(self.refused, msg.refused)
        return serialize(msg)

    @classmethod
    def decode(cls, data: bytes) -> RcStatus:
        msg = cast(Any, parse_message(RcStatusMsg, data, RC_STATUS))
        kp = float(msg.kp)
        if not np.isfinite(kp):
            raise DecodeError(f"{RC_STATUS}: kp is NaN or inf")
        return cls(int(msg.stamp_ns), int(msg.cycle), int(msg.knot), kp, int(msg.degree),
                   text(str(msg.mode), "mode"), text(str(msg.health), "health"),
                   bool(msg.learning), int(msg.used), int(msg.missing), int(msg.rejected),
                   counts_from_proto(msg.refused, RC_STATUS),
                   text(str(msg.message), "message", 2000))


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
        counts_to_proto(self.refused, msg.refused)
        return serialize(msg)

    @classmethod
    def decode(cls, data: bytes) -> SimStatus:
        msg = cast(Any, parse_message(SimStatusMsg, data, SIM_STATUS))
        return cls(int(msg.stamp_ns), int(msg.sample), int(msg.knot),
                   text(str(msg.health), "health"), int(msg.underruns),
                   counts_from_proto(msg.refused, SIM_STATUS),
                   text(str(msg.message), "message", 2000), int(msg.buffer_end))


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
