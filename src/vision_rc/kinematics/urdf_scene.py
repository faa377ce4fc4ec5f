"""A URDF drawn in Foxglove's 3-D panel: every link's TF frame and its visual geometry.

What ``robot_state_publisher`` does, without ROS: for every joint of the URDF (fixed
ones too) one TF edge ``parent link -> child link``, its transform from pinocchio's
frame placements of the nominal model at the joint positions the robot reports
(``oMf[parent]^-1 oMf[child]``). The URDF's root link hangs from the cell's ``base``
frame (pinocchio's universe: the identity); the flange link carries the cell's
``flange`` frame (the identity, when the flange link is not itself named ``flange``), so
the tree reads ``task -> camera -> base -> <root> -> ... -> <flange link> -> flange ->
marker`` (docs/architecture.md §3). A link whose name is one of the cell's own frames
(the UR5's ``base`` link, say, which is not its root) is called ``urdf/<name>`` in the
tree, so that it does not take the cell's frame over.

The geometry: one ``"shapes"`` :class:`~vision_rc.wire.scene.SceneEntity` per link
(``robot/<link>``, ``frame_id`` the link's frame, empty for a link without visuals)
holding a primitive per ``<visual>``: ``<box>`` a cube, ``<cylinder>`` a cylinder (axis z,
as in URDF), ``<sphere>`` a sphere, ``<mesh>`` a model with the file's bytes embedded (a
log must be self-contained; ``package://`` and relative URIs resolved as
:func:`vision_rc.cellsetup.urdf.resolve_mesh` does). A mesh that cannot be found or is of
a type Foxglove does not read is left out and named in :attr:`RobotScene.skipped`.
Colours: the visual's ``<material>`` (inline or the robot's named one), else grey.

No zenoh in here: the sim publishes :meth:`RobotScene.scene` once on ``scene`` and
:meth:`RobotScene.transforms` with every joint state on ``tf``.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Final

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray
from scipy.spatial.transform import Rotation

from vision_rc.errors import ConfigError
from vision_rc.kinematics.model import RobotModel
from vision_rc.wire.poses import Transform
from vision_rc.wire.scene import EntityKind, Primitive, PrimitiveKind, Scene, SceneEntity

__all__ = ["CELL_FRAMES", "MESH_MEDIA_TYPES", "LinkEdge", "RobotScene", "link_visuals"]

FloatArray = NDArray[np.float64]

#: the cell's own TF frames (docs/architecture.md §3); a link so named is renamed
CELL_FRAMES: Final = ("task", "camera", "base", "flange", "marker")
#: mesh file suffix -> the media type Foxglove's ModelPrimitive reads
MESH_MEDIA_TYPES: Final[Mapping[str, str]] = {
    ".stl": "model/stl",
    ".dae": "model/vnd.collada+xml",
    ".glb": "model/gltf-binary",
    ".gltf": "model/gltf+json",
    ".obj": "model/obj",
}
_GREY: Final = (0.7, 0.7, 0.7, 1.0)
_ENTITY_PREFIX: Final = "robot/"


@dataclass(frozen=True)
class LinkEdge:
    """One edge of the robot's TF tree: the URDF joint ``joint`` from ``parent`` to
    ``child`` (TF frame names)."""

    joint: str
    parent: str
    child: str


def _floats(value: str | None, n: int, default: tuple[float, ...], where: str) -> FloatArray:
    if value is None:
        return np.array(default, dtype=np.float64)
    try:
        out = np.array([float(v) for v in value.split()], dtype=np.float64)
    except ValueError:
        out = np.array([])
    if out.shape != (n,) or not np.all(np.isfinite(out)):
        raise ConfigError(f"{where}: expected {n} numbers, got {value!r}")
    return out


def _origin(element: ET.Element, where: str) -> FloatArray:
    """``parent_T_element`` of an element's ``<origin xyz rpy>`` (URDF rpy: fixed x, y, z)."""
    origin = element.find("origin")
    T = np.eye(4)
    if origin is not None:
        T[:3, 3] = _floats(origin.get("xyz"), 3, (0.0, 0.0, 0.0), f"{where} origin xyz")
        rpy = _floats(origin.get("rpy"), 3, (0.0, 0.0, 0.0), f"{where} origin rpy")
        T[:3, :3] = Rotation.from_euler("xyz", rpy).as_matrix()
    return T


