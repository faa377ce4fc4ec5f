"""The simulated cell's camera: the renderer, the marker on the flange, camera faults.

:class:`CellCamera` is the camera half of :class:`vision_rc.sim.cell.Cell` (which it is
mixed into; it uses the cell's PyBullet client, body, truth and random streams): the
RGB-D camera and the marker visual are built on the first frame (so a cell that renders
nothing never pays for them), the marker follows the flange (and the thermally grown
link), and the fault injection bumps the camera or hides the marker.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import yaml

from vision_rc.errors import ConfigError

if TYPE_CHECKING:
    from vision_rc.sim.renderer import RGBDFrame

__all__ = ["CellCamera"]


class CellCamera:
    """Rendering for :class:`~vision_rc.sim.cell.Cell` (see the module doc)."""

    @property
    def stamp_ns(self) -> int:
        raise NotImplementedError  # the cell's clock (Cell.stamp_ns)

    # the cell's own state this half uses (set by Cell.__init__ and its run)
    _camera: Any
    _marker: Any
    _body: Any
    _camera_noise: Any
    _camera_rng: Any
    _client: Any
    _fault_rng: Any
    _flange_index: Any
    _thermal: Any
    camera_faults: Any
    config: Any
    faults: Any
    hidden_frames: int
    _bumped: bool
    sample: int
    thermal_shift: Any
    truth_config: Any

    def _ensure_camera(self) -> None:
        if self._camera is not None:
            return
        from vision_rc.sim.marker import MarkerVisual
        from vision_rc.sim.renderer import (
            CameraIntrinsics,
            CameraNoise,
            RGBDCamera,
            aruco_dictionary,
        )

        intrinsics = CameraIntrinsics.from_camera_info(self.config.camera_info)
        try:
            marker = yaml.safe_load(Path(self.config.marker).read_text())
            dictionary, marker_id = str(marker["dictionary"]), int(marker["id"])
            side = float(marker["side_m"])
        except (OSError, yaml.YAMLError, KeyError, TypeError, ValueError) as exc:
            raise ConfigError(f"{self.config.marker}: need dictionary, id and side_m "
                              f"({exc!r})") from exc
        noise = self._camera_noise if self._camera_noise is not None else CameraNoise.xtion()
        self._marker = MarkerVisual(self._client, self._body, self._flange_index,
                                    self.truth_config.flange_T_marker,
                                    aruco_dictionary(dictionary), marker_id, side)
        self._camera = RGBDCamera(self._client, intrinsics, self.truth_config.base_T_camera,
                                  noise, self._camera_rng)
        self._frame_key = (-1, 0)  # (sample, frames rendered at it): each frame's noise seed

    @property
    def camera_intrinsics(self) -> Any:
        """The intrinsics the camera renders with (publish these)."""
        self._ensure_camera()
        return self._camera.intrinsics

    def render(self, cycle: int | None = None, via_index: int | None = None) -> RGBDFrame:
        """Render an RGB-D frame of the current sample (marker synced to the flange)."""
        self._ensure_camera()
        if self._thermal is None:
            self._marker.sync()
        else:  # the marker rides on the grown link
            world_T_marker = self._marker.world_T_link() @ self._marker.link_T_marker
            world_T_marker[:3, 3] += self.thermal_shift()
            self._marker.set_world_pose(world_T_marker)
        faults = self.camera_faults
        if (faults.bump_at_sample is not None and not self._bumped
                and self.sample >= faults.bump_at_sample):
            bumped = np.eye(4) if faults.camera_T_bumped is None else faults.camera_T_bumped
            self._camera.set_pose(self._camera.world_T_camera @ bumped)
            self._bumped = True
            self.faults.append(f"camera bumped at sample {self.sample} (fault injection): "
                               f"moved {np.round(bumped[:3, 3], 6).tolist()} m in its frame")
        if faults.marker_hidden_share > 0 and (
                self._fault_rng.random() < faults.marker_hidden_share):
            # behind the camera, out of its view: this frame shows no marker
            behind = self._camera.world_T_camera.copy()
            behind[:3, 3] -= 5.0 * behind[:3, 2]
            self._marker.set_world_pose(behind)
            self.hidden_frames += 1
        # the frame's noise from (run seed, sample): the same whatever else is rendered
        from vision_rc.sim.camera_noise import frame_rng

        sample, count = self._frame_key
        self._frame_key = (self.sample, count + 1 if sample == self.sample else 0)
        frame: RGBDFrame = self._camera.render(
            stamp_ns=self.stamp_ns, cycle=cycle, via_index=via_index,
            rng=frame_rng(self._camera_rng, *self._frame_key))
        return frame

