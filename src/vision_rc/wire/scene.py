"""The 3-D panel's point sets (via-points, paths, control points) as ``foxglove.SceneUpdate``."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Final

import numpy as np
from foxglove_schemas_protobuf.Color_pb2 import Color
from foxglove_schemas_protobuf.LinePrimitive_pb2 import LinePrimitive
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate

from vision_rc.errors import DecodeError
from vision_rc.wire.codec import (
    FloatArray,
    check_finite_out,
    finite,
    parse_message,
    serialize,
    stamp_from_proto,
    stamp_to_proto,
    text,
)
from vision_rc.wire.keys import SCENE

__all__ = ["Scene", "SceneEntity"]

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
            pts = check_finite_out(np.asarray(ent.points, dtype=np.float64), ent.id)
            if pts.ndim != 2 or pts.shape[1] != 3:
                raise ValueError(f"scene entity {ent.id}: points must be (k, 3), got {pts.shape}")
            e = msg.entities.add(id=ent.id, frame_id=ent.frame_id, frame_locked=True)
            stamp_to_proto(self.stamp_ns, e.timestamp)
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
        return serialize(msg)

    @classmethod
    def decode(cls, data: bytes) -> Scene:
        msg = parse_message(SceneUpdate, data, SCENE)
        out: list[SceneEntity] = []
        stamp = 0
        for e in msg.entities:
            stamp = max(stamp, stamp_from_proto(e.timestamp, SCENE))
            if e.spheres and not e.lines:
                kind = "spheres"
                pts = [(s.pose.position.x, s.pose.position.y, s.pose.position.z)
                       for s in e.spheres]
            elif e.lines and not e.spheres and len(e.lines) == 1:
                kind = "line"
                pts = [(p.x, p.y, p.z) for p in e.lines[0].points]
            else:
                raise DecodeError(f"{SCENE}: entity {e.id!r} must hold spheres or one line")
            arr = finite(np.array(pts, dtype=np.float64).reshape(-1, 3), f"{SCENE} {e.id}")
            out.append(SceneEntity(text(str(e.id), "id"), text(str(e.frame_id), "frame"),
                                   kind, arr))
        return cls(stamp, tuple(out))
