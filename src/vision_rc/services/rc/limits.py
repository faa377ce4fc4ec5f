"""Joint position, velocity and acceleration limits on a stream of setpoints."""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from vision_rc.errors import ConfigError

if TYPE_CHECKING:
    from vision_rc.kinematics import RobotModel

__all__ = ["SetpointLimits"]

FloatArray = NDArray[np.float64]


class SetpointLimits:
    """Joint position, velocity and acceleration limits on a stream of setpoints."""

    def __init__(self, robot: RobotModel, Ts: float, acceleration: Sequence[float] | None,
                 q_home: FloatArray | None = None) -> None:
        lim = robot.limits
        self.names = robot.joint_names
        self.lower, self.upper, self.velocity = lim.lower, lim.upper, lim.velocity
        if acceleration is None:
            import pinocchio as pin

            q = np.zeros(robot.nq) if q_home is None else np.asarray(q_home, dtype=float)
            M = pin.crba(robot.model, robot.model.createData(), q)
            self.acceleration = lim.effort / np.diag(M)
            self.source = "URDF effort / own inertia (pinocchio CRBA)"
        else:
            acc = np.asarray(acceleration, dtype=float)
            if acc.size == 1:
                acc = np.full(robot.nq, float(acc.reshape(-1)[0]))
            if acc.shape != (robot.nq,):
                raise ConfigError(f"joint_acceleration_limit has {acc.size} values; the robot "
                                  f"has {robot.nq} joints (give one or {robot.nq})")
            self.acceleration = acc
            self.source = "launch file"
        self.Ts = Ts

    def violation(self, q: FloatArray, before: FloatArray, first_sample: int) -> str | None:
        """What the chunk ``q`` breaks (after the setpoints ``before``), or None."""
        tol = 1.0 + 1e-9
        lo, hi = self.lower, self.upper
        bad = (q < lo) | (q > hi)
        if bad.any():
            i, j = (int(x) for x in np.argwhere(bad)[0])
            return (f"joint {self.names[j]!r} at sample {first_sample + i} is {q[i, j]:.6g} rad,"
                    f" beyond its position range [{lo[j]:.6g}, {hi[j]:.6g}] rad")
        full = np.vstack([before, q])
        k = len(before)
        v = np.diff(full, axis=0) / self.Ts
        bad = np.abs(v[k - 1:]) > self.velocity * tol
        if bad.any():
            i, j = (int(x) for x in np.argwhere(bad)[0])
            return (f"joint {self.names[j]!r} at sample {first_sample + i} would move at "
                    f"{v[k - 1 + i, j]:.6g} rad/s, beyond its velocity limit "
                    f"{self.velocity[j]:.6g} rad/s")
        a = np.diff(v, axis=0) / self.Ts
        bad = np.abs(a[max(0, k - 2):]) > self.acceleration * tol
        if bad.any():
            i, j = (int(x) for x in np.argwhere(bad)[0])
            i0 = max(0, k - 2) + i
            return (f"joint {self.names[j]!r} at sample {first_sample + i0 - k + 1} would "
                    f"accelerate at {a[i0, j]:.6g} rad/s^2, beyond its acceleration limit "
                    f"{self.acceleration[j]:.6g} rad/s^2 ({self.source})")
        return None
