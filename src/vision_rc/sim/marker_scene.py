"""A test scene: one free-floating marker before the camera (:class:`FloatingMarkerScene`)."""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np
import pybullet as pb
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from vision_rc.sim.camera_noise import CameraNoise
from vision_rc.sim.marker import MarkerVisual
from vision_rc.sim.renderer import RGBDCamera
from vision_rc.vision.frames import RGBDFrame
from vision_rc.vision.intrinsics import CameraIntrinsics
from vision_rc.vision.markers import aruco_dictionary

__all__ = ["FloatingMarkerScene"]


class FloatingMarkerScene:
    """A camera at the world origin, one free-floating marker and a grey backdrop.

    The accuracy sweeps and the tracker's tests use it: the marker is placed directly at
    ``camera_T_marker`` (the world frame is the camera's optical frame), rendered with
    the same :class:`RGBDCamera` code the cell uses. Owns its DIRECT client; use it as a
    context manager or call ``close()``.
    """

    def __init__(self, intrinsics: CameraIntrinsics, noise: CameraNoise | None = None,
                 rng: np.random.Generator | None = None, *,
                 dictionary: cv2.aruco.Dictionary | None = None, marker_id: int = 42,
                 side_m: float = 0.12, backdrop_m: float = 2.5,
                 backdrop_grey: float = 0.45) -> None:
        self.client_id = pb.connect(pb.DIRECT)
        try:
            dictionary = dictionary if dictionary is not None else aruco_dictionary(
                "DICT_6X6_250")
            self.camera = RGBDCamera(self.client_id, intrinsics, np.eye(4), noise, rng)
            self.marker = MarkerVisual(self.client_id, None, -1, np.eye(4), dictionary,
                                       marker_id, side_m)
            half = 4.0 * backdrop_m
            verts = [[-half, half, 0.0], [half, half, 0.0], [half, -half, 0.0],
                     [-half, -half, 0.0]]
            grey = [backdrop_grey, backdrop_grey, backdrop_grey, 1.0]
            vs = pb.createVisualShape(pb.GEOM_MESH, vertices=verts, indices=[0, 3, 2, 0, 2, 1],
                                      normals=[[0, 0, 1]] * 4, rgbaColor=grey,
                                      physicsClientId=self.client_id)
            # backdrop facing the camera (its +z towards -z of the optical frame)
            self.backdrop = pb.createMultiBody(0.0, -1, vs, basePosition=[0, 0, backdrop_m],
                                               baseOrientation=[1, 0, 0, 0],
                                               physicsClientId=self.client_id)
        except Exception:
            pb.disconnect(self.client_id)
            raise

    @staticmethod
    def random_pose(rng: np.random.Generator, distance_m: float, tilt_deg: float,
                    lateral_fraction: float = 0.6) -> NDArray[np.float64]:
        """A marker facing the camera, ``tilt_deg`` away from fronto-parallel about a
        random in-plane axis, random in-plane rotation, centre at depth ``distance_m``
        within ``lateral_fraction`` of the field of view of an Xtion-class camera."""
        axis = rng.normal(size=2)
        axis = np.r_[axis / np.linalg.norm(axis), 0.0]
        rot = (Rotation.from_rotvec(axis * np.radians(tilt_deg))
               * Rotation.from_euler("x", 180.0, degrees=True)
               * Rotation.from_euler("z", rng.uniform(0.0, 360.0), degrees=True))
        T = np.eye(4)
        T[:3, :3] = rot.as_matrix()
        half_w, half_h = 0.5 * lateral_fraction * 0.56, 0.5 * lateral_fraction * 0.42
        T[:3, 3] = [rng.uniform(-half_w, half_w) * distance_m,
                    rng.uniform(-half_h, half_h) * distance_m, distance_m]
        return T

    def render(self, camera_T_marker: NDArray[np.float64], **tags: Any) -> RGBDFrame:
        self.marker.set_world_pose(camera_T_marker)
        return self.camera.render(**tags)

    def close(self) -> None:
        self.camera.close()
        if pb.isConnected(self.client_id):
            pb.disconnect(self.client_id)

    def __enter__(self) -> FloatingMarkerScene:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
