"""The ArUco marker the cell's camera watches, as a PyBullet body.

:class:`MarkerVisual` is a visual-only textured square (no collision, no mass) that
follows a link *frame* (the URDF joint frame, not the link's centre of mass) at a fixed
``link_T_marker``. Its texture comes from ``cv2.aruco.generateImageMarker`` and is mapped
so that the marker frame is OpenCV's: origin at the centre, x right, y up in the marker
image, z out of the printed face.
The quad carries :data:`MARKER_USER_DATA_KEY` user data, so a
:class:`~vision_rc.sim.renderer.RGBDCamera` in the same client finds where its fine detail is.
"""

from __future__ import annotations

import base64
import json
import os
import tempfile
from pathlib import Path

import cv2
import numpy as np
import pybullet as pb
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from vision_rc.errors import ConfigError
from vision_rc.transforms import as_transform, invert, transform_from_pos_quat

__all__ = ["MARKER_USER_DATA_KEY", "MarkerVisual", "marker_texture", "textured_quad"]


#: PyBullet user-data key a :class:`MarkerVisual` puts on its body: JSON with the half
#: side (m) of the drawn quad, quiet zone included, of the black square inside it, and
#: the quad's texture (PNG, base64). The
#: camera supersamples around such bodies, rendering copies made from this.
MARKER_USER_DATA_KEY = "vision_rc.marker_quad"


def textured_quad(client_id: int, half_m: float, texture: NDArray[np.uint8]) -> int:
    """A visual-only square of side ``2 half_m`` in its z = 0 plane (normal +z) showing
    ``texture`` (RGB, row 0 at +y); returns the body id."""
    # PyBullet's texture v runs up from the image's last row (OpenGL convention): v = 1 is
    # the texture's top row. With v = 0 at the top the marker renders mirrored (the
    # detector then finds it only in a flipped image); tests/vision/test_vision_camera.py
    # checks id and corner order.
    vertices = [[-half_m, half_m, 0.0], [half_m, half_m, 0.0], [half_m, -half_m, 0.0],
                [-half_m, -half_m, 0.0]]
    uvs = [[0.0, 1.0], [1.0, 1.0], [1.0, 0.0], [0.0, 0.0]]
    indices = [0, 3, 2, 0, 2, 1]  # counter-clockwise seen from +z
    normals = [[0.0, 0.0, 1.0]] * 4
    visual_id = pb.createVisualShape(
        pb.GEOM_MESH, vertices=vertices, indices=indices, uvs=uvs, normals=normals,
        rgbaColor=[1, 1, 1, 1], specularColor=[0, 0, 0], physicsClientId=client_id)
    if visual_id < 0:
        raise ConfigError("PyBullet refused the marker's visual shape")
    body = pb.createMultiBody(baseMass=0.0, baseCollisionShapeIndex=-1,
                              baseVisualShapeIndex=visual_id, physicsClientId=client_id)
    fd, png = tempfile.mkstemp(suffix=".png", prefix="aruco_")
    os.close(fd)
    try:
        cv2.imwrite(png, cv2.cvtColor(texture, cv2.COLOR_RGB2BGR))
        texture_id = pb.loadTexture(png, physicsClientId=client_id)
    finally:
        Path(png).unlink(missing_ok=True)
    pb.changeVisualShape(body, -1, textureUniqueId=texture_id, rgbaColor=[1, 1, 1, 1],
                         physicsClientId=client_id)
    return int(body)



def marker_texture(dictionary: cv2.aruco.Dictionary, marker_id: int, cell_px: int = 16,
                   border_cells: int = 1) -> NDArray[np.uint8]:
    """RGB texture of one marker with a white quiet zone of ``border_cells`` cells.

    The black square (the part the detector's corners bound) spans
    ``cells = markerSize + 2`` cells; the image is ``(cells + 2 * border_cells) * cell_px``
    pixels square, upright (row 0 = the marker's top, +y in the marker frame).
    """
    cells = dictionary.markerSize + 2
    if not 0 <= marker_id < len(dictionary.bytesList):
        raise ConfigError(f"marker id {marker_id} is not in the dictionary "
                          f"(0..{len(dictionary.bytesList) - 1})")
    img = cv2.aruco.generateImageMarker(dictionary, marker_id, cells * cell_px, borderBits=1)
    pad = border_cells * cell_px
    img = cv2.copyMakeBorder(img, pad, pad, pad, pad, cv2.BORDER_CONSTANT, value=255)
    return np.ascontiguousarray(cv2.cvtColor(img, cv2.COLOR_GRAY2RGB))


