"""The small conversions every message shares: parsing and serialising protobuf, stamps,
finite checks, poses and transforms, bounded text and counted reasons.

Decoders validate and raise :class:`vision_rc.errors.DecodeError` with the reason; encoders
refuse NaN with ``ValueError`` (a NaN never leaves a service).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, Final

import numpy as np
from google.protobuf.message import DecodeError as ProtobufDecodeError
from google.protobuf.message import Message
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from vision_rc.errors import DecodeError

__all__ = [
    "MAX_IMAGE_SIDE",
    "MAX_POSITION_M",
    "MAX_REASON_LEN",
    "FloatArray",
    "as_transform_arg",
    "check_finite_out",
    "counts_from_proto",
    "counts_to_proto",
    "finite",
    "parse_message",
    "pose6_from_proto",
    "pose6_to_proto",
    "serialize",
    "stamp_from_proto",
    "stamp_to_proto",
    "text",
    "transform_from_parts",
    "transform_from_pose",
    "transform_to_pose",
]

#: image sides beyond this are refused (no camera of this cell is that large)
MAX_IMAGE_SIDE: Final = 8192
#: poses beyond this distance from their frame's origin (m) are refused as garbage
MAX_POSITION_M: Final = 100.0
#: the rc/tracker reason strings are short identifiers, not prose
MAX_REASON_LEN: Final = 200

FloatArray = NDArray[np.float64]


def parse_message(cls: type[Message], data: bytes | bytearray | memoryview, what: str) -> Any:
    msg = cls()
    try:
        msg.ParseFromString(bytes(data) if not isinstance(data, bytes) else data)
    except (ProtobufDecodeError, RuntimeError, ValueError, TypeError) as exc:
        raise DecodeError(f"{what}: not a valid {cls.DESCRIPTOR.full_name} ({exc})") from None
    return msg


def serialize(msg: Any) -> bytes:
    return bytes(msg.SerializeToString())


def stamp_to_proto(stamp_ns: int, ts: Any) -> None:
    if stamp_ns < 0:
        raise ValueError(f"stamp_ns must be >= 0, got {stamp_ns}")
    ts.seconds, ts.nanos = divmod(int(stamp_ns), 1_000_000_000)


def stamp_from_proto(ts: Any, what: str) -> int:
    seconds, nanos = int(ts.seconds), int(ts.nanos)
    if seconds < 0 or not 0 <= nanos < 1_000_000_000:
        raise DecodeError(f"{what}: timestamp {seconds}s {nanos}ns is not a valid "
                          f"non-negative time")
    return seconds * 1_000_000_000 + nanos


def finite(values: FloatArray, what: str) -> FloatArray:
    if not np.all(np.isfinite(values)):
        raise DecodeError(f"{what} contains NaN or inf")
    return values


def check_finite_out(values: FloatArray, what: str) -> FloatArray:
    """Encoders refuse NaN too: a NaN never leaves a service."""
    if not np.all(np.isfinite(values)):
        raise ValueError(f"{what} contains NaN or inf; refusing to encode it")
    return values


def pose6_to_proto(vec: FloatArray, msg: Any) -> None:
    msg.x, msg.y, msg.z, msg.rx, msg.ry, msg.rz = (float(v) for v in vec)


def pose6_from_proto(msg: Any, what: str) -> FloatArray:
    vec = np.array([msg.x, msg.y, msg.z, msg.rx, msg.ry, msg.rz], dtype=np.float64)
    return finite(vec, what)


def transform_to_pose(T: FloatArray, pose: Any) -> None:
    quat = Rotation.from_matrix(T[:3, :3]).as_quat()
    pose.position.x, pose.position.y, pose.position.z = (float(v) for v in T[:3, 3])
    q = pose.orientation
    q.x, q.y, q.z, q.w = (float(v) for v in quat)


def transform_from_parts(position: Sequence[float], quat_xyzw: Sequence[float],
                          what: str) -> FloatArray:
    p = finite(np.asarray(position, dtype=np.float64), f"{what} position")
    q = finite(np.asarray(quat_xyzw, dtype=np.float64), f"{what} quaternion")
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


def transform_from_pose(pose: Any, what: str) -> FloatArray:
    p, q = pose.position, pose.orientation
    return transform_from_parts((p.x, p.y, p.z), (q.x, q.y, q.z, q.w), what)


def as_transform_arg(T: Any, what: str) -> FloatArray:
    arr = np.asarray(T, dtype=np.float64)
    if arr.shape != (4, 4):
        raise ValueError(f"{what} must have shape (4, 4), got {arr.shape}")
    return check_finite_out(arr, what)


def text(value: str, what: str, max_len: int = MAX_REASON_LEN) -> str:
    if len(value) > max_len:
        raise DecodeError(f"{what} is {len(value)} characters long; at most {max_len} allowed")
    return value


def counts_to_proto(counts: Mapping[str, int], repeated: Any) -> None:
    for reason, count in sorted(counts.items()):
        repeated.add(reason=reason, count=int(count))


def counts_from_proto(repeated: Any, what: str) -> dict[str, int]:
    out: dict[str, int] = {}
    for entry in repeated:
        reason = text(str(entry.reason), f"{what} reason")
        if not reason or reason in out:
            raise DecodeError(f"{what}: empty or repeated reason {reason!r}")
        out[reason] = int(entry.count)
    return out