def _rgba(material: ET.Element | None, named: Mapping[str, tuple[float, ...]],
          where: str) -> tuple[float, float, float, float]:
    if material is None:
        return _GREY
    color = material.find("color")
    if color is not None:
        c = _floats(color.get("rgba"), 4, _GREY, f"{where} material rgba")
    else:
        c = np.array(named.get(str(material.get("name")), _GREY))
    return (float(c[0]), float(c[1]), float(c[2]), float(c[3]))


def _positive(values: FloatArray, where: str) -> FloatArray:
    if np.any(values <= 0):
        raise ConfigError(f"{where}: sizes must be positive, got {values.tolist()}")
    return values


def link_visuals(urdf: str | Path) -> tuple[dict[str, tuple[Primitive, ...]], tuple[str, ...]]:
    """Every link's visuals as primitives in the link's frame, in URDF order, and the
    visuals left out (a sentence each: mesh not found, or a type Foxglove cannot read)."""
    from vision_rc.cellsetup.urdf import resolve_mesh

    path = Path(urdf)
    root = _parse(path)
    named: dict[str, tuple[float, ...]] = {}
    for material in root.findall("material"):
        color = material.find("color")
        if color is not None:
            named[str(material.get("name"))] = tuple(_floats(
                color.get("rgba"), 4, _GREY, f"{path} material {material.get('name')!r}"))
    out: dict[str, tuple[Primitive, ...]] = {}
    skipped: list[str] = []
    for link in root.findall("link"):
        name = str(link.get("name"))
        prims: list[Primitive] = []
        for k, visual in enumerate(link.findall("visual")):
            where = f"{path} link {name!r} visual #{k + 1}"
            geometry = visual.find("geometry")
            shape = None if geometry is None else next(iter(geometry), None)
            if shape is None:
                raise ConfigError(f"{where}: no <geometry> shape (box, cylinder, sphere or "
                                  "mesh)")
            pose = _origin(visual, where)
            rgba = _rgba(visual.find("material"), named, where)
            if shape.tag == "box":
                size = _positive(_floats(shape.get("size"), 3, (), f"{where} box size"), where)
                prims.append(Primitive(PrimitiveKind.CUBE, pose, size, rgba))
            elif shape.tag == "cylinder":
                r = _floats(shape.get("radius"), 1, (), f"{where} cylinder radius")[0]
                h = _floats(shape.get("length"), 1, (), f"{where} cylinder length")[0]
                size = _positive(np.array([2 * r, 2 * r, h]), where)
                prims.append(Primitive(PrimitiveKind.CYLINDER, pose, size, rgba))
            elif shape.tag == "sphere":
                r = _floats(shape.get("radius"), 1, (), f"{where} sphere radius")[0]
                size = _positive(np.full(3, 2 * r), where)
                prims.append(Primitive(PrimitiveKind.SPHERE, pose, size, rgba))
            elif shape.tag == "mesh":
                uri = str(shape.get("filename", ""))
                scale = _positive(_floats(shape.get("scale"), 3, (1.0, 1.0, 1.0),
                                          f"{where} mesh scale"), where)
                file = resolve_mesh(uri, path)
                media = None if file is None else MESH_MEDIA_TYPES.get(file.suffix.lower())
                if file is None or media is None:
                    skipped.append(f"{where}: mesh {uri!r} " + (
                        "not found" if file is None else
                        f"is {file.suffix!r}; the 3-D panel reads "
                        f"{', '.join(MESH_MEDIA_TYPES)}") + " -- left out of the scene")
                    continue
                # an STL has no materials of its own: paint it the URDF's colour
                prims.append(Primitive(PrimitiveKind.MODEL, pose, scale, rgba,
                                       data=file.read_bytes(), media_type=media,
                                       override_color=media == "model/stl"))
            else:
                raise ConfigError(f"{where}: geometry <{shape.tag}>; expected box, cylinder, "
                                  "sphere or mesh")
        out[name] = tuple(prims)
    return out, tuple(skipped)


