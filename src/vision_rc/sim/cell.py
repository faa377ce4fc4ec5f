"""The simulated robot cell: the "real robot + camera" of docs/architecture.md §2.

One PyBullet DIRECT client holds the true robot (joint placement errors, payload), driven
through :mod:`vision_rc.sim.drive` (motor inertia, elastic transmission, the robot's own
PID without gravity compensation, torque limits) at ``Ts``. Unless the truth file turns
it off (``repeatability: null``), the robot is not perfectly repeatable
(:class:`~vision_rc.sim.truth.RepeatabilityConfig`): varying Coulomb friction and backlash
in the drives, and the longest link growing with a first-order thermal drift (the flange
and the marker beyond it move along the link by ``thermal_drift_m (1 - exp(-t / tau))``,
``t = sample * Ts``), drawn from the run's generator. PyBullet is used here and
nowhere else in the cell; the world frame is the true robot base.

The interface is the one of a real controller's external-control option:

* :meth:`Cell.push_setpoints` buffers a chunk of joint setpoints starting at a given
  sample; chunks must be contiguous; a setpoint outside the position or velocity
  limits refuses the whole chunk (:class:`SetpointError` naming joint, sample, value and
  limit).
* :meth:`Cell.run` advances to a sample. In ``lockstep`` mode it never runs past the
  buffer (it stops where the setpoints end and says so); in ``realtime`` mode it is
  paced by the wall clock and an underrun holds the last setpoint and raises
  :class:`~vision_rc.errors.FaultError` (recorded in :attr:`Cell.faults`).
* :meth:`Cell.encoders` are the motor-side positions (quantised, optionally noisy);
  :meth:`Cell.link_positions` and :meth:`Cell.truth` are the truth, for scoring only.
* The camera: :meth:`Cell.render` renders an RGB-D frame of the current sample (through
  :mod:`vision_rc.sim.renderer`); when to render (the via-point instants, the free-running
  rate) is the sim service's schedule (:mod:`vision_rc.services.sim`).
* Measurement faults, on purpose (:class:`CameraFaults`, all off by default): a seeded
  random share of the renders shows no marker (it is moved behind the camera for that
  frame), and the true camera pose can jump once at a given sample (bumped; it stays
  there). :attr:`Cell.faults` records the bump; :attr:`Cell.hidden_frames` counts.

The state "at sample k" is the state at time ``k * Ts``, before the setpoint of sample
``k`` is applied; :attr:`Cell.sample` is the current sample.
"""

from __future__ import annotations

import itertools
import math
import shutil
import tempfile
import time
from collections import deque
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pybullet as pb
from numpy.typing import ArrayLike, NDArray

from vision_rc.config.calib import load_transform
from vision_rc.config.cell import CellConfig
from vision_rc.errors import ConfigError, FaultError, ShapeError
from vision_rc.kinematics import RobotModel
from vision_rc.sim.cell_camera import CellCamera
from vision_rc.sim.cell_types import CameraFaults, CellTrace, CellTruth, SetpointError
from vision_rc.sim.drive import JointDrives, drive_effects, drive_gains
from vision_rc.sim.robot import write_true_urdf
from vision_rc.sim.truth import SimTruth, load_sim_truth
from vision_rc.transforms import invert, transform_from_pos_quat
from vision_rc.wire.status import Mode

if TYPE_CHECKING:
    from vision_rc.sim.renderer import CameraNoise

__all__ = ["CameraFaults", "Cell", "CellTrace", "CellTruth", "SetpointError", "quantise"]

FloatArray = NDArray[np.float64]

#: after a realtime underrun, how far (rad) the first setpoint of a chunk resuming the
#: stream may be from the held one (the rc's re-entry starts exactly there)
RESUME_TOLERANCE_RAD = 1e-9


def quantise(values: list[float], resolution: float) -> list[float]:
    """``np.round(values / resolution) * resolution`` on Python floats, bit for bit (round
    half to even; a zero keeps the sign of its quotient, as ``np.round`` gives it)."""
    copysign = math.copysign
    try:
        return [copysign(round(u), u) * resolution for v in values for u in (v / resolution,)]
    except (ValueError, OverflowError):  # not finite (diverged): as numpy has it
        out: list[float] = (np.round(np.array(values) / resolution) * resolution).tolist()
        return out


