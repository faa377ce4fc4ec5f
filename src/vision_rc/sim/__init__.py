"""The simulated robot cell (PyBullet, DIRECT): true robot, drives, camera.

:class:`Cell` is the one class services and runners use. The camera's pieces are imported
only when a frame is rendered: :mod:`vision_rc.sim.renderer` (the RGB-D renderer),
:mod:`vision_rc.sim.camera_noise`, :mod:`vision_rc.sim.marker` (the marker's body) and
:mod:`vision_rc.sim.marker_scene` (one floating marker before a camera, for the tracker's
tests and sweeps).
"""

from vision_rc.sim.cell import Cell, CellTrace, CellTruth, SetpointError
from vision_rc.sim.drive import DriveGains, JointDrives, drive_gains
from vision_rc.sim.robot import TrueRobot, write_true_urdf

__all__ = [
    "Cell",
    "CellTrace",
    "CellTruth",
    "DriveGains",
    "JointDrives",
    "SetpointError",
    "TrueRobot",
    "drive_gains",
    "write_true_urdf",
]