def _parse(path: Path) -> ET.Element:
    try:
        return ET.parse(path).getroot()
    except (OSError, ET.ParseError) as exc:
        raise ConfigError(f"{path}: cannot parse URDF: {exc}") from exc


class RobotScene:
    """The robot's TF edges at a joint configuration and its geometry (module doc), for
    the nominal model ``model`` (its URDF, its flange link)."""

    def __init__(self, model: RobotModel) -> None:
        path = model.urdf
        root = _parse(path)
        links = [str(link.get("name")) for link in root.findall("link")]
        joints = [(str(j.get("name")), j.find("parent"), j.find("child"))
                  for j in root.findall("joint")]
        children = {str(c.get("link")) for _, _, c in joints if c is not None}
        roots = [name for name in links if name not in children]
        if len(roots) != 1:
            raise ConfigError(f"{path}: {len(roots)} root links {roots}; a robot has one")
        self.root_link = roots[0]
        self.flange_link = model.flange_link
        self.frame_of: dict[str, str] = {name: self._frame_name(name) for name in links}
        pm = model.model
        self._model = pm
        self._data = pm.createData()
        self._ids: dict[str, int] = {}
        for name in links:
            fid = pm.getFrameId(name, pin.FrameType.BODY)
            if fid >= pm.nframes:
                raise ConfigError(f"{path}: link {name!r} is not a frame of the pinocchio model")
            self._ids[name] = fid
        edges: list[tuple[LinkEdge, str, str]] = []
        if self.frame_of[self.root_link] != "base":
            edges.append((LinkEdge("", "base", self.frame_of[self.root_link]),
                          self.root_link, self.root_link))
        for jname, parent, child in joints:
            if parent is None or child is None:
                raise ConfigError(f"{path}: joint {jname!r} needs <parent link> and "
                                  "<child link>")
            p, c = str(parent.get("link")), str(child.get("link"))
            if p not in self._ids or c not in self._ids:
                raise ConfigError(f"{path}: joint {jname!r} joins {p!r} and {c!r}; both must be "
                                  "links of the URDF")
            edges.append((LinkEdge(jname, self.frame_of[p], self.frame_of[c]), p, c))
        if self.frame_of[self.flange_link] != "flange":
            edges.append((LinkEdge("", self.frame_of[self.flange_link], "flange"),
                          self.flange_link, self.flange_link))
        self.edges: tuple[LinkEdge, ...] = tuple(e for e, _, _ in edges)
        self._pairs = tuple((self._ids[p], self._ids[c]) for _, p, c in edges)
        self.nq = model.nq
        self.visuals, self.skipped = link_visuals(path)

    def _frame_name(self, link: str) -> str:
        if link not in CELL_FRAMES:
            return link
        if (link == "base" and link == self.root_link) or (
                link == "flange" and link == self.flange_link):
            return link
        return f"urdf/{link}"

    def transforms(self, q: ArrayLike) -> tuple[Transform, ...]:
        """Every edge's ``parent_T_child`` at joint positions ``q`` (rad, model order)."""
        qq = np.asarray(q, dtype=np.float64)
        if qq.shape != (self.nq,) or not np.all(np.isfinite(qq)):
            raise ValueError(f"joint positions must be {self.nq} finite numbers, got {qq}")
        pin.framesForwardKinematics(self._model, self._data, qq)
        oMf = self._data.oMf
        out = []
        for edge, (p, c) in zip(self.edges, self._pairs, strict=True):
            T = np.eye(4) if p == c else (oMf[p].actInv(oMf[c])).homogeneous
            out.append(Transform(edge.parent, edge.child, np.array(T, dtype=np.float64)))
        return tuple(out)

    def entities(self) -> tuple[SceneEntity, ...]:
        """One ``"shapes"`` entity per link (``robot/<link>``, in the link's frame)."""
        return tuple(SceneEntity(f"{_ENTITY_PREFIX}{link}", self.frame_of[link],
                                 EntityKind.SHAPES, np.zeros((0, 3)), prims)
                     for link, prims in self.visuals.items())

    def scene(self, stamp_ns: int = 0) -> Scene:
        return Scene(stamp_ns, self.entities())
