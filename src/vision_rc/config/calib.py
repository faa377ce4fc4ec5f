"""Calibration files in ``calib/``: one rigid transform per YAML file, and URDF paths.

Transform YAML layout (one rigid transform ``parent_T_child`` per file)::

    parent: base
    child: camera
    translation_m: [x, y, z]
    quaternion_xyzw: [x, y, z, w]

Every error is a :class:`~vision_rc.errors.ConfigError` naming the file, the field and
what would be right; a translation beyond a robot cell's size is refused as a slip of
units.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from numpy.typing import NDArray

from vision_rc.config.validate import check_fields, finite_vector, read_yaml
from vision_rc.errors import ConfigError
from vision_rc.transforms import pos_quat_from_transform, transform_from_pos_quat

__all__ = [
    "load_transform",
    "resolve_urdf",
    "save_transform",
    "transform_from_mapping",
    "transform_to_mapping",
]

_QUAT_NORM_TOL = 1e-6
_TRANSFORM_FIELDS = ("parent", "child", "translation_m", "quaternion_xyzw")
#: a calibrated transform in a robot cell spans at most this (m); beyond, it is mm
_MAX_TRANSLATION_M = 10.0


def transform_from_mapping(data: Any, where: str, parent: str | None = None,
                           child: str | None = None) -> NDArray[np.float64]:
    """``parent_T_child`` from a parsed transform mapping (layout in the module doc).

    ``parent``/``child``, when given, must match the mapping's frame names.
    """
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: expected a mapping with parent, child, translation_m "
                          f"and quaternion_xyzw, got {type(data).__name__}")
    check_fields(data, _TRANSFORM_FIELDS, where, "a transform has parent, child, "
                 "translation_m [x, y, z] (m) and quaternion_xyzw [x, y, z, w]")
    for key in ("parent", "child", "translation_m", "quaternion_xyzw"):
        if key not in data:
            raise ConfigError(f"{where}: missing field {key!r} (a transform needs parent, "
                              "child, translation_m [x, y, z] and quaternion_xyzw [x, y, z, w])")
    for key, want in (("parent", parent), ("child", child)):
        if want is not None and str(data[key]) != want:
            raise ConfigError(f"{where}: field {key!r} is {data[key]!r}, expected {want!r}")
    t = finite_vector(data["translation_m"], 3, where, "translation_m")
    q = finite_vector(data["quaternion_xyzw"], 4, where, "quaternion_xyzw")
    if float(np.linalg.norm(t)) > _MAX_TRANSLATION_M:
        raise ConfigError(
            f"{where}: translation_m {[float(x) for x in t]} is "
            f"{np.linalg.norm(t):.1f} m long, more than a cell spans "
            f"({_MAX_TRANSLATION_M:g} m); translation_m is in metres -- if these are "
            f"millimetres write {[round(float(x) / 1000.0, 6) for x in t]}")
    norm = float(np.linalg.norm(q))
    if abs(norm - 1.0) > _QUAT_NORM_TOL:
        raise ConfigError(f"{where}: quaternion_xyzw must have unit norm (within "
                          f"{_QUAT_NORM_TOL}), got norm {norm:.9f}; normalise it")
    return transform_from_pos_quat(t, q / norm)


def transform_to_mapping(T: NDArray[np.float64], parent: str, child: str) -> dict[str, Any]:
    """The mapping :func:`transform_from_mapping` reads (full float precision)."""
    t, q = pos_quat_from_transform(T)
    if q[3] < 0:  # one canonical sign, so files diff cleanly
        q = -q
    return {"parent": parent, "child": child,
            "translation_m": [float(x) for x in t],
            "quaternion_xyzw": [float(x) for x in q]}


def load_transform(path: str | Path, parent: str | None = None,
                   child: str | None = None) -> NDArray[np.float64]:
    """Read ``parent_T_child`` from a transform YAML file."""
    p = Path(path)
    return transform_from_mapping(read_yaml(p), str(p), parent, child)


def save_transform(path: str | Path, T: NDArray[np.float64], parent: str, child: str,
                   comment: str = "") -> None:
    """Write a transform YAML file (with an optional ``#`` comment header)."""
    text = "".join(f"# {line}\n" for line in comment.splitlines())
    text += yaml.safe_dump(transform_to_mapping(T, parent, child), sort_keys=False)
    Path(path).write_text(text)


# ------------------------------------------------------------------ the cell file


def resolve_urdf(spec: str, base_dir: Path, where: str = "robot.urdf") -> Path:
    """Resolve a URDF name from the cell file.

    ``vision_rc:urdf/arm6.urdf`` is a file shipped in ``vision_rc/data``;
    ``pybullet_data:kuka_iiwa/model.urdf`` one of PyBullet's bundled models; anything
    else a path, relative to the cell file's folder.
    """
    if spec.startswith("vision_rc:"):
        path = Path(str(resources.files("vision_rc") / "data" / spec.split(":", 1)[1]))
    elif spec.startswith("pybullet_data:"):
        import pybullet_data

        path = Path(pybullet_data.getDataPath()) / spec.split(":", 1)[1]
    else:
        path = Path(spec)
        if not path.is_absolute():
            path = base_dir / path
    if not path.is_file():
        raise ConfigError(f"{where}: URDF {spec!r} resolves to {path}, which does not exist "
                          "(use vision_rc:urdf/<file>, pybullet_data:<path> or a path "
                          "relative to the cell file)")
    return path


