"""Poses and the TF tree: ``foxglove.PoseInFrame`` and ``foxglove.FrameTransforms``."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.PoseInFrame_pb2 import PoseInFrame
from scipy.spatial.transform import Rotation

from vision_rc.errors import DecodeError
from vision_rc.wire.codec import (
    FloatArray,
    as_transform_arg,
    parse_message,
    serialize,
    stamp_from_proto,
    stamp_to_proto,
    text,
    transform_from_parts,
    transform_from_pose,
    transform_to_pose,
)
from vision_rc.wire.keys import TF

__all__ = ["PoseStamped", "Transform", "Transforms"]


@dataclass(frozen=True)
class PoseStamped:
    """``frame_id_T_child`` at ``stamp_ns`` (foxglove.PoseInFrame)."""

    stamp_ns: int
    frame_id: str
    T: FloatArray

    def encode(self) -> bytes:
        msg = PoseInFrame(frame_id=self.frame_id)
        stamp_to_proto(self.stamp_ns, msg.timestamp)
        transform_to_pose(as_transform_arg(self.T, "pose"), msg.pose)
        return serialize(msg)

    @classmethod
    def decode(cls, data: bytes) -> PoseStamped:
        msg = parse_message(PoseInFrame, data, "pose")
        if not msg.frame_id:
            raise DecodeError("pose: frame_id is empty; expected the frame the pose is in")
        return cls(stamp_from_proto(msg.timestamp, "pose"), text(str(msg.frame_id), "frame"),
                   transform_from_pose(msg.pose, "pose"))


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
        Ts = [as_transform_arg(tf.T, f"{tf.parent}_T_{tf.child}") for tf in self.transforms]
        # every edge's quaternion in one call (each the same as on its own; scipy's cost
        # is mostly per call)
        quats = Rotation.from_matrix(np.array([T[:3, :3] for T in Ts])).as_quat() if Ts else ()
        for tf, T, quat in zip(self.transforms, Ts, quats, strict=True):
            entry = msg.transforms.add(parent_frame_id=tf.parent, child_frame_id=tf.child)
            stamp_to_proto(self.stamp_ns, entry.timestamp)
            entry.translation.x, entry.translation.y, entry.translation.z = (
                float(v) for v in T[:3, 3])
            r = entry.rotation
            r.x, r.y, r.z, r.w = (float(v) for v in quat)
        return serialize(msg)

    @classmethod
    def decode(cls, data: bytes) -> Transforms:
        msg = parse_message(FrameTransforms, data, TF)
        out: list[Transform] = []
        stamp = 0
        for entry in msg.transforms:
            parent, child = str(entry.parent_frame_id), str(entry.child_frame_id)
            if not parent or not child or parent == child:
                raise DecodeError(f"{TF}: edge {parent!r} -> {child!r}; expected two "
                                  "different non-empty frame names")
            stamp = max(stamp, stamp_from_proto(entry.timestamp, TF))
            t, r = entry.translation, entry.rotation
            out.append(Transform(text(parent, "frame"), text(child, "frame"),
                                 transform_from_parts((t.x, t.y, t.z), (r.x, r.y, r.z, r.w),
                                                       f"{TF} {parent}_T_{child}")))
        return cls(stamp, tuple(out))
