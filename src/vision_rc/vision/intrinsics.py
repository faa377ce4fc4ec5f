"""Camera intrinsics and their two file conventions.

:class:`CameraIntrinsics` is the pinhole model in OpenCV's pixel convention (pixel
centres at integer coordinates). :func:`load_camera` reads either a ROS ``camera_info``
YAML (``image_width``, ``camera_matrix: {data: [...]}``, ...) or an OpenCV FileStorage
YAML (``%YAML:1.0``, ``camera_matrix: !!opencv-matrix``, ``distortion_coefficients``).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import yaml
from numpy.typing import NDArray

from vision_rc.errors import ConfigError

__all__ = ["CameraIntrinsics", "load_camera"]


@dataclass(frozen=True)
class CameraIntrinsics:
    """Pinhole intrinsics in pixels, OpenCV convention (pixel centres at integers).

    ``distortion`` holds OpenCV's plumb_bob coefficients ``[k1, k2, p1, p2, k3]``; the
    renderer is distortion-free, so a rendered camera has zeros there.
    """

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    distortion: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0)
    name: str = "camera"

    def __post_init__(self) -> None:
        if self.width <= 0 or self.height <= 0:
            raise ConfigError(f"image size must be positive, got {self.width}x{self.height}")
        vals = (self.fx, self.fy, self.cx, self.cy, *self.distortion)
        if not all(np.isfinite(vals)) or self.fx <= 0 or self.fy <= 0:
            raise ConfigError(
                f"intrinsics need finite fx, fy > 0 and finite cx, cy; got fx={self.fx} "
                f"fy={self.fy} cx={self.cx} cy={self.cy} distortion={self.distortion}")

    @property
    def camera_matrix(self) -> NDArray[np.float64]:
        """The 3x3 ``K``."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def dist_coeffs(self) -> NDArray[np.float64]:
        return np.asarray(self.distortion, dtype=float)

    @property
    def fov_deg(self) -> tuple[float, float]:
        """Horizontal and vertical field of view (degrees)."""
        return (float(np.degrees(2 * np.arctan(self.width / (2 * self.fx)))),
                float(np.degrees(2 * np.arctan(self.height / (2 * self.fy)))))

    @classmethod
    def from_fov(cls, width: int = 640, height: int = 480, hfov_deg: float = 58.0,
                 vfov_deg: float = 45.0, name: str = "camera") -> CameraIntrinsics:
        """Centred pinhole camera with the given field of view (ASUS Xtion defaults)."""
        fx = width / (2 * np.tan(np.radians(hfov_deg) / 2))
        fy = height / (2 * np.tan(np.radians(vfov_deg) / 2))
        return cls(width, height, float(fx), float(fy), (width - 1) / 2, (height - 1) / 2,
                   name=name)

    @classmethod
    def from_camera_info(cls, source: str | Path | dict[str, Any]) -> CameraIntrinsics:
        """Load a ROS ``camera_info`` YAML (file path or already-parsed mapping)."""
        where = str(source) if not isinstance(source, dict) else "camera_info mapping"
        if isinstance(source, dict):
            data = source
        else:
            try:
                data = yaml.safe_load(Path(source).read_text())
            except (OSError, yaml.YAMLError) as exc:
                raise ConfigError(f"{where}: cannot read camera_info YAML: {exc}") from exc
        if not isinstance(data, dict):
            raise ConfigError(f"{where}: expected a camera_info mapping, got {type(data)}")
        missing = [f for f in ("image_width", "image_height", "camera_matrix") if f not in data]
        if missing:
            raise ConfigError(f"{where}: camera_info needs image_width, image_height and "
                              f"camera_matrix.data (9 numbers, row-major); missing: "
                              f"{', '.join(missing)}")
        width = _whole_number(data, "image_width", where)
        height = _whole_number(data, "image_height", where)
        k = _numbers(data, "camera_matrix", where, sizes=(9,))
        dist: tuple[float, ...] = ()
        if data.get("distortion_coefficients") is not None:
            dist = tuple(_numbers(data, "distortion_coefficients", where, sizes=None))
            if len(dist) not in _OPENCV_DISTORTION_SIZES:
                raise ConfigError(
                    f"{where}: distortion_coefficients.data has {len(dist)} numbers; OpenCV "
                    "takes 4, 5 (plumb_bob: k1 k2 p1 p2 k3), 8 (rational_polynomial), 12 or 14")
        model = data.get("distortion_model", "plumb_bob")
        if not isinstance(model, str) or model not in {"plumb_bob", "rational_polynomial"}:
            raise ConfigError(f"{where}: distortion_model {model!r} is not supported; "
                              "use plumb_bob or rational_polynomial")
        try:
            cam = cls(width, height, float(k[0]), float(k[4]), float(k[2]), float(k[5]),
                      distortion=dist or (0.0,) * 5, name=str(data.get("camera_name", "camera")))
        except ConfigError as exc:
            raise ConfigError(f"{where}: {exc}") from None
        if not (0.0 <= cam.cx <= width - 1 and 0.0 <= cam.cy <= height - 1):
            raise ConfigError(f"{where}: camera_matrix.data principal point (cx, cy) = "
                              f"({cam.cx:g}, {cam.cy:g}) px lies outside the {width}x{height} "
                              f"image; expected about ({(width - 1) / 2:g}, {(height - 1) / 2:g})")
        if data.get("projection_matrix") is not None and not any(cam.distortion):
            P = _numbers(data, "projection_matrix", where, sizes=(12,))
            K = cam.camera_matrix
            if not np.allclose(P.reshape(3, 4)[:, :3], K, atol=1e-6):
                raise ConfigError(f"{where}: projection_matrix.data {P.tolist()} disagrees "
                                  "with camera_matrix.data for a camera without distortion; "
                                  f"its left 3x3 must equal K: {K.ravel().tolist()}")
        return cam

    def to_camera_info(self) -> dict[str, Any]:
        """The ROS ``camera_info`` YAML mapping of these intrinsics."""
        k = self.camera_matrix
        p = np.hstack([k, np.zeros((3, 1))])
        return {
            "image_width": self.width,
            "image_height": self.height,
            "camera_name": self.name,
            "camera_matrix": {"rows": 3, "cols": 3, "data": [float(x) for x in k.ravel()]},
            "distortion_model": "plumb_bob",
            "distortion_coefficients": {"rows": 1, "cols": len(self.distortion),
                                        "data": [float(x) for x in self.distortion]},
            "rectification_matrix": {"rows": 3, "cols": 3,
                                     "data": [float(x) for x in np.eye(3).ravel()]},
            "projection_matrix": {"rows": 3, "cols": 4, "data": [float(x) for x in p.ravel()]},
        }

    def project(self, camera_points: NDArray[np.float64]) -> NDArray[np.float64]:
        """Pinhole projection (no distortion) of (N, 3) camera-frame points to (N, 2) px."""
        pts = np.asarray(camera_points, dtype=float).reshape(-1, 3)
        return np.column_stack([self.fx * pts[:, 0] / pts[:, 2] + self.cx,
                                self.fy * pts[:, 1] / pts[:, 2] + self.cy])