class Cell(CellCamera):
    """The simulated cell. ``Cell(config, rng)``; see the module doc for the contract.

    ``truth`` defaults to the file the cell config names; ``mode`` to the config's;
    ``camera_noise`` to an ASUS Xtion-like model (``CameraNoise.xtion()``).
    """

    def __init__(self, config: CellConfig, rng: np.random.Generator, *,
                 truth: SimTruth | None = None, mode: str | None = None,
                 camera_noise: CameraNoise | None = None,
                 camera_faults: CameraFaults | None = None) -> None:
        if not isinstance(rng, np.random.Generator):
            raise ShapeError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
        self.config = config
        self.mode = config.mode if mode is None else mode
        if self.mode not in set(Mode):
            raise ConfigError(f"mode must be 'lockstep' or 'realtime', got {self.mode!r}")
        self.truth_config = truth if truth is not None else load_sim_truth(config.sim_truth)
        # a third child for the fault draws: the first two streams stay as they were
        self._encoder_rng, self._camera_rng, self._fault_rng = rng.spawn(3)
        # a fourth for the robot's own non-repeatable effects (the others stay as they were)
        (self._robot_rng,) = rng.spawn(1)
        self.camera_faults = camera_faults if camera_faults is not None else CameraFaults()
        self.hidden_frames = 0
        self._bumped = False
        self._camera_noise = camera_noise
        self.Ts = config.Ts
        self.Ts_ns = round(config.Ts * 1e9)
        self.model = RobotModel(config.urdf, config.flange_link)  # nominal: names, limits
        self.joint_names = self.model.joint_names
        self.nq = self.model.nq
        self.limits = self.model.limits
        home = config.home if config.home is not None else np.zeros(self.nq)
        self.home = self.model.check_q(home, f"{config.path} [robot] home")
        if not self.model.within_limits(self.home):
            raise ConfigError(f"{config.path} [robot] home {self.home.tolist()} is outside "
                              "the joint limits")
        camera_T_task = load_transform(config.camera_T_task, "camera", "task")
        self._base_T_task = self.truth_config.base_T_camera @ camera_T_task
        self._task_T_base = invert(self._base_T_task)
        self._tmp = Path(tempfile.mkdtemp(prefix="vrc_cell_"))
        self._client = -1
        try:
            self.true_robot = write_true_urdf(
                config.urdf, self._tmp / "true_robot.urdf", config.flange_link,
                self.truth_config.joint_placement, self.truth_config.payload)
            self._connect()
        except BaseException:
            self.close()
            raise
        self.sample = 0
        self.faults: list[str] = []
        #: buffered chunks: (first sample, setpoints, the same as lists of Python floats)
        self._chunks: deque[tuple[int, FloatArray, list[list[float]]]] = deque()
        self._buffer_end = 0
        self._last_setpoint = self.home.copy()
        self._holding = False
        self._camera: Any = None
        self._marker: Any = None
        self._wall_anchor: tuple[float, int] | None = None
        self.reset(self.home)

    # ----------------------------------------------------------------- set-up

    def _connect(self) -> None:
        cid = pb.connect(pb.DIRECT)
        if cid < 0:
            raise FaultError("PyBullet DIRECT client could not be created")
        self._client = cid
        pb.setGravity(0.0, 0.0, -self.truth_config.gravity, physicsClientId=cid)
        pb.setPhysicsEngineParameter(fixedTimeStep=self.Ts, numSubSteps=0,
                                     numSolverIterations=1, physicsClientId=cid)
        body = pb.loadURDF(str(self.true_robot.urdf), useFixedBase=True,
                           flags=pb.URDF_USE_INERTIA_FROM_FILE, physicsClientId=cid)
        if body < 0:
            raise ConfigError(f"PyBullet could not load {self.true_robot.urdf}")
        self._body = body
        by_joint: dict[str, int] = {}
        by_link: dict[str, int] = {}
        for j in range(pb.getNumJoints(body, physicsClientId=cid)):
            info = pb.getJointInfo(body, j, physicsClientId=cid)
            by_joint[info[1].decode()] = j
            by_link[info[12].decode()] = j
        missing = [n for n in self.joint_names if n not in by_joint]
        if missing:
            raise ConfigError(f"true robot has no joints {missing}")
        self._joints = [by_joint[n] for n in self.joint_names]
        if self.config.flange_link not in by_link:
            raise ConfigError(f"true robot has no link {self.config.flange_link!r}")
        self._flange_index = by_link[self.config.flange_link]
        pb.setJointMotorControlArray(body, self._joints, pb.VELOCITY_CONTROL,
                                     forces=[0.0] * self.nq, physicsClientId=cid)
        for link in range(-1, pb.getNumJoints(body, physicsClientId=cid)):
            pb.changeDynamics(body, link, linearDamping=0.0, angularDamping=0.0,
                              jointDamping=0.0, physicsClientId=cid)
        state = pb.getLinkState(body, self._flange_index, computeForwardKinematics=True,
                                physicsClientId=cid)
        self._flange_inertial_T_link = invert(transform_from_pos_quat(state[2], state[3]))
        M = self._mass_matrix(self.home)
        gains = drive_gains(self.truth_config.drive, M, self.limits.effort)
        rep = self.truth_config.repeatability
        effects = None if rep is None else drive_effects(rep, gains)
        self.drives = JointDrives(gains, self.Ts, effects, self._robot_rng)
        self._thermal = self._thermal_link() if rep is not None and rep.thermal_drift_m > 0 \
            else None
        where = f"{self.truth_config.path or 'sim truth'} drive"
        self.transmission_omega_ts = self.drives.check_stability(M, where)

    def _thermal_link(self) -> tuple[int, int]:
        """``(parent, child)`` link indices of the longest link between two joints (the
        one whose thermal growth moves the flange most), at home."""
        cid, body = self._client, self._body
        for j, qj in zip(self._joints, self.home, strict=True):
            pb.resetJointState(body, j, float(qj), 0.0, physicsClientId=cid)
        frames = [np.array(pb.getLinkState(body, j, computeForwardKinematics=True,
                                           physicsClientId=cid)[4]) for j in self._joints]
        lengths = [float(np.linalg.norm(b - a)) for a, b in itertools.pairwise(frames)]
        k = int(np.argmax(lengths))
        return self._joints[k], self._joints[k + 1]

    def thermal_shift(self) -> FloatArray:
        """How far (m, base frame) the thermal growth of the longest link has moved the
        flange at the current sample (zeros without thermal drift)."""
        rep = self.truth_config.repeatability
        if self._thermal is None or rep is None:
            return np.zeros(3)
        growth = rep.thermal_drift_m * -np.expm1(-self.sample * self.Ts / rep.thermal_time_s)
        a, b = (np.array(pb.getLinkState(self._body, link, computeForwardKinematics=True,
                                         physicsClientId=self._client)[4])
                for link in self._thermal)
        axis = b - a
        shift: FloatArray = growth * axis / np.linalg.norm(axis)
        return shift

    def _mass_matrix(self, q: FloatArray) -> FloatArray:
        return np.array(pb.calculateMassMatrix(self._body, [float(x) for x in q],
                                               physicsClientId=self._client))

    def _gravity_torque(self, q: FloatArray) -> FloatArray:
        zeros = [0.0] * self.nq
        return np.array(pb.calculateInverseDynamics(self._body, [float(x) for x in q], zeros,
                                                    zeros, physicsClientId=self._client))

    def reset(self, q_hold: ArrayLike | None = None, sample: int | None = None) -> None:
        """Put the robot at rest in static equilibrium holding ``q_hold`` (default home).

        Clears the setpoint buffer; ``sample`` (default: unchanged) restarts the clock.
        """
        r = self.home if q_hold is None else self.model.check_q(q_hold, "q_hold")
        self._check_positions(r[None, :], self.sample if sample is None else sample)
        g = self.drives.gains
        q = r.copy()
        backlash = self.drives.effects is not None and self.drives.effects.backlash_half > 0
        for _ in range(50):  # q = r - g(q) (1/Kp + 1/K): a contraction for a stiff drive
            grav = self._gravity_torque(q)
            soft = 0.0 if np.any(g.ki > 0) else 1.0 / g.kp
            if backlash:  # the gear is softer inside its dead band
                q_new = r - grav * soft - self.drives.deflection(grav)
            else:
                q_new = r - grav * (soft + 1.0 / g.stiffness)
            if np.max(np.abs(q_new - q)) < 1e-13:
                q = q_new
                break
            q = q_new
        grav = self._gravity_torque(q)
        for j, qj in zip(self._joints, q, strict=True):
            pb.resetJointState(self._body, j, float(qj), 0.0, physicsClientId=self._client)
        self.drives.hold(r, q, grav)
        if sample is not None:
            if sample < 0:
                raise ShapeError(f"sample must be >= 0, got {sample}")
            self.sample = int(sample)
        self._chunks.clear()
        self._buffer_end = self.sample
        self._last_setpoint = r.copy()
        self._holding = False
        self._wall_anchor = None
        self._reading = self._encode(self.drives.theta_list)

    # ----------------------------------------------------------------- setpoints

    @property
    def next_setpoint_sample(self) -> int:
        """The sample the next chunk must start at."""
        return max(self._buffer_end, self.sample)

    @property
    def buffer_end(self) -> int:
        """First sample of the stream without a setpoint (in realtime the clock may have
        passed it: the robot then holds the setpoint of ``buffer_end - 1``)."""
        return self._buffer_end

    @property
    def holding(self) -> bool:
        """Whether the robot holds its last setpoint after an underrun (realtime)."""
        return self._holding

    @property
    def held_setpoint(self) -> FloatArray:
        """The last setpoint applied (what the robot holds after an underrun)."""
        return self._last_setpoint.copy()

    @property
    def buffered_until(self) -> int:
        """First sample without a setpoint (``== sample`` when the buffer is empty)."""
        return max(self._buffer_end, self.sample)

    def _check_positions(self, chunk: FloatArray, start: int) -> None:
        lo, hi = self.limits.lower, self.limits.upper
        bad = (chunk < lo) | (chunk > hi)
        if bad.any():
            i, j = (int(x) for x in np.argwhere(bad)[0])
            limit = lo[j] if chunk[i, j] < lo[j] else hi[j]
            raise SetpointError(
                f"setpoint refused: joint {self.joint_names[j]!r} at sample {start + i} is "
                f"{chunk[i, j]:.6g} rad, beyond its position limit {limit:.6g} rad "
                f"(range [{lo[j]:.6g}, {hi[j]:.6g}])")

    def push_setpoints(self, start_sample: int, q_chunk: ArrayLike) -> None:
        """Buffer ``q_chunk`` (``(k, nq)`` rad) for samples ``start_sample ...``.

        The chunk must start at :attr:`next_setpoint_sample`. Refused as a whole, with
        the reason, if any setpoint is outside its position limit or needs a joint
        velocity above its limit (from the previous setpoint, buffered or applied).
        After a realtime underrun the robot holds its last setpoint and the path has
        moved on without it: a chunk that resumes the stream must start at the held
        setpoint (within :data:`RESUME_TOLERANCE_RAD`) -- a re-entry that brings the
        robot back to the path -- and one that would jump onto the path is refused.
        """
        chunk = np.array(q_chunk, dtype=float)
        if chunk.ndim != 2 or chunk.shape[1] != self.nq or chunk.shape[0] == 0:
            raise SetpointError(f"setpoint chunk must have shape (k >= 1, {self.nq}), got "
                                f"{chunk.shape}")
        if not np.all(np.isfinite(chunk)):
            i, j = (int(x) for x in np.argwhere(~np.isfinite(chunk))[0])
            raise SetpointError(f"setpoint refused: joint {self.joint_names[j]!r} at sample "
                                f"{start_sample + i} is {chunk[i, j]} (not finite)")
        expected = self.next_setpoint_sample
        if start_sample != expected:
            raise SetpointError(f"setpoint chunk starts at sample {start_sample}; expected "
                                f"{expected} (chunks are contiguous and never rewrite the past "
                                "or skip ahead)")
        self._check_positions(chunk, start_sample)
        if self._holding:
            jump = np.abs(chunk[0] - self._last_setpoint)
            if np.max(jump) > RESUME_TOLERANCE_RAD:
                j = int(np.argmax(jump))
                raise SetpointError(
                    f"setpoint refused: after the underrun the robot holds its last setpoint; "
                    f"this chunk starts {jump[j]:.6g} rad away from it on joint "
                    f"{self.joint_names[j]!r} at sample {start_sample} (a chunk resuming the "
                    "stream must start at the held setpoint and ramp back to the path)")
        previous = self._chunks[-1][1][-1] if self._chunks else self._last_setpoint
        speed = np.abs(np.diff(np.vstack([previous, chunk]), axis=0)) / self.Ts
        vmax = self.limits.velocity
        bad = speed > vmax * (1.0 + 1e-9)
        if bad.any():
            i, j = (int(x) for x in np.argwhere(bad)[0])
            raise SetpointError(
                f"setpoint refused: joint {self.joint_names[j]!r} at sample {start_sample + i} "
                f"would move at {speed[i, j]:.6g} rad/s, beyond its velocity limit "
                f"{vmax[j]:.6g} rad/s")
        chunk.setflags(write=False)
        self._chunks.append((start_sample, chunk, chunk.tolist()))
        self._buffer_end = start_sample + len(chunk)
        self._holding = False

    def move_chunk(self, q_target: ArrayLike, speed_scale: float = 0.25) -> FloatArray:
        """Setpoints of a smooth (cosine) move from the last setpoint to ``q_target``.

        The duration makes the fastest joint peak at ``speed_scale`` times its velocity
        limit; push the result at :attr:`next_setpoint_sample` (e.g. the lead-in from
        home to where a reference starts).
        """
        target = self.model.check_q(q_target, "q_target")
        self._check_positions(target[None, :], self.next_setpoint_sample)
        if not 0 < speed_scale <= 1:
            raise ShapeError(f"speed_scale must be in (0, 1], got {speed_scale!r}")
        start = self._chunks[-1][1][-1] if self._chunks else self._last_setpoint
        delta = target - start
        # a cosine ramp of duration D peaks at pi/2 * |delta| / D
        duration = float(np.max(0.5 * np.pi * np.abs(delta)
                                / (speed_scale * self.limits.velocity)))
        samples = max(1, int(np.ceil(duration / self.Ts)))
        s = 0.5 - 0.5 * np.cos(np.pi * np.arange(1, samples + 1) / samples)
        return np.asarray(start + s[:, None] * delta, dtype=float)

    # ----------------------------------------------------------------- running

    def _encode(self, theta: list[float]) -> list[float]:
        """The encoder readings of motor positions ``theta`` (Python floats): noise, then
        the quantisation (:func:`quantise`)."""
        enc = self.config.encoder
        y = theta
        if enc.noise_rad > 0:
            noise = self._encoder_rng.normal(0.0, enc.noise_rad, size=self.nq).tolist()
            y = [v + n for v, n in zip(y, noise, strict=True)]
        if enc.resolution_rad > 0:
            return quantise(y, enc.resolution_rad)
        return list(y)

    def step(self) -> None:
        """Advance one sample (see :meth:`run`)."""
        self.run(self.sample + 1)

    def run(self, until_sample: int, *, record: bool = False) -> CellTrace | None:
        """Advance to ``until_sample`` (or, in lockstep, to the end of the buffer).

        Lockstep: stops at :attr:`buffered_until` if that comes first; ``FaultError`` if
        asked to move with an empty buffer. Realtime: paced by the wall clock from the
        first call; an underrun holds the last setpoint for that sample, records the
        fault and raises ``FaultError`` after the sample. ``record=True`` returns a
        :class:`CellTrace` of the samples run.
        """
        start = self.sample
        if until_sample < start:
            raise ShapeError(f"until_sample {until_sample} is before the current sample {start}")
        realtime = self.mode == Mode.REALTIME
        if not realtime:
            if until_sample > start and self.buffered_until == start:
                raise FaultError(f"lockstep: no setpoint for sample {start}; push setpoints "
                                 "before running")
            until_sample = min(until_sample, self.buffered_until)
        count = until_sample - start
        trace_enc = np.empty((count, self.nq)) if record else None
        trace_q = np.empty((count, self.nq)) if record else None
        trace_r = np.empty((count, self.nq)) if record else None
        if realtime and self._wall_anchor is None:
            self._wall_anchor = (time.perf_counter(), start)
        body, joints, cid = self._body, self._joints, self._client
        drives = self.drives
        get_states, set_control, step_sim = (pb.getJointStates, pb.setJointMotorControlArray,
                                             pb.stepSimulation)
        torque_mode = pb.TORQUE_CONTROL
        chunks = self._chunks
        underrun: str | None = None
        encode, advance = self._encode, drives.advance
        for i in range(count):
            k = start + i
            while chunks and k >= chunks[0][0] + len(chunks[0][1]):
                chunks.popleft()
            if chunks and k >= chunks[0][0]:
                first, rows, lists = chunks[0]
                self._last_setpoint = rows[k - first]
                setpoint = lists[k - first]
            else:  # realtime underrun: hold position
                setpoint = self._last_setpoint.tolist()
                self._holding = True
                underrun = (f"setpoint underrun at sample {k}: holding the last setpoint "
                            f"(buffer ended at sample {self._buffer_end})")
            # each joint's (position, velocity, reaction forces, applied torque)
            q, qd, _, _ = zip(*get_states(body, joints, physicsClientId=cid), strict=True)
            reading = self._reading
            if record:
                trace_enc[i] = reading  # type: ignore[index]
                trace_q[i] = q  # type: ignore[index]
                trace_r[i] = setpoint  # type: ignore[index]
            tau = advance(setpoint, reading, q, qd)
            set_control(body, joints, torque_mode, forces=tau, physicsClientId=cid)
            step_sim(physicsClientId=cid)
            self.sample = k + 1
            self._reading = encode(drives.theta_list)
            if realtime:
                assert self._wall_anchor is not None
                t0, s0 = self._wall_anchor
                delay = t0 + (self.sample - s0) * self.Ts - time.perf_counter()
                if delay > 0:
                    time.sleep(delay)
            if underrun is not None:
                self.faults.append(underrun)
                raise FaultError(underrun)
        if not all(map(math.isfinite, drives.theta_list)):
            raise FaultError(f"the simulation diverged by sample {self.sample}")
        if not record:
            return None
        assert trace_enc is not None and trace_q is not None and trace_r is not None
        return CellTrace(start, trace_enc, trace_q, trace_r)

    # ----------------------------------------------------------------- measuring

    def encoders(self) -> FloatArray:
        """Motor-side joint positions at the current sample (what the encoders read)."""
        return np.array(self._reading)

    def link_positions(self) -> FloatArray:
        """True link-side joint angles at the current sample (truth, for scoring)."""
        states = pb.getJointStates(self._body, self._joints, physicsClientId=self._client)
        return np.array([s[0] for s in states])

    def motor_torques(self) -> FloatArray:
        """The drive torques applied during the last sample (N m)."""
        return self.drives.motor_torque.copy()

    def base_T_flange(self) -> FloatArray:
        """True flange pose in the (true) base frame, full float64 precision (with the
        thermal growth of the longest link)."""
        state = pb.getLinkState(self._body, self._flange_index, computeForwardKinematics=True,
                                physicsClientId=self._client)
        pose: FloatArray = (transform_from_pos_quat(state[0], state[1])
                            @ self._flange_inertial_T_link)
        if self._thermal is not None:
            pose[:3, 3] += self.thermal_shift()
        return pose

    def truth(self) -> CellTruth:
        """The true flange and marker poses in the task frame at the current sample."""
        base_T_flange = self.base_T_flange()
        task_T_flange = self._task_T_base @ base_T_flange
        return CellTruth(
            sample=self.sample, stamp_ns=self.sample * self.Ts_ns,
            link_positions=self.link_positions(), base_T_flange=base_T_flange,
            task_T_flange=task_T_flange,
            task_T_marker=task_T_flange @ self.truth_config.flange_T_marker)

    @property
    def stamp_ns(self) -> int:
        return self.sample * self.Ts_ns

    # ----------------------------------------------------------------- teardown

    def close(self) -> None:
        if self._client >= 0:
            pb.disconnect(physicsClientId=self._client)
            self._client = -1
        shutil.rmtree(self._tmp, ignore_errors=True)

    def __enter__(self) -> Cell:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
