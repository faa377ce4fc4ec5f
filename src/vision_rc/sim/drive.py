"""The robot's own joint drives: motor, elastic transmission and the decentralised PID.

PyBullet simulates the links only; it has no rotor inertia and no transmission. Each
joint here adds, on the motor side (link-side units: rad, N m, kg m^2):

* a motor of reflected inertia ``B``: ``B th'' = tau_m - tau_t``;
* an elastic transmission ``tau_t = K (th - q) + D (th' - q')`` to the PyBullet link
  (``q`` the link angle), which the motor-side encoder does not see;
* the controller: ``tau_m = sat(Kp (r - y) - Kd th' + Ki int(r - y))`` with ``y`` the
  encoder reading and ``r`` the setpoint, no gravity compensation, a torque limit and
  conditional integration as anti-windup;
* optionally (:class:`DriveEffects`, from the truth file's ``repeatability``), what makes
  a real drive not perfectly repeatable: Coulomb friction on the motor whose level
  random-walks slowly, and backlash, a dead band of width ``2 h`` in the transmission
  inside which the gear is softer: ``tau_t = K_in x`` for ``|x| <= h``, else
  ``K_in h sgn(x) + K (x - h sgn(x))`` (``x = th - q``).

Numerics at ``Ts = 1 ms``: the controller is a discrete one (explicit, as a real drive
computes it from the sampled encoder); the motor state is integrated implicitly against
the transmission (closed form, one scalar equation per joint), so a stiff transmission
on a light motor cannot blow up (with backlash, on the branch of the dead band the
deflection is on at the start of the sample; Coulomb friction enters the same implicit
step as a set-valued force: the motor sticks when the friction can stop it within the
sample, else slides against it); the transmission torque then drives the link through
PyBullet's semi-implicit step, which is stable as long as ``omega_max Ts`` stays well
below 2, ``omega_max`` being the largest link-side natural frequency of ``M^-1 K``.
:meth:`JointDrives.check_stability` enforces a margin on it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from vision_rc.errors import ConfigError
from vision_rc.sim.truth import DriveConfig, RepeatabilityConfig

__all__ = ["DriveEffects", "DriveGains", "JointDrives", "drive_effects", "drive_gains"]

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


@dataclass(frozen=True)
class DriveEffects:
    """Per-joint non-repeatable drive effects (arrays of the number of joints).

    ``friction`` is the nominal Coulomb level (N m); its scale ``1 + v`` follows an
    Ornstein-Uhlenbeck walk ``v`` of standard deviation ``friction_variation`` and
    correlation time ``friction_time_s``. ``backlash_half`` is half the dead band (rad),
    ``inband_ratio`` the stiffness inside it as a share of ``K``.
    """

    friction: FloatArray
    friction_variation: float
    friction_time_s: float
    backlash_half: float
    inband_ratio: float


def drive_effects(config: RepeatabilityConfig, gains: DriveGains) -> DriveEffects:
    """The drive's share of ``config`` for drives with these gains (friction level
    ``Kp friction_rad``)."""
    return DriveEffects(config.friction_rad * gains.kp,
                        config.friction_variation, config.friction_time_s,
                        0.5 * config.backlash_rad, config.backlash_stiffness_ratio)


#: normal draws of the friction walk taken at once (per joint)
_DRAW_BLOCK = 1024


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

    def __init__(self, gains: DriveGains, Ts: float, effects: DriveEffects | None = None,
                 rng: np.random.Generator | None = None) -> None:
        """``effects`` needs ``rng`` (the friction walk's draws) unless its variation is 0."""
        self.gains = gains
        self.Ts = Ts
        self.effects = effects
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
        #: the friction walk ``v`` per joint (its level is ``friction * max(0, 1 + v)``)
        self.friction_walk = np.zeros(n)
        if effects is not None:
            if effects.friction.shape != (n,):
                raise ConfigError(f"drive effects for {effects.friction.shape} joints; the "
                                  f"drives have {n}")
            if effects.friction_variation > 0 and rng is None:
                raise ConfigError("a varying friction needs a random generator (rng)")
            self._walk_a = float(np.exp(-Ts / effects.friction_time_s))
            self._walk_b = effects.friction_variation * float(np.sqrt(1.0 - self._walk_a**2))
            self._rng = rng
            self._draws = np.empty((0, n))
            if rng is not None and effects.friction_variation > 0:
                # the walk starts in its stationary distribution
                self.friction_walk = effects.friction_variation * rng.normal(size=n)
            k_in = effects.inband_ratio * g.stiffness
            self._k_in = k_in
            self._offset = (g.stiffness - k_in) * effects.backlash_half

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

    def deflection(self, torque: FloatArray) -> FloatArray:
        """The transmission deflection ``x = th - q`` that carries ``torque`` at rest."""
        K = self.gains.stiffness
        e = self.effects
        if e is None or e.backlash_half <= 0:
            x: FloatArray = torque / K
            return x
        edge = self._k_in * e.backlash_half
        inside = np.abs(torque) <= edge
        s = np.sign(torque)
        x = np.where(inside, torque / self._k_in, s * e.backlash_half + (torque - s * edge) / K)
        return x

    def friction_level(self) -> FloatArray:
        """The Coulomb friction level of each joint now (N m; zeros without effects)."""
        if self.effects is None:
            return np.zeros_like(self.gains.kp)
        level: FloatArray = self.effects.friction * np.maximum(0.0, 1.0 + self.friction_walk)
        return level

    def _advance_walk(self) -> None:
        e = self.effects
        if e is None or e.friction_variation <= 0 or self._rng is None:
            return
        if not len(self._draws):
            self._draws = self._rng.normal(size=(_DRAW_BLOCK, len(self.gains.kp)))
        self.friction_walk = self._walk_a * self.friction_walk + self._walk_b * self._draws[0]
        self._draws = self._draws[1:]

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
        if self.effects is not None:
            return self._step_effects(limited, q, qd)
        omega = (self.omega + self._a * (limited - K * (self.theta - q) + D * qd)) * self._inv_den
        self.theta += self.Ts * omega
        self.omega = omega
        tau_link: FloatArray = K * (self.theta - q) + D * (omega - qd)
        return tau_link

    def _step_effects(self, limited: FloatArray, q: FloatArray, qd: FloatArray) -> FloatArray:
        """The motor step with friction and backlash (see the module doc)."""
        g, e = self.gains, self.effects
        assert e is not None
        D = g.damping
        x0 = self.theta - q
        if e.backlash_half > 0:
            inside = np.abs(x0) <= e.backlash_half
            K = np.where(inside, self._k_in, g.stiffness)
            offset = np.where(inside, 0.0, np.sign(x0) * self._offset)
            inv_den = 1.0 / (1.0 + self._a * (self.Ts * K + D))
        else:
            K, offset, inv_den = g.stiffness, np.zeros_like(x0), self._inv_den
        # tau_t = K x - offset on this branch; implicit in the motor velocity
        free = (self.omega + self._a * (limited - K * x0 + offset + D * qd)) * inv_den
        stop = self._a * self.friction_level() * inv_den  # what friction takes in a sample
        omega = np.where(np.abs(free) <= stop, 0.0, free - np.sign(free) * stop)
        self._advance_walk()
        self.theta += self.Ts * omega
        self.omega = omega
        tau_link: FloatArray = K * (self.theta - q) - offset + D * (omega - qd)
        return tau_link