_OPENCV_DISTORTION_SIZES = (4, 5, 8, 12, 14)


def _whole_number(data: dict[str, Any], field: str, where: str) -> int:
    value = data.get(field)
    if isinstance(value, bool) or not isinstance(value, int) or value <= 0:
        raise ConfigError(f"{where}: {field} must be a whole number of pixels, got {value!r}")
    return value


def _numbers(data: dict[str, Any], field: str, where: str,
             sizes: tuple[int, ...] | None) -> NDArray[np.float64]:
    """A ROS matrix block ``{rows, cols, data: [...]}`` (or a bare list) as finite floats."""
    block = data.get(field)
    values = block.get("data") if isinstance(block, dict) else block
    try:
        arr = np.asarray(values, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise ConfigError(f"{where}: {field}.data must be a list of numbers, got {values!r}"
                          ) from None
    if sizes is not None and arr.size not in sizes:
        raise ConfigError(f"{where}: {field}.data must have {' or '.join(map(str, sizes))} "
                          f"numbers, got {arr.size}")
    if not np.isfinite(arr).all():
        raise ConfigError(f"{where}: {field}.data contains NaN or inf")
    return arr


def _read_opencv_yaml(path: Path, image_size: tuple[int, int] | None) -> CameraIntrinsics:
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    try:
        if not fs.isOpened():
            raise ConfigError(f"{path}: OpenCV FileStorage cannot open it")
        k = fs.getNode("camera_matrix").mat()
        dist = fs.getNode("distortion_coefficients").mat()
        if k is None or np.asarray(k).shape != (3, 3):
            raise ConfigError(f"{path}: needs camera_matrix as a 3x3 !!opencv-matrix, got "
                              f"{None if k is None else np.asarray(k).shape}")
        width_node, height_node = fs.getNode("image_width"), fs.getNode("image_height")
        if not width_node.empty() and not height_node.empty():
            width, height = int(width_node.real()), int(height_node.real())
        elif image_size is not None:
            width, height = image_size
        else:
            raise ConfigError(f"{path}: no image_width and image_height: the size of the "
                              "images the camera was calibrated at cannot be told from "
                              "camera_matrix; add both to the file (in pixels)")
    finally:
        fs.release()
    coeffs = tuple(float(x) for x in np.asarray(dist).ravel()) if dist is not None else ()
    return CameraIntrinsics(width, height, float(k[0, 0]), float(k[1, 1]), float(k[0, 2]),
                            float(k[1, 2]), distortion=coeffs or (0.0,) * 5, name=path.stem)


def load_camera(path: str | Path, image_size: tuple[int, int] | None = None) -> CameraIntrinsics:
    """Intrinsics from a ROS ``camera_info`` YAML or an OpenCV FileStorage YAML.

    The convention is told by the file: OpenCV's starts with ``%YAML`` or holds
    ``!!opencv-matrix`` nodes; anything else is read as ``camera_info``. A FileStorage
    file without ``image_width`` and ``image_height`` is refused (ConfigError) unless
    ``image_size`` (width, height) says which images it is for; the size is never
    guessed from the principal point.
    """
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ConfigError(f"camera file {path}: cannot read it ({exc})") from exc
    if text.lstrip().startswith("%YAML") or "!!opencv-matrix" in text:
        return _read_opencv_yaml(path, image_size)
    return CameraIntrinsics.from_camera_info(path)
