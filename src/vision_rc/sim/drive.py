"""The robot's own joint drives: motor, elastic transmission and the decentralised PID.

PyBullet simulates the links only; it has no rotor inertia and no transmission. Each
joint here adds, on the motor side (link-side units: rad, N m, kg m^2):

* a motor of reflected inertia ``B``: ``B th'' = tau_m - tau_t``;
* an elastic transmission ``tau_t = K (th - q) + D (th' - q')`` to the PyBullet link
  (``q`` the link angle), which the motor-side encoder does not see;
* the controller: ``tau_m = sat(Kp (r - y) - Kd th' + Ki int(r - y))`` with ``y`` the
  encoder reading and ``r`` the setpoint, no gravity compensation, a torque limit and
  conditional integration as anti-windup.

Numerics at ``Ts = 1 ms``: the controller is a discrete one (explicit, as a real drive
computes it from the sampled encoder); the motor state is integrated implicitly against
the transmission (closed form, one scalar equation per joint), so a stiff transmission
on a light motor cannot blow up; the transmission torque then drives the link through
PyBullet's semi-implicit step, which is stable as long as ``omega_max Ts`` stays well
below 2, ``omega_max`` being the largest link-side natural frequency of ``M^-1 K``.
:meth:`JointDrives.check_stability` enforces a margin on it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from vision_rc.errors import ConfigError
from vision_rc.sim.truth import DriveConfig

__all__ = ["DriveGains", "JointDrives", "drive_gains"]

FloatArray = NDArray[np.float64]

#: the largest ``omega Ts`` accepted for the explicit link-side step (stable below 2)
MAX_OMEGA_TS = 0.5


@dataclass(frozen=True)
class DriveGains:
    """Per-joint drive parameters (arrays of the number of joints)."""

    motor_inertia: FloatArray
    stiffness: FloatArray
    damping: FloatArray
    kp: FloatArray
    kd: FloatArray
    ki: FloatArray
    torque_limit: FloatArray


def drive_gains(config: DriveConfig, mass_matrix: FloatArray,
                effort_limit: FloatArray) -> DriveGains:
    """Gains from the configuration and the link-side mass matrix at the home pose.

    The controller is tuned on ``B + M_jj`` (the joint's inertia with the others held);
    the transmission stiffness on the inertia the link has with the others free,
    ``1 / (M^-1)_jj``, so that its modes sit near ``transmission_hz`` even on strongly
    coupled (e.g. redundant) arms.
    """
    Mfull = np.asarray(mass_matrix, dtype=float)
    M = np.diag(Mfull).copy()
    M_free = 1.0 / np.diag(np.linalg.inv(Mfull))
    B = config.motor_inertia_ratio * M + config.motor_inertia_min_kg_m2
    w_t = 2 * np.pi * config.transmission_hz
    K = M_free * w_t**2
    D = 2 * config.transmission_damping_ratio * np.sqrt(K * M_free)
    J = B + M
    w_c = 2 * np.pi * config.bandwidth_hz
    kp = J * w_c**2
    kd = 2 * config.damping_ratio * J * w_c
    ki = kp / config.integral_time_s if config.integral_time_s > 0 else np.zeros_like(kp)
    return DriveGains(B, K, D, kp, kd, ki, config.torque_limit_scale * np.asarray(effort_limit))


class JointDrives:
    """State and step of the drives of all joints (vectorised over joints)."""

    def __init__(self, gains: DriveGains, Ts: float) -> None:
        self.gains = gains
        self.Ts = Ts
        g = gains
        self._a = Ts / g.motor_inertia
        self._inv_den = 1.0 / (1.0 + self._a * (Ts * g.stiffness + g.damping))
        self._use_integral = bool(np.any(g.ki > 0))
        n = len(g.kp)
        self.theta = np.zeros(n)  #: motor position (link-side units)
        self.omega = np.zeros(n)  #: motor velocity
        self.integral = np.zeros(n)  #: integral of the position error (rad s)
        self.motor_torque = np.zeros(n)
        self.saturated = np.zeros(n, dtype=bool)

    def check_stability(self, mass_matrix: FloatArray, where: str) -> float:
        """``omega_max Ts`` of the link-side transmission modes; ConfigError if too big."""
        K = self.gains.stiffness
        eig = np.linalg.eigvals(np.linalg.solve(mass_matrix, np.diag(K)))
        w = float(np.sqrt(np.max(eig.real)))
        if w * self.Ts > MAX_OMEGA_TS:
            raise ConfigError(
                f"{where}: transmission mode at {w / (2 * np.pi):.1f} Hz gives omega*Ts = "
                f"{w * self.Ts:.2f} > {MAX_OMEGA_TS}; lower drive.transmission_hz or Ts")
        return w * self.Ts

    def hold(self, setpoint: FloatArray, link_q: FloatArray, gravity_torque: FloatArray) -> None:
        """Put the drives at rest in the static equilibrium holding ``setpoint``."""
        g = self.gains
        self.omega[:] = 0.0
        if self._use_integral:
            self.theta[:] = setpoint
            self.integral[:] = gravity_torque / np.where(g.ki > 0, g.ki, 1.0)
        else:
            self.theta[:] = setpoint - gravity_torque / g.kp
            self.integral[:] = 0.0
        self.motor_torque[:] = gravity_torque

    def step(self, setpoint: FloatArray, reading: FloatArray, q: FloatArray,
             qd: FloatArray) -> FloatArray:
        """Advance one sample; returns the transmission torque on the links."""
        g = self.gains
        err = setpoint - reading
        tau = g.kp * err - g.kd * self.omega
        if self._use_integral:
            tau += g.ki * self.integral
        limited = np.minimum(np.maximum(tau, -g.torque_limit), g.torque_limit)
        self.saturated = limited != tau
        if self._use_integral:
            # conditional integration: no windup while the torque is at its limit
            self.integral += np.where(self.saturated, 0.0, err) * self.Ts
        self.motor_torque = limited
        K, D = g.stiffness, g.damping
        omega = (self.omega + self._a * (limited - K * (self.theta - q) + D * qd)) * self._inv_den
        self.theta += self.Ts * omega
        self.omega = omega
        tau_link: FloatArray = K * (self.theta - q) + D * (omega - qd)
        return tau_link
