"""A position servo drive: DC motor, PI current loop, PI velocity loop, P position loop.

The plant of the paper's section III-C is "the servo drive with a standard
current/velocity/position control architecture" of Basinski, Ufnalski and Grzesiak
(2017). Their Simulink model (paper ref. [39]) is not available here, so this module
builds the same architecture on a motor whose data is public:

* **Motor**: maxon RE 25, 10 W, graphite brushes, order no. 118743 (12 V winding), maxon
  catalogue data: terminal resistance 2.18 ohm, terminal inductance 0.238 mH, torque
  constant 23.4 mNm/A, speed constant 407 rpm/V, rotor inertia 10.3 g cm^2, no-load
  speed 4860 rpm at 26.3 mA no-load current, max. continuous current 1.24 A, stall
  current 5.5 A. The back-EMF constant is taken from the speed constant
  (``60 / (2 pi 407)`` V s/rad). Viscous friction is the no-load torque
  ``I0 * kt`` at no-load speed. A rigid load of twice the rotor inertia is coupled to the
  shaft (inertia ratio 2, well inside the usual <= 5 guideline).
* **Amplifier**: an ideal average-value PWM stage (gain 1, no dead time), voltage applied
  one sample after the measurement it was computed from (computation delay).
* **Controllers**, all at ``Ts = 0.1 ms`` as in the paper:
  current PI by the technical optimum (``Kp = L / (2 T_sigma)``, ``Ti = L / R``,
  ``T_sigma = 1.5 Ts``: one sample of computation delay and half a sample of hold);
  velocity PI by the symmetric optimum with ``a = 2`` (``Kp = J / (a kt T_eq)``,
  ``Ti = a^2 T_eq``, ``T_eq = 2 T_sigma + Ts/2`` for the closed current loop and the
  backward-difference velocity estimate); position P with gain one quarter of the
  velocity-loop crossover ``1 / (a T_eq)`` (357 1/s), no feed-forward (available as
  :attr:`DriveTuning.velocity_feedforward`, off by default: with it the setpoint
  response peaks by 1.7-2.5x near the velocity-loop crossover). Velocity is estimated
  from the encoder position by a backward difference. The resulting setpoint ->
  position response has no overshoot, |G| = 0.9994 at -2.0 deg at the 2 Hz
  fundamental and 0.785 at -39 deg at the knot Nyquist frequency pi/T = 314 rad/s.

Everything is linear (no voltage or current limit, no Coulomb friction, no encoder
quantisation): the bench reports the peak voltage and current so that a reader can check
that the drive stays inside the motor's ratings. Being linear and time-invariant, the
closed loop is a discrete state-space system ``x[k+1] = A x[k] + B u[k]``,
``y[k] = C x[k]`` with inputs ``u = (position setpoint, load torque)``. A block of
``N`` samples is simulated exactly by the *lifted* system
``Y = O x0 + T U``, ``x_N = A^N x0 + R U`` (two small matrix products per block), which
keeps the plant simulation far below the controllers' cost.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg
from numpy.typing import ArrayLike, NDArray

from vision_rc.errors import ConfigError, ShapeError

__all__ = [
    "DCMotor",
    "DriveTuning",
    "LiftedServo",
    "ServoDrive",
    "maxon_re25_118743",
]

FloatArray = NDArray[np.float64]

#: outputs of the closed loop, in the order of :attr:`ServoDrive.C` rows
OUTPUTS = ("position", "current", "voltage")


@dataclass(frozen=True)
class DCMotor:
    """Electrical and mechanical constants of a permanent-magnet DC motor (SI units)."""

    name: str
    resistance: float  #: ohm, terminal
    inductance: float  #: H, terminal
    torque_constant: float  #: N m / A
    emf_constant: float  #: V s / rad
    inertia: float  #: kg m^2, rotor plus rigidly coupled load
    viscous_friction: float  #: N m s / rad
    nominal_voltage: float  #: V
    max_continuous_current: float  #: A
    stall_current: float  #: A

    def __post_init__(self) -> None:
        for name in ("resistance", "inductance", "torque_constant", "emf_constant",
                     "inertia", "nominal_voltage", "max_continuous_current", "stall_current"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ConfigError(f"DCMotor.{name} must be a positive finite number, got {value!r}")
        if not (math.isfinite(self.viscous_friction) and self.viscous_friction >= 0.0):
            raise ConfigError(
                f"DCMotor.viscous_friction must be >= 0, got {self.viscous_friction!r}"
            )


def maxon_re25_118743(load_inertia_ratio: float = 2.0) -> DCMotor:
    """maxon RE 25 (order no. 118743, 12 V) with a load of ``ratio`` x the rotor inertia.

    Catalogue values (maxon program, RE 25 10 W graphite brushes): R = 2.18 ohm,
    L = 0.238 mH, kt = 23.4 mNm/A, kn = 407 rpm/V, J_rotor = 10.3 g cm^2,
    n0 = 4860 rpm, I0 = 26.3 mA, I_cont = 1.24 A, I_stall = 5.5 A.
    """
    if not (math.isfinite(load_inertia_ratio) and load_inertia_ratio >= 0.0):
        raise ConfigError(f"load_inertia_ratio must be >= 0, got {load_inertia_ratio!r}")
    kt = 23.4e-3
    j_rotor = 10.3e-7  # 10.3 g cm^2
    no_load_speed = 4860.0 * 2.0 * math.pi / 60.0
    return DCMotor(
        name="maxon RE 25 118743",
        resistance=2.18,
        inductance=0.238e-3,
        torque_constant=kt,
        emf_constant=60.0 / (2.0 * math.pi * 407.0),
        inertia=j_rotor * (1.0 + load_inertia_ratio),
        viscous_friction=26.3e-3 * kt / no_load_speed,
        nominal_voltage=12.0,
        max_continuous_current=1.24,
        stall_current=5.5,
    )


@dataclass(frozen=True)
class DriveTuning:
    """Gains of the cascade. Build the textbook tuning with :meth:`standard`."""

    current_kp: float  #: V / A
    current_ki: float  #: V / (A s)
    velocity_kp: float  #: A s / rad
    velocity_ki: float  #: A / rad
    position_kp: float  #: 1 / s
    velocity_feedforward: float = 0.0  #: fraction of the setpoint velocity fed forward

    @classmethod
    def standard(cls, motor: DCMotor, Ts: float, *, so_a: float = 2.0,
                 velocity_feedforward: float = 0.0) -> DriveTuning:
        """Technical optimum (current), symmetric optimum (velocity), P = crossover / 4."""
        if not (math.isfinite(Ts) and Ts > 0.0):
            raise ConfigError(f"Ts must be a positive number of seconds, got {Ts!r}")
        if not (math.isfinite(so_a) and so_a > 1.0):
            raise ConfigError(f"so_a (symmetric-optimum ratio) must be > 1, got {so_a!r}")
        t_sigma = 1.5 * Ts
        current_kp = motor.inductance / (2.0 * t_sigma)
        current_ki = current_kp * motor.resistance / motor.inductance
        t_eq = 2.0 * t_sigma + 0.5 * Ts
        velocity_kp = motor.inertia / (so_a * motor.torque_constant * t_eq)
        velocity_ki = velocity_kp / (so_a**2 * t_eq)
        position_kp = 1.0 / (4.0 * so_a * t_eq)
        return cls(current_kp, current_ki, velocity_kp, velocity_ki, position_kp,
                   velocity_feedforward)


# state vector of the closed loop
_I, _W, _TH, _TH_PREV, _SV, _SI, _V_PREV, _R_PREV = range(8)
_NX = 8


@dataclass(frozen=True)
class ServoDrive:
    """The closed-loop drive as a discrete LTI system at ``Ts``.

    State ``x = (i, omega, theta, theta[k-1], velocity-PI integral, current-PI integral,
    voltage being applied, setpoint[k-1])``; input ``u = (setpoint, load torque)``;
    outputs :data:`OUTPUTS` = (position, motor current, commanded voltage), of which the
    first two are states (no direct feed-through).
    """

    motor: DCMotor
    tuning: DriveTuning
    Ts: float = 1e-4
    A: FloatArray = field(init=False, repr=False)
    B: FloatArray = field(init=False, repr=False)
    C: FloatArray = field(init=False, repr=False)
    D: FloatArray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.Ts) and self.Ts > 0.0):
            raise ConfigError(f"Ts must be a positive number of seconds, got {self.Ts!r}")
        A, B, C, D = _closed_loop(self.motor, self.tuning, self.Ts)
        for name, value in (("A", A), ("B", B), ("C", C), ("D", D)):
            value.setflags(write=False)
            object.__setattr__(self, name, value)

    @classmethod
    def standard(cls, Ts: float = 1e-4) -> ServoDrive:
        """The bench's drive: :func:`maxon_re25_118743` with :meth:`DriveTuning.standard`."""
        motor = maxon_re25_118743()
        return cls(motor, DriveTuning.standard(motor, Ts), Ts)

    @property
    def spectral_radius(self) -> float:
        return float(np.max(np.abs(np.linalg.eigvals(self.A))))

    def frequency_response(self, omega: ArrayLike) -> NDArray[np.complex128]:
        """Setpoint -> position response ``G(e^{j omega Ts})`` at ``omega`` (rad/s)."""
        w = np.asarray(omega, dtype=float).reshape(-1)
        z = np.exp(1j * w * self.Ts)
        eye = np.eye(_NX)
        c = self.C[0]
        b = self.B[:, 0]
        out = np.array([c @ np.linalg.solve(zk * eye - self.A, b) for zk in z])
        return out.astype(np.complex128)

    def periodic_state(self, inputs: ArrayLike) -> FloatArray:
        """Start state for which ``inputs`` (one period, ``(K, 2)``) repeat exactly.

        Solves ``x0 = A^K x0 + sum_k A^(K-1-k) B u[k]`` so that a run starts on the
        periodic steady state instead of a start-up transient.
        """
        U = np.asarray(inputs, dtype=float)
        if U.ndim != 2 or U.shape[1] != 2:
            raise ShapeError(f"inputs must have shape (K, 2) (setpoint, torque), got {U.shape}")
        x = np.zeros(_NX)
        for u in U:
            x = self.A @ x + self.B @ u
        AK = np.linalg.matrix_power(self.A, U.shape[0])
        return np.asarray(np.linalg.solve(np.eye(_NX) - AK, x), dtype=float)

    def simulate(self, x0: ArrayLike, inputs: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Plain sample-by-sample simulation: ``(outputs (K, 3), final state)``.

        The reference the lifted block simulation is tested against.
        """
        x = np.asarray(x0, dtype=float).copy()
        U = np.asarray(inputs, dtype=float)
        Y = np.empty((U.shape[0], self.C.shape[0]))
        for k, u in enumerate(U):
            Y[k] = self.C @ x + self.D @ u
            x = self.A @ x + self.B @ u
        return Y, x

    def lifted(self, block: int) -> LiftedServo:
        return LiftedServo(self, block)


def _closed_loop(
    motor: DCMotor, tuning: DriveTuning, Ts: float
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    # Motor in continuous time, states (i, omega, theta), inputs (voltage, load torque):
    #   L di/dt = v - R i - ke omega,  J domega/dt = kt i - b omega - tau,  dtheta/dt = omega
    m = motor
    Ac = np.array([
        [-m.resistance / m.inductance, -m.emf_constant / m.inductance, 0.0],
        [m.torque_constant / m.inertia, -m.viscous_friction / m.inertia, 0.0],
        [0.0, 1.0, 0.0],
    ])
    Bc = np.array([[1.0 / m.inductance, 0.0], [0.0, -1.0 / m.inertia], [0.0, 0.0]])
    # exact zero-order-hold discretisation via the augmented matrix exponential
    aug = np.zeros((5, 5))
    aug[:3, :3] = Ac * Ts
    aug[:3, 3:] = Bc * Ts
    E = scipy.linalg.expm(aug)
    Ad, Bd = E[:3, :3], E[:3, 3:]
    t = tuning

    def step(x: FloatArray, u: FloatArray) -> tuple[FloatArray, FloatArray]:
        """One controller period; linear in (x, u), used column by column below."""
        i, w, th, th_prev, sv, si, v_prev, r_prev = x
        r, tau = u
        # position loop (P) with velocity feed-forward from setpoint differences
        w_meas = (th - th_prev) / Ts
        w_ref = t.position_kp * (r - th) + t.velocity_feedforward * (r - r_prev) / Ts
        # velocity PI (backward-Euler integral)
        ev = w_ref - w_meas
        sv_new = sv + Ts * ev
        i_ref = t.velocity_kp * ev + t.velocity_ki * sv_new
        # current PI
        ei = i_ref - i
        si_new = si + Ts * ei
        v_cmd = t.current_kp * ei + t.current_ki * si_new
        # the motor sees the voltage computed one period earlier
        motor_next = Ad @ np.array([i, w, th]) + Bd @ np.array([v_prev, tau])
        x_next = np.array([*motor_next, th, sv_new, si_new, v_cmd, r])
        y = np.array([th, i, v_cmd])
        return x_next, y

    A = np.empty((_NX, _NX))
    C = np.empty((3, _NX))
    for j in range(_NX):
        e = np.zeros(_NX)
        e[j] = 1.0
        A[:, j], C[:, j] = step(e, np.zeros(2))
    B = np.empty((_NX, 2))
    D = np.empty((3, 2))
    for j in range(2):
        e = np.zeros(2)
        e[j] = 1.0
        B[:, j], D[:, j] = step(np.zeros(_NX), e)
    return A, B, C, D


class LiftedServo:
    """Exact block simulation of a :class:`ServoDrive`, ``block`` samples per call.

    ``step(x0, setpoints, torques) -> (outputs (block, 3), x_block)`` computes the same
    numbers as :meth:`ServoDrive.simulate` (to rounding) with two matrix products.
    """

    def __init__(self, drive: ServoDrive, block: int) -> None:
        if isinstance(block, bool) or not isinstance(block, int) or block < 1:
            raise ConfigError(f"block must be a positive number of samples, got {block!r}")
        self.drive = drive
        self.block = block
        A, B, C, D = drive.A, drive.B, drive.C, drive.D
        ny, nu = C.shape[0], B.shape[1]
        powers = [np.eye(_NX)]
        for _ in range(block):
            powers.append(A @ powers[-1])
        # Y[k] = C A^k x0 + sum_{l<k} C A^(k-1-l) B u[l] + D u[k]
        self._O = np.concatenate([C @ powers[k] for k in range(block)], axis=0)  # (block*ny, nx)
        markov = [D] + [C @ powers[k] @ B for k in range(block - 1)]  # markov[k] = h[k]
        T = np.zeros((block * ny, block * nu))
        for k in range(block):
            for lag in range(k + 1):
                T[k * ny:(k + 1) * ny, (k - lag) * nu:(k - lag + 1) * nu] = markov[lag]
        self._T = T
        self._AN = powers[block]
        self._R = np.concatenate([powers[block - 1 - l] @ B for l in range(block)], axis=1)
        self._ny = ny

    def step(
        self, x0: FloatArray, setpoints: FloatArray, torques: FloatArray
    ) -> tuple[FloatArray, FloatArray]:
        if setpoints.shape != (self.block,) or torques.shape != (self.block,):
            raise ShapeError(
                f"setpoints and torques must have shape ({self.block},), got "
                f"{setpoints.shape} and {torques.shape}"
            )
        U = np.empty(2 * self.block)
        U[0::2] = setpoints
        U[1::2] = torques
        Y = (self._O @ x0 + self._T @ U).reshape(self.block, self._ny)
        x_next = self._AN @ x0 + self._R @ U
        return Y, x_next
