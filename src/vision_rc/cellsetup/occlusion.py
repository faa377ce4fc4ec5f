"""Line of sight from the camera to the marker through the robot's own visual shapes.

The shapes are what the camera renders; PyBullet's ray test on them (a DIRECT client of
its own, the URDF's visuals loaded as collision shapes) says which link, if any, hides
the marker at a joint configuration.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from vision_rc.errors import ConfigError
from vision_rc.kinematics import RobotModel

__all__ = ["Occluder"]

FloatArray = NDArray[np.float64]


class Occluder:
    """The robot's visual shapes in a PyBullet DIRECT client, for line-of-sight rays."""

    def __init__(self, robot: RobotModel) -> None:
        import tempfile

        import pybullet as pb

        from vision_rc.cellsetup.urdf import visuals_as_collision

        self._pb = pb
        self._tmp = tempfile.TemporaryDirectory(prefix="vrc_view_")
        self._client = pb.connect(pb.DIRECT)
        try:
            seen = visuals_as_collision(robot.urdf, Path(self._tmp.name) / "visuals.urdf")
            body = pb.loadURDF(str(seen), useFixedBase=True, physicsClientId=self._client)
            if body < 0:
                raise ConfigError(f"PyBullet could not load {robot.urdf}")
        except BaseException:
            self.close()
            raise
        self._body = body
        index: dict[str, int] = {}
        self._names: dict[int, str] = {-1: "base"}
        for j in range(pb.getNumJoints(body, physicsClientId=self._client)):
            info = pb.getJointInfo(body, j, physicsClientId=self._client)
            index[info[1].decode()] = j
            self._names[j] = info[12].decode()
        self._joints = [index[n] for n in robot.joint_names]

    def close(self) -> None:
        if self._client >= 0:
            self._pb.disconnect(physicsClientId=self._client)
            self._client = -1
        self._tmp.cleanup()

    def blocked(self, q_path: FloatArray, base_T_marker: FloatArray,
                base_T_camera: FloatArray, points: FloatArray) -> list[str | None]:
        """Per row of ``q_path``: the first link hit on a ray from the camera to one of
        ``points`` (marker frame, homogeneous), None if every ray is clear."""
        pb, client, body = self._pb, self._client, self._body
        origin = base_T_camera[:3, 3]
        out: list[str | None] = []
        for i, q in enumerate(q_path):
            for j, qj in zip(self._joints, q, strict=True):
                pb.resetJointState(body, j, float(qj), physicsClientId=client)
            targets = (base_T_marker[i] @ points.T).T[:, :3]
            # stop each ray 2 mm short of the marker so its own plane does not count
            ends = [origin + (p - origin) * (1 - 0.002 / np.linalg.norm(p - origin))
                    for p in targets]
            hits = pb.rayTestBatch([origin.tolist()] * len(ends), [e.tolist() for e in ends],
                                   physicsClientId=client)
            hit = next((h for h in hits if h[0] == body), None)
            out.append(None if hit is None else self._names.get(hit[1], str(hit[1])))
        return out
