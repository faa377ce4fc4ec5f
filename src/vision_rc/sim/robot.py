"""The true robot: the nominal URDF with joint placement errors and a payload.

:func:`write_true_urdf` reads the nominal URDF, moves every revolute joint origin by
``position_m`` in a random direction and turns it by ``rotation_rad`` about a random axis
(a seeded draw), adds the payload as a fixed link on the flange, makes mesh paths
absolute (the file is written elsewhere) and writes the result. Only the simulator loads
it; kinematics and the rc keep the nominal file.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from vision_rc.errors import ConfigError
from vision_rc.sim.truth import JointPlacementConfig, PayloadConfig

__all__ = ["JointPlacementError", "TrueRobot", "write_true_urdf"]

PAYLOAD_LINK = "vrc_payload"


@dataclass(frozen=True)
class JointPlacementError:
    """How one joint origin of the true robot differs from the nominal one
    (``true_origin = nominal_origin @ [R(rotvec_rad), offset_m]``)."""

    joint: str
    offset_m: NDArray[np.float64]
    rotvec_rad: NDArray[np.float64]


@dataclass(frozen=True)
class TrueRobot:
    urdf: Path
    placement_errors: tuple[JointPlacementError, ...]
    payload_link: str | None


def _floats(text: str | None, n: int, where: str) -> NDArray[np.float64]:
    if text is None:
        return np.zeros(n)
    values = np.array([float(x) for x in text.split()])
    if values.shape != (n,):
        raise ConfigError(f"{where}: expected {n} numbers, got {text!r}")
    return values


def _fmt(values: NDArray[np.float64]) -> str:
    return " ".join(repr(float(x)) for x in values)


def _unit(rng: np.random.Generator) -> NDArray[np.float64]:
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)


def _absolute_mesh(filename: str, urdf: Path) -> str:
    """A mesh path that still resolves from another folder.

    Relative paths are relative to the URDF; ``package://pkg/rest`` is looked up the way
    PyBullet does it, relative to the URDF's folder and its parents.
    """
    if filename.startswith("package://"):
        rest = filename[len("package://"):]
        for folder in (urdf.parent, *urdf.parent.parents):
            for candidate in (folder / rest, folder / rest.split("/", 1)[-1]):
                if candidate.is_file():
                    return str(candidate.resolve())
        return filename
    if "://" in filename or Path(filename).is_absolute():
        return filename
    return str((urdf.parent / filename).resolve())


def write_true_urdf(nominal: Path, out: Path, flange_link: str,
                    placement: JointPlacementConfig, payload: PayloadConfig | None) -> TrueRobot:
    """Write the true robot's URDF to ``out`` (see the module doc)."""
    try:
        tree = ET.parse(nominal)
    except (OSError, ET.ParseError) as exc:
        raise ConfigError(f"{nominal}: cannot parse URDF: {exc}") from exc
    root = tree.getroot()
    rng = np.random.default_rng(placement.seed)
    errors: list[JointPlacementError] = []
    for joint in root.iter("joint"):
        if joint.get("type") not in {"revolute", "continuous"}:
            continue
        name = joint.get("name", "?")
        origin = joint.find("origin")
        if origin is None:
            origin = ET.SubElement(joint, "origin")
        xyz = _floats(origin.get("xyz"), 3, f"{nominal} joint {name} origin xyz")
        rpy = _floats(origin.get("rpy"), 3, f"{nominal} joint {name} origin rpy")
        offset = placement.position_m * _unit(rng)
        rotvec = placement.rotation_rad * _unit(rng)
        R = Rotation.from_euler("xyz", rpy)  # URDF rpy: fixed axes x, y, z
        new_xyz = xyz + R.apply(offset)
        new_rpy = (R * Rotation.from_rotvec(rotvec)).as_euler("xyz")
        origin.set("xyz", _fmt(new_xyz))
        origin.set("rpy", _fmt(new_rpy))
        errors.append(JointPlacementError(name, offset, rotvec))
    links = {link.get("name") for link in root.iter("link")}
    if flange_link not in links:
        raise ConfigError(f"{nominal}: flange link {flange_link!r} not found; links: "
                          f"{sorted(str(x) for x in links)}")
    payload_link = None
    if payload is not None and payload.mass_kg > 0:
        payload_link = PAYLOAD_LINK
        link = ET.SubElement(root, "link", name=PAYLOAD_LINK)
        inertial = ET.SubElement(link, "inertial")
        ET.SubElement(inertial, "origin", xyz=_fmt(np.asarray(payload.com_m)), rpy="0 0 0")
        ET.SubElement(inertial, "mass", value=repr(float(payload.mass_kg)))
        ixx, iyy, izz = (repr(float(x)) for x in payload.inertia_kg_m2)
        ET.SubElement(inertial, "inertia", ixx=ixx, ixy="0", ixz="0", iyy=iyy, iyz="0",
                      izz=izz)
        joint = ET.SubElement(root, "joint", name=f"{PAYLOAD_LINK}_joint", type="fixed")
        ET.SubElement(joint, "parent", link=flange_link)
        ET.SubElement(joint, "child", link=PAYLOAD_LINK)
        ET.SubElement(joint, "origin", xyz="0 0 0", rpy="0 0 0")
    for mesh in root.iter("mesh"):
        filename = mesh.get("filename")
        if filename:
            mesh.set("filename", _absolute_mesh(filename, nominal))
    tree.write(out, encoding="utf-8", xml_declaration=True)
    return TrueRobot(out, tuple(errors), payload_link)
