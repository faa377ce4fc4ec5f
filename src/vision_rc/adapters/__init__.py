"""Robot adapters: the processes in the robot role of a cell (docs/robot-adapter.md).

- :mod:`~vision_rc.adapters.contract`: the contract v1 as constants (token, heartbeat,
  joint-state rate, the refusal reasons);
- :mod:`~vision_rc.adapters.kinematic`: the reference adapter, a robot that follows its
  setpoints exactly (``vision-rc adapter serve``), the skeleton of a team's driver.

``vision-rc adapter check`` (:mod:`vision_rc.apps.adapter`) runs the conformance check
against any live adapter; our simulator (:mod:`vision_rc.services.sim`) is one.
"""

from vision_rc.adapters.contract import CONTRACT_VERSION, ROBOT_TOKEN, Refusal

__all__ = ["CONTRACT_VERSION", "ROBOT_TOKEN", "Refusal"]
