"""A robot description made fit for the cell: the arm's chain, other joints held fixed.

The cell takes a fixed-base serial arm with 6 or 7 revolute joints
(:class:`~vision_rc.kinematics.RobotModel` refuses anything else, and the simulator
drives exactly the model's joints). A description as it ships often has more: a
gripper's fingers (prismatic, sometimes ``mimic``), continuous joints (pinocchio gives
them two coordinates), ``package://`` mesh URIs that only resolve next to the original
file. :func:`arm_chain` finds the movable joints on the chain from the root link to the
flange; :func:`prepare_urdf` writes a copy in which every other movable joint is a fixed
joint at its zero position, continuous arm joints are revolute with limits of one turn
each way, and mesh paths are absolute -- or says that the original can be used as it is.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from vision_rc.errors import ConfigError

__all__ = ["ArmChain", "PreparedURDF", "arm_chain", "prepare_urdf", "resolve_mesh",
           "visuals_as_collision"]

#: joint types with one coordinate that move
_MOVABLE = frozenset({"revolute", "continuous", "prismatic"})
_ARM_SIZES = (6, 7)


@dataclass(frozen=True)
class ArmChain:
    """The arm of a description: its movable chain joints and what else moves."""

    root_link: str
    flange_link: str
    joints: tuple[str, ...]  #: movable joints from the root to the flange, in chain order
    held_fixed: tuple[str, ...]  #: movable joints elsewhere (fingers, other branches)
    continuous: tuple[str, ...]  #: chain joints typed ``continuous`` (no limits)


@dataclass(frozen=True)
class PreparedURDF:
    """What :func:`prepare_urdf` did: the file to use and why it is not the original."""

    path: Path
    chain: ArmChain
    changes: tuple[str, ...]  #: one line per change; empty when ``path`` is the original

    @property
    def is_copy(self) -> bool:
        return bool(self.changes)


def _parse(urdf: Path) -> tuple[Any, ET.Element]:
    """The parsed file and its root element."""
    try:
        tree = ET.parse(urdf)
    except (OSError, ET.ParseError) as exc:
        raise ConfigError(f"{urdf}: cannot read the URDF: {exc}") from exc
    return tree, tree.getroot()


def arm_chain(urdf: str | Path, flange_link: str) -> ArmChain:
    """The chain from the description's root link to ``flange_link`` (see module doc).

    Refuses a flange that is not a link, a chain with a prismatic joint, and a chain
    that does not have 6 or 7 revolute joints, naming what it found.
    """
    path = Path(urdf)
    _, root = _parse(path)
    links = [str(link.get("name")) for link in root.findall("link")]
    if flange_link not in links:
        raise ConfigError(f"{path}: flange link {flange_link!r} is not a link of this "
                          f"description; links: {links}")
    parent_of: dict[str, tuple[str, str, str]] = {}  # child link -> (joint, type, parent)
    for joint in root.findall("joint"):
        parent_el, child_el = joint.find("parent"), joint.find("child")
        if parent_el is None or child_el is None:
            raise ConfigError(f"{path}: joint {joint.get('name')!r} needs <parent link> and "
                              "<child link>")
        parent_of[str(child_el.get("link"))] = (str(joint.get("name")), str(joint.get("type")),
                                                str(parent_el.get("link")))
    chain: list[tuple[str, str]] = []
    link = flange_link
    seen = {link}
    while link in parent_of:
        name, kind, parent = parent_of[link]
        chain.append((name, kind))
        if parent in seen:
            raise ConfigError(f"{path}: the joints form a loop at link {parent!r}")
        seen.add(parent)
        link = parent
    chain.reverse()
    movable = [(n, k) for n, k in chain if k in _MOVABLE]
    prismatic = [n for n, k in movable if k == "prismatic"]
    if prismatic:
        raise ConfigError(f"{path}: the chain to {flange_link!r} has prismatic joint(s) "
                          f"{prismatic}; the cell takes revolute joints only (is the flange "
                          "link beyond a gripper finger?)")
    if len(movable) not in _ARM_SIZES:
        raise ConfigError(f"{path}: the chain from {link!r} to {flange_link!r} has "
                          f"{len(movable)} revolute joint(s) {[n for n, _ in movable]}; the "
                          "cell takes a serial arm with 6 or 7 (a different flange link?)")
    on_chain = {n for n, _ in movable}
    others = tuple(str(j.get("name")) for j in root.findall("joint")
                   if j.get("type") in _MOVABLE and j.get("name") not in on_chain)
    return ArmChain(root_link=link, flange_link=flange_link,
                    joints=tuple(n for n, _ in movable), held_fixed=others,
                    continuous=tuple(n for n, k in movable if k == "continuous"))


def resolve_mesh(filename: str, urdf: Path) -> Path | None:
    """The file a mesh URI of ``urdf`` names, or None if it cannot be found.

    A relative path is relative to the URDF's folder; ``package://pkg/rest`` is looked
    up as ``pkg/rest`` or ``rest`` in the URDF's folder and each of its parents (the way
    PyBullet does it); ``file://`` and absolute paths are taken as they are.
    """
    if filename.startswith("file://"):
        filename = filename[len("file://"):]
    if filename.startswith("package://"):
        rest = filename[len("package://"):]
        for folder in (urdf.parent, *urdf.parent.parents):
            for candidate in (folder / rest, folder / rest.split("/", 1)[-1]):
                if candidate.is_file():
                    return candidate.resolve()
        return None
    if "://" in filename:
        return None
    p = Path(filename)
    p = p if p.is_absolute() else urdf.parent / p
    return p.resolve() if p.is_file() else None


def prepare_urdf(urdf: str | Path, flange_link: str, out: str | Path) -> PreparedURDF:
    """Write ``out`` if the description needs changes for the cell (module doc).

    Returns the original path (nothing written) when the description has exactly the
    arm's joints, no continuous joint and no mesh URI that needs its folder.
    """
    src = Path(urdf).resolve()
    chain = arm_chain(src, flange_link)
    tree, root = _parse(src)
    changes: list[str] = []
    held = set(chain.held_fixed)
    for joint in root.findall("joint"):
        name = str(joint.get("name"))
        if name in held:
            joint.set("type", "fixed")
            for tag in ("limit", "mimic", "dynamics", "safety_controller", "axis"):
                for element in joint.findall(tag):
                    joint.remove(element)
        elif name in chain.continuous:
            joint.set("type", "revolute")
            limit = joint.find("limit")
            if limit is None:
                limit = ET.SubElement(joint, "limit")
            limit.set("lower", repr(-2 * math.pi))
            limit.set("upper", repr(2 * math.pi))
            for key, default in (("velocity", "3.14"), ("effort", "100")):
                if limit.get(key) is None:
                    limit.set(key, default)
    if held:
        changes.append(f"held fixed at zero (not on the chain to {flange_link!r}): "
                       f"{', '.join(chain.held_fixed)}")
    if chain.continuous:
        changes.append(f"continuous -> revolute with limits of one turn each way: "
                       f"{', '.join(chain.continuous)}")
    missing: list[str] = []
    relocated = False
    for mesh in root.iter("mesh"):
        filename = mesh.get("filename")
        if not filename:
            continue
        found = resolve_mesh(filename, src)
        if found is None:
            missing.append(filename)
        elif str(found) != filename:
            mesh.set("filename", str(found))
            relocated = True
    if not changes:
        return PreparedURDF(src, chain, ())
    if missing:
        changes.append(f"{len(missing)} mesh file(s) not found, left as they were (the "
                       f"simulator shows those links without a shape): {missing[:3]}")
    if relocated:
        changes.append("mesh paths made absolute (the copy lives in another folder)")
    target = Path(out)
    target.parent.mkdir(parents=True, exist_ok=True)
    tree.write(target, encoding="utf-8", xml_declaration=True)
    return PreparedURDF(target.resolve(), chain, tuple(changes))


def visuals_as_collision(urdf: str | Path, out: str | Path) -> Path:
    """Write a copy of ``urdf`` whose collision shapes are its visual shapes.

    What the camera renders is the visual geometry; a ray test against this copy finds
    the links that hide the marker (mesh paths made absolute, collisions replaced).
    """
    src = Path(urdf).resolve()
    tree, root = _parse(src)
    for link in root.findall("link"):
        for collision in link.findall("collision"):
            link.remove(collision)
        for visual in link.findall("visual"):
            collision = ET.SubElement(link, "collision")
            for tag in ("origin", "geometry"):
                element = visual.find(tag)
                if element is not None:
                    collision.append(element)
    for mesh in root.iter("mesh"):
        filename = mesh.get("filename")
        found = resolve_mesh(filename, src) if filename else None
        if found is not None:
            mesh.set("filename", str(found))
    target = Path(out)
    tree.write(target, encoding="utf-8", xml_declaration=True)
    return target
