"""The 3-D panel's scene as ``foxglove.SceneUpdate``: point sets (via-points, paths,
control points) and shapes (the robot's links: cubes, spheres, cylinders and models).

A point set is an entity of ``kind`` ``"spheres"`` (small spheres) or ``"line"`` (a
closed line). A ``"shapes"`` entity holds :class:`Primitive` s -- Foxglove's
``CubePrimitive``, ``SpherePrimitive``, ``CylinderPrimitive`` and ``ModelPrimitive`` (a
mesh, its bytes embedded in ``data`` with a ``media_type``, or a ``url``) -- and says so
in its metadata (``kind = shapes``), so a decoder tells a link's spheres from a point
set. Every entity is frame-locked with lifetime 0: it stays until replaced.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from enum import StrEnum
from typing import Any, Final

import numpy as np
from foxglove_schemas_protobuf.Color_pb2 import Color
from foxglove_schemas_protobuf.CubePrimitive_pb2 import CubePrimitive
from foxglove_schemas_protobuf.CylinderPrimitive_pb2 import CylinderPrimitive
from foxglove_schemas_protobuf.LinePrimitive_pb2 import LinePrimitive
from foxglove_schemas_protobuf.ModelPrimitive_pb2 import ModelPrimitive
from foxglove_schemas_protobuf.SceneEntity_pb2 import SceneEntity as SceneEntityProto
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from foxglove_schemas_protobuf.SpherePrimitive_pb2 import SpherePrimitive

from vision_rc.errors import DecodeError
from vision_rc.wire.codec import (
    FloatArray,
    as_transform_arg,
    check_finite_out,
    finite,
    parse_message,
    serialize,
    stamp_from_proto,
    stamp_to_proto,
    text,
    transform_from_pose,
    transform_to_pose,
)
from vision_rc.wire.keys import SCENE

__all__ = ["EntityKind", "Primitive", "PrimitiveKind", "Scene", "SceneEntity"]

_COLORS: Final[Mapping[str, tuple[float, float, float, float]]] = {
    "via": (0.1, 0.6, 1.0, 1.0),
    "path": (0.2, 0.8, 0.2, 1.0),
    "control": (1.0, 0.5, 0.0, 1.0),
    "measured": (1.0, 0.1, 0.1, 1.0),
}


#: the metadata a ``"shapes"`` entity carries (module doc)
_SHAPES_METADATA: Final = ("kind", "shapes")
#: a model's media type: at most this long (``model/vnd.collada+xml`` is 22)
_MAX_MEDIA_TYPE_LEN: Final = 100


class EntityKind(StrEnum):
    """What a :class:`SceneEntity` draws."""

    SPHERES = "spheres"  # its points as small spheres
    LINE = "line"  # its points as a closed line
    SHAPES = "shapes"  # its primitives


class PrimitiveKind(StrEnum):
    """Which Foxglove primitive a :class:`Primitive` is."""

    CUBE = "cube"
    SPHERE = "sphere"
    CYLINDER = "cylinder"
    MODEL = "model"


@dataclass(frozen=True)
class Primitive:
    """One shape of a ``"shapes"`` entity, at ``pose`` (``frame_T_shape``, 4 x 4).

    ``size`` (m): a cube's edges; a sphere's diameters; a cylinder's diameters (x, y) and
    height (z, its axis); for a model, its scale per axis. A model is its file's bytes
    (``data``, with ``media_type`` such as ``"model/stl"``) or a ``url``;
    ``override_color`` paints it in ``color`` instead of its own materials.
    """

    kind: PrimitiveKind
    pose: FloatArray
    size: FloatArray
    color: tuple[float, float, float, float] = (0.8, 0.8, 0.8, 1.0)
    data: bytes = b""
    media_type: str = ""
    url: str = ""
    override_color: bool = False


@dataclass(frozen=True)
class SceneEntity:
    """Points drawn as small spheres (``kind='spheres'``) or a closed line (``'line'``), or
    shapes (``kind='shapes'``: ``primitives``; ``points`` is then empty)."""

    id: str
    frame_id: str
    kind: str
    points: FloatArray
    primitives: tuple[Primitive, ...] = ()


def _set_color(color: Any, rgba: tuple[float, float, float, float]) -> None:
    color.r, color.g, color.b, color.a = (float(v) for v in rgba)


def _encode_primitive(e: SceneEntityProto, ent_id: str, p: Primitive) -> None:
    size = check_finite_out(np.asarray(p.size, dtype=np.float64), f"{ent_id} size")
    if size.shape != (3,) or np.any(size <= 0):
        raise ValueError(f"scene entity {ent_id}: a {p.kind} needs 3 positive sizes, got "
                         f"{size.tolist()}")
    shape: Any
    if p.kind == PrimitiveKind.CUBE:
        shape = CubePrimitive()
    elif p.kind == PrimitiveKind.SPHERE:
        shape = SpherePrimitive()
    elif p.kind == PrimitiveKind.CYLINDER:
        shape = CylinderPrimitive(bottom_scale=1.0, top_scale=1.0)
    elif p.kind == PrimitiveKind.MODEL:
        if not p.data and not p.url:
            raise ValueError(f"scene entity {ent_id}: a model needs data or a url")
        shape = ModelPrimitive(override_color=p.override_color, url=p.url,
                               media_type=p.media_type, data=p.data)
    else:
        raise ValueError(f"scene entity {ent_id}: primitive kind {p.kind!r}; expected one "
                         f"of {', '.join(k.value for k in PrimitiveKind)}")
    transform_to_pose(as_transform_arg(p.pose, f"{ent_id} pose"), shape.pose)
    vec = shape.scale if p.kind == PrimitiveKind.MODEL else shape.size
    vec.x, vec.y, vec.z = (float(v) for v in size)
    _set_color(shape.color, p.color)
    {PrimitiveKind.CUBE: e.cubes, PrimitiveKind.SPHERE: e.spheres,
     PrimitiveKind.CYLINDER: e.cylinders, PrimitiveKind.MODEL: e.models}[p.kind].append(shape)


def _decode_primitives(e: Any, what: str) -> tuple[Primitive, ...]:
    out: list[Primitive] = []
    groups: tuple[tuple[PrimitiveKind, Any], ...] = (
        (PrimitiveKind.CUBE, e.cubes), (PrimitiveKind.SPHERE, e.spheres),
        (PrimitiveKind.CYLINDER, e.cylinders), (PrimitiveKind.MODEL, e.models))
    for kind, shapes in groups:
        for s in shapes:
            v = s.scale if kind == PrimitiveKind.MODEL else s.size
            size = finite(np.array([v.x, v.y, v.z], dtype=np.float64), f"{what} size")
            if np.any(size <= 0):
                raise DecodeError(f"{what}: a {kind} with size {size.tolist()}; expected 3 "
                                  "positive sizes")
            c = s.color
            model = kind == PrimitiveKind.MODEL
            if model and not s.data and not s.url:
                raise DecodeError(f"{what}: a model without data or url")
            out.append(Primitive(
                kind, transform_from_pose(s.pose, f"{what} pose"), size,
                (float(c.r), float(c.g), float(c.b), float(c.a)),
                bytes(s.data) if model else b"",
                text(str(s.media_type), "media type", _MAX_MEDIA_TYPE_LEN) if model else "",
                str(s.url) if model else "", bool(s.override_color) if model else False))
    return tuple(out)


@dataclass(frozen=True)
class Scene:
    """A foxglove.SceneUpdate: point sets (via-points, desired path, control points) and
    shapes (the robot's links)."""

    stamp_ns: int
    entities: tuple[SceneEntity, ...]

    def encode(self) -> bytes:
        msg = SceneUpdate()
        for ent in self.entities:
            if ent.kind == EntityKind.SHAPES:
                e = msg.entities.add(id=ent.id, frame_id=ent.frame_id, frame_locked=True)
                stamp_to_proto(self.stamp_ns, e.timestamp)
                e.metadata.add(key=_SHAPES_METADATA[0], value=_SHAPES_METADATA[1])
                for prim in ent.primitives:
                    _encode_primitive(e, ent.id, prim)
                continue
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
                raise ValueError(f"scene entity kind {ent.kind!r}; expected 'spheres', 'line' "
                                 "or 'shapes'")
        return serialize(msg)

    @classmethod
    def decode(cls, data: bytes) -> Scene:
        msg = parse_message(SceneUpdate, data, SCENE)
        out: list[SceneEntity] = []
        stamp = 0
        for e in msg.entities:
            stamp = max(stamp, stamp_from_proto(e.timestamp, SCENE))
            if any((kv.key, kv.value) == _SHAPES_METADATA for kv in e.metadata):
                what = f"{SCENE} {e.id}"
                out.append(SceneEntity(text(str(e.id), "id"), text(str(e.frame_id), "frame"),
                                       EntityKind.SHAPES, np.zeros((0, 3)),
                                       _decode_primitives(e, what)))
                continue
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
