"""Setting up a cell of your own robot (``vision-rc cell init``).

:mod:`~vision_rc.cellsetup.urdf` makes a robot description fit for the cell (the arm's
chain, other joints held fixed), :mod:`~vision_rc.cellsetup.placement` places the task,
the marker and the camera, :mod:`~vision_rc.cellsetup.init` writes the cell folder.
"""

from vision_rc.cellsetup.init import CellInit, init_cell
from vision_rc.cellsetup.placement import Placement, PlacementOptions, ViaCheck, place_cell
from vision_rc.cellsetup.urdf import ArmChain, PreparedURDF, arm_chain, prepare_urdf

__all__ = ["ArmChain", "CellInit", "Placement", "PlacementOptions", "PreparedURDF",
           "ViaCheck", "arm_chain", "init_cell", "place_cell", "prepare_urdf"]
