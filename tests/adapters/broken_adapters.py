"""Deliberately broken robot adapters, for the conformance check's tests (never a driver).

Each is the reference adapter (:mod:`vision_rc.adapters.kinematic`) with one fault:

- ``degrees``: joint states in degrees instead of radians;
- ``stale-stamps``: every joint state (and status) carries the same stamp;
- ``ignores-hold``: on an underrun the robot keeps moving at its last velocity;
- ``trusts-anyone``: given the run secret, it still executes any well-formed chunk.

Run one as a process: ``python tests/adapters/broken_adapters.py FAULT [adapter args]``.
"""

from __future__ import annotations

import sys

import numpy as np

from vision_rc.adapters import kinematic
from vision_rc.adapters.kinematic import FloatArray, KinematicRobot


class DegreesRobot(KinematicRobot):
    def measured(self) -> tuple[FloatArray, FloatArray]:
        q, v = super().measured()
        return np.degrees(q), np.degrees(v)


class StaleStampsRobot(KinematicRobot):
    def stamp_ns(self) -> int:
        return 1_000_000_000


class IgnoresHoldRobot(KinematicRobot):
    def hold(self) -> None:
        self.q = self.q + self.v * (self.Ts_ns * 1e-9)


class TrustsAnyoneRobot(KinematicRobot):
    @property  # type: ignore[override]
    def verifier(self) -> None:
        return None

    @verifier.setter
    def verifier(self, _value: object) -> None:
        pass  # the secret it is given is thrown away


FAULTS: dict[str, type[KinematicRobot]] = {
    "degrees": DegreesRobot,
    "stale-stamps": StaleStampsRobot,
    "ignores-hold": IgnoresHoldRobot,
    "trusts-anyone": TrustsAnyoneRobot,
}

if __name__ == "__main__":
    raise SystemExit(kinematic.main(sys.argv[2:], robot_type=FAULTS[sys.argv[1]]))