class MarkerVisual:
    """A textured ArUco square, visual only, attached to a link frame of a body.

    ``side_m`` is the side of the black square (what the tracker's marker length means);
    the quad drawn is larger by the white quiet zone. ``link_index = -1`` is the base.
    ``sync()`` moves it to ``world_T_link @ link_T_marker`` using the link's URDF frame
    (``worldLinkFramePosition``), not its centre of mass; call it after every step or
    before every render. With ``body_id=None`` it floats free: place it with
    ``set_world_pose``.
    """

    def __init__(self, client_id: int, body_id: int | None, link_index: int,
                 link_T_marker: NDArray[np.float64], dictionary: cv2.aruco.Dictionary,
                 marker_id: int, side_m: float, *, border_cells: int = 1,
                 cell_px: int = 16) -> None:
        if not side_m > 0:
            raise ConfigError(f"marker side_m must be > 0, got {side_m}")
        self.client_id = client_id
        self.body_id = body_id
        self.link_index = link_index
        self.link_T_marker = as_transform(link_T_marker, "link_T_marker")
        self.marker_id = marker_id
        self.side_m = side_m
        texture = marker_texture(dictionary, marker_id, cell_px, border_cells)
        cells = dictionary.markerSize + 2
        half = 0.5 * side_m * (cells + 2 * border_cells) / cells
        self.marker_body = textured_quad(client_id, half, texture)
        # tells the cameras in this client where fine detail is (RGBDCamera.detail_windows)
        _, png = cv2.imencode(".png", cv2.cvtColor(texture, cv2.COLOR_RGB2BGR))
        spec = {"half_m": half, "outline_half_m": 0.5 * side_m,
                "texture_png": base64.b64encode(png.tobytes()).decode()}
        pb.addUserData(self.marker_body, MARKER_USER_DATA_KEY, json.dumps(spec),
                       physicsClientId=client_id)
        self.world_T_marker = np.eye(4)
        if body_id is not None:
            self.sync()

    def world_T_link(self) -> NDArray[np.float64]:
        """The pose of the attachment link's URDF frame (not its centre of mass)."""
        if self.body_id is None:
            raise ConfigError("a free-floating MarkerVisual has no link; use set_world_pose")
        cid = self.client_id
        if self.link_index == -1:
            pos, orn = pb.getBasePositionAndOrientation(self.body_id, physicsClientId=cid)
            info = pb.getDynamicsInfo(self.body_id, -1, physicsClientId=cid)
            world_T_inertial = transform_from_pos_quat(pos, orn)
            link_T_inertial = transform_from_pos_quat(info[3], info[4])
            return world_T_inertial @ invert(link_T_inertial)
        state = pb.getLinkState(self.body_id, self.link_index, computeForwardKinematics=True,
                                physicsClientId=cid)
        return transform_from_pos_quat(state[4], state[5])

    def set_world_pose(self, world_T_marker: NDArray[np.float64]) -> None:
        """Place the marker directly (free-floating use, e.g. accuracy sweeps)."""
        self.world_T_marker = as_transform(world_T_marker, "world_T_marker")
        pos = self.world_T_marker[:3, 3]
        quat = Rotation.from_matrix(self.world_T_marker[:3, :3]).as_quat()
        pb.resetBasePositionAndOrientation(self.marker_body, pos.tolist(), quat.tolist(),
                                           physicsClientId=self.client_id)

    def sync(self) -> NDArray[np.float64]:
        """Move the marker to its link and return the new ``world_T_marker``."""
        self.set_world_pose(self.world_T_link() @ self.link_T_marker)
        return self.world_T_marker
