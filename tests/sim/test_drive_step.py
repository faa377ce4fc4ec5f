"""The drives' scalar step (JointDrives.advance, one joint at a time on Python floats) gives
bit for bit what the step on numpy 6-vectors gave: the reference below is that step as it
was, and both run side by side from the same state and random draws over inputs that take
every branch (torque limit, integral, inside and outside the backlash band, sticking and
sliding friction)."""

from __future__ import annotations

import copy
from dataclasses import dataclass, field

import numpy as np
import pytest

from vision_rc.config.cell import load_cell_config
from vision_rc.sim.drive import DriveEffects, JointDrives, drive_effects, drive_gains
from vision_rc.sim.truth import DriveConfig, RepeatabilityConfig

N_JOINTS = 6
STEPS = 3000


@dataclass
class ReferenceDrives:
    """The vectorised drive step as it was (numpy on all joints at once)."""

    drives: JointDrives
    rng: np.random.Generator | None
    theta: np.ndarray
    omega: np.ndarray = field(default_factory=lambda: np.zeros(N_JOINTS))
    integral: np.ndarray = field(default_factory=lambda: np.zeros(N_JOINTS))
    walk: np.ndarray = field(default_factory=lambda: np.zeros(N_JOINTS))
    draws: np.ndarray = field(default_factory=lambda: np.empty((0, N_JOINTS)))
    branches: dict[str, int] = field(default_factory=dict)

    def count(self, name: str, mask: np.ndarray) -> None:
        self.branches[name] = self.branches.get(name, 0) + int(np.sum(mask))

    def step(self, setpoint: np.ndarray, reading: np.ndarray, q: np.ndarray,
             qd: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        d = self.drives
        g, e, Ts = d.gains, d.effects, d.Ts
        a = Ts / g.motor_inertia
        use_integral = bool(np.any(g.ki > 0))
        err = setpoint - reading
        tau = g.kp * err - g.kd * self.omega
        if use_integral:
            tau += g.ki * self.integral
        limited = np.minimum(np.maximum(tau, -g.torque_limit), g.torque_limit)
        saturated = limited != tau
        self.count("saturated", saturated)
        if use_integral:
            self.integral += np.where(saturated, 0.0, err) * Ts
        K, D = g.stiffness, g.damping
        if e is None:
            inv_den = 1.0 / (1.0 + a * (Ts * K + D))
            omega = (self.omega + a * (limited - K * (self.theta - q) + D * qd)) * inv_den
            self.theta += Ts * omega
            self.omega = omega
            return K * (self.theta - q) + D * (omega - qd), limited, saturated
        x0 = self.theta - q
        if e.backlash_half > 0:
            inside = np.abs(x0) <= e.backlash_half
            self.count("inside", inside)
            self.count("outside", ~inside)
            k_in = e.inband_ratio * g.stiffness
            K = np.where(inside, k_in, g.stiffness)
            offset = np.where(inside, 0.0, np.sign(x0) * ((g.stiffness - k_in) * e.backlash_half))
            inv_den = 1.0 / (1.0 + a * (Ts * K + D))
        else:
            K, offset = g.stiffness, np.zeros_like(x0)
            inv_den = 1.0 / (1.0 + a * (Ts * g.stiffness + D))
        free = (self.omega + a * (limited - K * x0 + offset + D * qd)) * inv_den
        level = e.friction * np.maximum(0.0, 1.0 + self.walk)
        stop = a * level * inv_den
        sticks = np.abs(free) <= stop
        self.count("sticks", sticks)
        self.count("slides", ~sticks)
        omega = np.where(sticks, 0.0, free - np.sign(free) * stop)
        if e.friction_variation > 0 and self.rng is not None:
            if not len(self.draws):
                self.draws = self.rng.normal(size=(1024, N_JOINTS))
            walk_a = float(np.exp(-Ts / e.friction_time_s))
            walk_b = e.friction_variation * float(np.sqrt(1.0 - walk_a**2))
            self.walk = walk_a * self.walk + walk_b * self.draws[0]
            self.draws = self.draws[1:]
        self.theta += Ts * omega
        self.omega = omega
        return K * (self.theta - q) - offset + D * (omega - qd), limited, saturated


def _mass_matrix() -> np.ndarray:
    rng = np.random.default_rng(3)
    A = rng.normal(size=(N_JOINTS, N_JOINTS)) * 0.3
    return A @ A.T + np.diag([2.0, 3.0, 1.0, 0.1, 0.05, 0.02])


def _pair(drive: DriveConfig, effects: str) -> tuple[JointDrives, ReferenceDrives]:
    gains = drive_gains(drive, _mass_matrix(), np.array([150.0, 150.0, 80.0, 28.0, 28.0, 12.0]))
    fx: DriveEffects | None = None
    if effects != "none":
        rep = RepeatabilityConfig()
        if effects == "friction only":
            rep = RepeatabilityConfig(backlash_rad=0.0)
        fx = drive_effects(rep, gains)
    new = JointDrives(gains, 1e-3, fx, np.random.default_rng(11))
    grav = np.array([0.0, 40.0, -12.0, 0.5, 1.0, 0.0])
    home = np.array([0.0, 0.35, -0.55, 0.0, 0.7, 0.0])
    new.hold(home, home, grav)
    ref_rng = np.random.default_rng(11)
    ref = ReferenceDrives(new, ref_rng, new.theta.copy())
    ref.integral = new.integral.copy()
    if fx is not None and fx.friction_variation > 0:
        ref.walk = fx.friction_variation * ref_rng.normal(size=N_JOINTS)
    return new, ref


def _bits(x: object) -> bytes:
    return np.asarray(x, dtype=float).tobytes()


@pytest.mark.parametrize(("integral_time_s", "effects"), [
    (0.0, "none"), (0.05, "none"), (0.0, "friction and backlash"),
    (0.05, "friction and backlash"), (0.0, "friction only")])
def test_the_scalar_drive_step_equals_the_vectorised_one_bit_for_bit(
        integral_time_s: float, effects: str) -> None:
    new, ref = _pair(DriveConfig(integral_time_s=integral_time_s), effects)
    rng = np.random.default_rng(5)
    h = 1e-5
    for k in range(STEPS):
        # deflections across the dead band, errors from tiny (sticking) to saturating
        scale = 10.0 ** rng.uniform(-7, -1)
        setpoint = ref.theta + rng.normal(size=N_JOINTS) * scale
        reading = ref.theta + rng.normal(size=N_JOINTS) * 1e-7
        q = ref.theta - rng.uniform(-3 * h, 3 * h, size=N_JOINTS)
        qd = rng.normal(size=N_JOINTS) * scale * (k % 2)
        tau_ref, limited, saturated = ref.step(setpoint, reading, q, qd)
        tau = new.step(setpoint, reading, q, qd)
        assert _bits(tau) == _bits(tau_ref), f"torque at step {k}"
        assert _bits(new.theta) == _bits(ref.theta), f"motor position at step {k}"
        assert _bits(new.omega) == _bits(ref.omega), f"motor velocity at step {k}"
        assert _bits(new.integral) == _bits(ref.integral), f"integral at step {k}"
        assert _bits(new.motor_torque) == _bits(limited)
        assert np.array_equal(new.saturated, saturated)
        assert _bits(new.friction_walk) == _bits(ref.walk), f"friction walk at step {k}"
    assert ref.branches["saturated"] > 0
    if effects != "none":
        assert ref.branches["sticks"] > 0 and ref.branches["slides"] > 0
    if effects == "friction and backlash":
        assert ref.branches["inside"] > 0 and ref.branches["outside"] > 0


def test_the_cells_own_drives_give_the_vectorised_step_too() -> None:
    # the configured arm: its gains, its effects, its generator
    from vision_rc.sim.cell import Cell

    cfg = load_cell_config()
    with Cell(cfg, np.random.default_rng(0)) as cell:
        new = cell.drives
        ref = ReferenceDrives(new, None, new.theta.copy())
        ref.integral = new.integral.copy()
        ref.walk = new.friction_walk.copy()
        ref.rng = copy.deepcopy(cell._robot_rng)  # its next draws are the walk's
        rng = np.random.default_rng(2)
        for k in range(1500):
            setpoint = cell.home + 0.01 * np.sin(k / 200.0)
            reading = ref.theta + rng.normal(size=N_JOINTS) * 1e-7
            q = ref.theta - rng.normal(size=N_JOINTS) * 2e-5
            qd = rng.normal(size=N_JOINTS) * 1e-3
            tau_ref, _, _ = ref.step(setpoint, reading, q, qd)
            assert _bits(new.step(setpoint, reading, q, qd)) == _bits(tau_ref)
        assert _bits(new.theta) == _bits(ref.theta)
        assert _bits(new.friction_walk) == _bits(ref.walk)
