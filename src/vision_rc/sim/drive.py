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

from collections.abc import Sequence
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


#: one joint's sample: motor angle, motor velocity, integral, limited torque, saturated,
#: link torque
_JointRow = tuple[float, float, float, float, bool, float]


def _controller(err: float, w: float, integ: float, kp: float, kd: float, ki: float,
                lim: float, low: float, use_integral: bool, Ts: float
                ) -> tuple[float, bool, float]:
    """One joint's controller on Python floats, in the vectorised step's order: the PD(+I)
    torque, its limit (as ``np.minimum(np.maximum(tau, -lim), lim)``, NaN passed through),
    whether it saturated, and the conditionally integrated error: ``(torque, saturated,
    integral)``."""
    tau = kp * err - kd * w
    if use_integral:
        tau = tau + ki * integ
    t = low if tau < low else tau
    t = lim if t > lim else t
    sat = t != tau
    if use_integral:
        # conditional integration: no windup while the torque is at its limit
        integ = integ + (0.0 if sat else err) * Ts
    return t, sat, integ


class JointDrives:
    """State and step of the drives of all joints.

    The per-sample step (:meth:`advance`) works on Python floats, one joint at a time:
    with six joints a loop of scalar float64 operations is several times faster than
    two dozen numpy calls on 6-vectors, and gives the same IEEE results (each operation
    is the same elementwise operation in the same order; nothing is summed across
    joints). :meth:`step` is the same step on arrays.
    """

    def __init__(self, gains: DriveGains, Ts: float, effects: DriveEffects | None = None,
                 rng: np.random.Generator | None = None) -> None:
        """``effects`` needs ``rng`` (the friction walk's draws) unless its variation is 0."""
        self.gains = gains
        self.Ts = Ts
        self.effects = effects
        g = gains
        a = Ts / g.motor_inertia
        inv_den = 1.0 / (1.0 + a * (Ts * g.stiffness + g.damping))
        self._use_integral = bool(np.any(g.ki > 0))
        n = len(g.kp)
        self._n = n
        # the per-joint constants as Python floats for the scalar step
        self._a = a.tolist()
        self._inv_den = inv_den.tolist()
        self._kp, self._kd, self._ki = g.kp.tolist(), g.kd.tolist(), g.ki.tolist()
        self._limit = np.asarray(g.torque_limit, dtype=float).tolist()
        self._K, self._D = g.stiffness.tolist(), g.damping.tolist()
        # the state (link-side units), as Python floats
        self._theta = [0.0] * n  # motor position
        self._omega = [0.0] * n  # motor velocity
        self._integral = [0.0] * n  # integral of the position error (rad s)
        self._motor_torque = [0.0] * n
        self._saturated = [False] * n
        #: the friction walk ``v`` per joint (its level is ``friction * max(0, 1 + v)``)
        self._walk = [0.0] * n
        self._walking = False
        self._draws: list[list[float]] = []  # normal draws of the walk, one row a sample
        self._draw_next = 0
        if effects is not None:
            if effects.friction.shape != (n,):
                raise ConfigError(f"drive effects for {effects.friction.shape} joints; the "
                                  f"drives have {n}")
            if effects.friction_variation > 0 and rng is None:
                raise ConfigError("a varying friction needs a random generator (rng)")
            self._walk_a = float(np.exp(-Ts / effects.friction_time_s))
            self._walk_b = effects.friction_variation * float(np.sqrt(1.0 - self._walk_a**2))
            self._rng = rng
            self._walking = rng is not None and effects.friction_variation > 0
            if self._walking:
                assert rng is not None
                # the walk starts in its stationary distribution
                self._walk = (effects.friction_variation * rng.normal(size=n)).tolist()
            k_in = effects.inband_ratio * g.stiffness
            self._k_in = k_in
            self._offset = (g.stiffness - k_in) * effects.backlash_half
            inv_den_in = 1.0 / (1.0 + a * (Ts * k_in + g.damping))
            # per joint: the branch outside the dead band, the one inside it, the friction
            self._effect_consts = list(zip(
                self._K, inv_den.tolist(), self._offset.tolist(), k_in.tolist(),
                inv_den_in.tolist(), effects.friction.tolist(), strict=True))
            self._backlash_half = float(effects.backlash_half)
        #: per joint: the controller's, then the motor's constants
        self._consts = list(zip(self._kp, self._kd, self._ki, self._limit,
                                [-x for x in self._limit], self._a, self._K, self._D,
                                self._inv_den, strict=True))

    # the state as arrays (copies)
    @property
    def theta(self) -> FloatArray:
        """Motor positions (link-side units, rad)."""
        return np.array(self._theta)

    @property
    def theta_list(self) -> list[float]:
        """Motor positions as Python floats (the list itself: do not modify)."""
        return self._theta

    @property
    def omega(self) -> FloatArray:
        """Motor velocities (rad/s)."""
        return np.array(self._omega)

    @property
    def integral(self) -> FloatArray:
        """Integral of the position error (rad s)."""
        return np.array(self._integral)

    @property
    def motor_torque(self) -> FloatArray:
        """The controller's (limited) torques of the last sample (N m)."""
        return np.array(self._motor_torque)

    @property
    def saturated(self) -> NDArray[np.bool_]:
        """Which joints were at their torque limit in the last sample."""
        return np.array(self._saturated, dtype=bool)

    @property
    def friction_walk(self) -> FloatArray:
        """The friction walk ``v`` per joint (its level is ``friction * max(0, 1 + v)``)."""
        return np.array(self._walk)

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

    def _draw_row(self) -> list[float]:
        """The next sample's normal draws of the friction walk (blocks of _DRAW_BLOCK)."""
        if self._draw_next >= len(self._draws):
            assert self._rng is not None
            self._draws = self._rng.normal(size=(_DRAW_BLOCK, self._n)).tolist()
            self._draw_next = 0
        row = self._draws[self._draw_next]
        self._draw_next += 1
        return row

    def hold(self, setpoint: FloatArray, link_q: FloatArray, gravity_torque: FloatArray) -> None:
        """Put the drives at rest in the static equilibrium holding ``setpoint``."""
        g = self.gains
        n = self._n
        self._omega = [0.0] * n
        if self._use_integral:
            self._theta = np.array(setpoint, dtype=float).tolist()
            self._integral = (gravity_torque / np.where(g.ki > 0, g.ki, 1.0)).tolist()
        else:
            self._theta = (setpoint - gravity_torque / g.kp).tolist()
            self._integral = [0.0] * n
        self._motor_torque = np.array(gravity_torque, dtype=float).tolist()

    def step(self, setpoint: FloatArray, reading: FloatArray, q: FloatArray,
             qd: FloatArray) -> FloatArray:
        """Advance one sample; returns the transmission torque on the links."""
        return np.array(self.advance(np.asarray(setpoint, dtype=float).tolist(),
                                     np.asarray(reading, dtype=float).tolist(),
                                     np.asarray(q, dtype=float).tolist(),
                                     np.asarray(qd, dtype=float).tolist()))

    def advance(self, setpoint: Sequence[float], reading: Sequence[float], q: Sequence[float],
                qd: Sequence[float]) -> list[float]:
        """:meth:`step` on Python floats: the setpoint, the encoder reading, the link
        positions and velocities of every joint; returns the transmission torques.

        Per joint, in the order of the vectorised step: the controller (``err``, ``tau``,
        the limit as ``np.minimum(np.maximum(tau, -lim), lim)`` does it, NaN passed
        through, the conditional integral), then the motor against the transmission.
        """
        if self.effects is not None:
            return self._advance_effects(setpoint, reading, q, qd)
        Ts = self.Ts
        use_integral = self._use_integral
        rows: list[_JointRow] = []
        for r, y, w, th, integ, qj, qdj, (kp, kd, ki, lim, low, a, K, D, inv) in zip(
                setpoint, reading, self._omega, self._theta, self._integral, q, qd,
                self._consts, strict=True):
            t, sat, integ = _controller(r - y, w, integ, kp, kd, ki, lim, low, use_integral, Ts)
            w_new = (w + a * (t - K * (th - qj) + D * qdj)) * inv
            th_new = th + Ts * w_new
            rows.append((th_new, w_new, integ, t, sat, K * (th_new - qj) + D * (w_new - qdj)))
        return self._keep(rows)

    def _advance_effects(self, setpoint: Sequence[float], reading: Sequence[float],
                         q: Sequence[float], qd: Sequence[float]) -> list[float]:
        """:meth:`advance` with friction and backlash (see the module doc)."""
        Ts = self.Ts
        use_integral = self._use_integral
        h = self._backlash_half
        backlash = h > 0
        rows: list[_JointRow] = []
        for (r, y, w, th, integ, v, qj, qdj, (kp, kd, ki, lim, low, a, _, D, _),
             (K_out, inv_out, offset_out, K_in, inv_in, friction)) in zip(
                setpoint, reading, self._omega, self._theta, self._integral, self._walk, q,
                qd, self._consts, self._effect_consts, strict=True):
            t, sat, integ = _controller(r - y, w, integ, kp, kd, ki, lim, low, use_integral, Ts)
            x0 = th - qj
            if backlash and abs(x0) <= h:
                K, offset, inv = K_in, 0.0, inv_in
            elif backlash:
                K, offset, inv = K_out, (1.0 if x0 > 0 else -1.0) * offset_out, inv_out
            else:
                K, offset, inv = K_out, 0.0, inv_out
            # tau_t = K x - offset on this branch; implicit in the motor velocity
            free = (w + a * (t - K * x0 + offset + D * qdj)) * inv
            scale = 1.0 + v
            level = friction * (0.0 if scale <= 0.0 else scale)
            stop = a * level * inv  # what friction takes in a sample
            # sticks if friction can stop it within the sample, else slides against it
            w_new = 0.0 if abs(free) <= stop else free - (1.0 if free > 0 else -1.0) * stop
            th_new = th + Ts * w_new
            rows.append((th_new, w_new, integ, t, sat,
                         K * (th_new - qj) - offset + D * (w_new - qdj)))
        if self._walking:
            a_w, b_w = self._walk_a, self._walk_b
            self._walk = [a_w * v + b_w * n for v, n in zip(self._walk, self._draw_row(),
                                                             strict=True)]
        return self._keep(rows)

    def _keep(self, rows: list[_JointRow]) -> list[float]:
        """Take one sample's per-joint results as the drives' state; the link torques."""
        self._theta = [row[0] for row in rows]
        self._omega = [row[1] for row in rows]
        self._integral = [row[2] for row in rows]
        self._motor_torque = [row[3] for row in rows]
        self._saturated = [row[4] for row in rows]
        return [row[5] for row in rows]
