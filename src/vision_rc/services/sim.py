"""The ``sim`` service: the simulated cell (:class:`vision_rc.sim.cell.Cell`) on zenoh.

Reads ``robot/setpoints`` chunks; writes ``camera/rgb``, ``camera/depth``,
``camera/info``, ``robot/joint_states``, ``tf``, ``scene``, ``sim/status`` and the
scoring data ``truth/marker_pose`` and ``truth/error`` (the rc never reads those).

The arm is drawn for Foxglove's 3-D panel (:mod:`vision_rc.kinematics.urdf_scene`): with
every joint state, ``tf`` carries the cell's frames (task -> camera -> base, flange ->
marker) and every link of the nominal URDF from the reported joint positions through the
nominal model (base -> root link -> ... -> flange link -> flange); once at the start,
``scene`` carries one entity per link with its URDF visuals (boxes, cylinders, spheres,
meshes embedded), lifetime 0. ``camera/info`` carries the stamp of the frame it goes
with (rgb, depth, info per frame, the camera service's order).

With the launch file's ``[sim] camera = false`` the sim renders no frame and publishes
no ``camera/*`` (a camera service, ``vision-rc service camera``, is the cell's camera);
joint states, ``tf`` and the truth go on at the same instants.

Lockstep (default): the cell runs exactly as far as its setpoints go and then waits for
the next chunk, so the run is a function of the setpoints and the seed. Realtime: the
cell is paced by the wall clock; an underrun holds the last setpoint, is counted and
reported as a fault in ``sim/status`` (the run goes on).

A chunk is refused as a whole, with a counted reason, if it does not decode, has the
wrong sample period, starts after the next sample the cell needs (a gap), or breaks a
joint limit -- whoever sent it. A chunk wholly behind that sample (a resend after the sim
was away, or a late one) is dropped and counted as ``repeated_or_late``; one that
overlaps it is taken from that sample on, so an rc that resends its recent chunks
resynchronises the stream. Before all that, given the run secret (``--secret-file``), the
sim executes only the chunks of its own rc: one unsigned, from another run, forged or
replayed is refused and counted as ``unsigned``, ``other_run``, ``auth`` or ``replayed``
(:mod:`vision_rc.wire.auth`, docs/robot-adapter.md "Authentication").

Truth: every ``stride`` samples (a divisor of N near 10 ms) the true marker pose in the
task frame is compared with the desired path (the periodic interpolating B-spline of
the task via-points, sample ``i N`` = via-point ``i``); at each via-point instant the
6-D true error is kept and, at the end of the knot span, ``truth/error`` carries it with
the largest path error over the span.

Fault injection (the launch file's ``[faults]``, off by default): a share of the frames
without the marker and a camera bump at a given time, both done by the cell
(:class:`~vision_rc.sim.cell.CameraFaults`), so the tracker sees them as it would see a
real occlusion or a knocked camera; the bump is logged and said in ``sim/status``.

Frames are rendered here (not through the cell's frame sink) at every via-point instant
and every ``1 / camera_rate_hz``, so the time of physics, rendering, encoding and
scoring can be told apart (logged at exit). Joint states and ``tf`` go with every frame;
with a free-running camera slower than the adapter contract's 10 Hz
(``MIN_JOINT_STATE_RATE_HZ``, e.g. the 2 Hz of ``services/cell.toml``) also every
100 ms of sim time between the frames, without one. With ``[tracker] via_window_ms``
set, the frames of each via-point's window come too: every ``1 / [sim]
via_frame_rate_hz`` (30 Hz by default) from the instant out to the window's edges
(:mod:`vision_rc.config.via_window`), untagged, as a real camera's frames would be.

While it waits for setpoints the sim repeats its status every
:data:`STATUS_HEARTBEAT_S` with the message ``"waiting for setpoints"`` and where its
buffer ends: a status or a chunk lost in transport (zenoh loses some while a peer's
link is cut, tests/faults/test_netns.py) then cannot leave the rc and the sim waiting
for each other -- the rc resends what the sim does not have.
"""

from __future__ import annotations

import argparse
import logging
import threading
import time
from collections import Counter, defaultdict
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from vision_rc.adapters.contract import MIN_JOINT_STATE_RATE_HZ
from vision_rc.config.launch import LaunchFile
from vision_rc.config.via_window import via_frame_period_samples, via_window_ns
from vision_rc.core.bspline import periodic_control_points, sample_periodic
from vision_rc.errors import DecodeError, FaultError
from vision_rc.kinematics.urdf_scene import RobotScene
from vision_rc.services.base import (
    add_secret_arguments,
    base_parser,
    run_secret,
    serve,
    wait_for_consumers,
)
from vision_rc.task.path import Task
from vision_rc.task.schedule import Schedule
from vision_rc.task.via_frames import WindowFrames
from vision_rc.transforms import invert, pose_error
from vision_rc.wire import messages as msg
from vision_rc.wire.auth import AUTH_DETAIL, ChunkVerifier, RunSecret
from vision_rc.wire.status import Health, Mode
from vision_rc.wire.transport import Transport

if TYPE_CHECKING:  # pybullet is imported when the cell is made, not here
    from vision_rc.sim.cell import CameraFaults, Cell
    from vision_rc.vision.frames import RGBDFrame

__all__ = ["SimService", "desired_task_path", "largest_angle", "main", "run"]

log = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]


def desired_task_path(task: Task, degree: int, N: int) -> FloatArray:
    """One period of the desired marker positions in the task frame, ``(n N, 3)``."""
    positions = task.task_T_marker[:, :3, 3]
    return sample_periodic(periodic_control_points(positions, degree), degree, N)


def largest_angle(rotations: Sequence[FloatArray], floor: float = 0.0) -> float:
    """``max(floor, |rotvec(R)|, ...)`` over the rotation matrices ``rotations``, taken in
    order as a running ``max``; their rotation vectors come from one scipy call, each
    the same as on its own (scipy's cost is mostly per call)."""
    largest = floor
    if len(rotations):
        for rotvec in Rotation.from_matrix(np.array(rotations)).as_rotvec():
            largest = max(largest, float(np.linalg.norm(rotvec)))
    return largest


#: while it waits for setpoints (lockstep) the sim repeats its status this often (s)
STATUS_HEARTBEAT_S = 0.5


def _stride(N: int, target: int = 10) -> int:
    return max(d for d in range(1, min(N, target) + 1) if N % d == 0)


class SimService:
    """The sim's logic between a :class:`Cell` and a transport (no zenoh in here)."""

    def __init__(self, launch: LaunchFile, transport: Transport, cell: Cell) -> None:
        self.launch = launch
        self.cell = cell
        self.schedule: Schedule = launch.schedule
        self.task = launch.task()
        cfg = launch.cell_config
        self.path = desired_task_path(self.task, cfg.degree, cfg.N)
        self.R_desired = self.task.task_T_marker[0, :3, :3]
        self.stride = _stride(cfg.N)
        period = (round(1.0 / (launch.truth_rate_hz * cfg.Ts)) if launch.truth_rate_hz > 0
                  else 0)
        self.truth_period = (max(self.stride, period // self.stride * self.stride)
                             if period else 0)
        #: False: the cell's camera is a camera service; the sim renders no frame
        self.camera = launch.sim_camera
        names = ((msg.CAMERA_RGB, msg.CAMERA_DEPTH, msg.CAMERA_INFO) if self.camera else ()) + (
            msg.ROBOT_JOINT_STATES, msg.TF, msg.SCENE, msg.SIM_STATUS, msg.TRUTH_MARKER_POSE,
            msg.TRUTH_ERROR)
        self.pub = {name: transport.publisher(name) for name in names}
        self.refused: Counter[str] = Counter()
        self.underruns = 0
        self.health = Health.OK
        self._span: tuple[int, int, FloatArray, float, float] | None = None
        #: the span's ``R_desired @ R_true.T`` so far; their angles are taken at its close,
        #: in one call (scipy's per-call cost is most of a single rotation's)
        self._span_rotations: list[FloatArray] = []
        self._last_truth_sample = -1
        self._static_tf = self._static_transforms()
        self.robot = RobotScene(cell.model)
        for skipped in self.robot.skipped:
            log.warning("%s", skipped)
        rate = cfg.camera_rate_hz
        self.frame_period = round(1.0 / (rate * cfg.Ts)) if rate > 0 else 0
        #: a free-running camera slower than the contract's MIN_JOINT_STATE_RATE_HZ: joint
        #: states and tf also every this many samples, without a frame (0: only with the
        #: frames, as with a faster camera or none, ``camera_rate_hz = 0``)
        state_period = max(1, int(1.0 / (MIN_JOINT_STATE_RATE_HZ * cfg.Ts) + 1e-9))
        self.state_period = state_period if self.frame_period > state_period else 0
        #: the frames of each via-point's window (``[tracker] via_window_ms``), if any
        period = via_frame_period_samples(launch)
        reach = via_window_ns(launch) // self.schedule.Ts_ns // period * period
        self.window_frames = WindowFrames(self.schedule, reach, period) if reach else None
        self._last_frame_sample = -1
        self.timing: defaultdict[str, float] = defaultdict(float)
        self.frames = 0

    # ---------------------------------------------------------------- publishing

    def _camera_info(self, stamp_ns: int) -> bytes:
        intr = self.cell.camera_intrinsics
        return msg.CameraInfo(stamp_ns, intr.width, intr.height, intr.camera_matrix,
                              intr.dist_coeffs).encode()

    def _static_transforms(self) -> tuple[msg.Transform, ...]:
        """The TF tree the system believes: task -> camera -> base; flange -> marker (the
        links between base and flange come with every joint state, :meth:`_publish_state`)."""
        t = self.task
        return (msg.Transform("task", "camera", invert(t.camera_T_task)),
                msg.Transform("camera", "base", invert(t.base_T_camera)),
                msg.Transform("flange", "marker", t.flange_T_marker))

    def publish_start(self) -> None:
        """The TF tree at the start (the arm where its encoders are), the via-points and
        the path, then the robot's geometry (a second ``scene`` message)."""
        self.pub[msg.TF].put(msg.Transforms(0, (
            *self._static_tf, *self.robot.transforms(self.cell.encoders()))).encode())
        loop = self.path[:: max(1, self.launch.cell_config.N // 10)]
        scene = msg.Scene(0, (
            msg.SceneEntity("via/task", "task", "spheres", self.task.task_T_marker[:, :3, 3]),
            msg.SceneEntity("path/desired", "task", "line", loop)))
        self.pub[msg.SCENE].put(scene.encode())
        self.pub[msg.SCENE].put(self.robot.scene(0).encode())

    def _on_frame(self, frame: RGBDFrame) -> None:
        stamp = int(frame.stamp_ns)
        self.pub[msg.CAMERA_RGB].put(msg.RgbImage(stamp, frame.rgb).encode())
        if frame.depth is not None:
            depth = np.asarray(frame.depth, dtype=np.float32)
            self.pub[msg.CAMERA_DEPTH].put(msg.DepthImage(stamp, depth).encode())
        self.pub[msg.CAMERA_INFO].put(self._camera_info(stamp))
        self._publish_state(stamp)

    def _publish_state(self, stamp: int) -> None:
        """The joint states and the TF tree at ``stamp``: every link through the nominal
        model at the encoders (what the robot believes)."""
        cell = self.cell
        encoders = cell.encoders()
        self.pub[msg.ROBOT_JOINT_STATES].put(msg.JointStates(
            stamp, tuple(cell.joint_names), encoders, np.zeros_like(encoders)).encode())
        self.pub[msg.TF].put(msg.Transforms(stamp, (
            *self._static_tf, *self.robot.transforms(encoders))).encode())

    def publish_status(self, message: str = "") -> None:
        cell = self.cell
        self.pub[msg.SIM_STATUS].put(msg.SimStatus(
            cell.stamp_ns, cell.sample, cell.sample // self.schedule.N, self.health,
            self.underruns, dict(self.refused), message, cell.buffer_end).encode())

    # ---------------------------------------------------------------- setpoints

    #: checks each chunk's tag, run id and sequence number (contract v2); None: --insecure
    verifier: ChunkVerifier | None = None

    def accept(self, payload: bytes) -> bool:
        """Buffer one chunk; False (and a counted reason) if it is refused.

        With a :attr:`verifier` a chunk that is unsigned, from another run, forged or
        replayed is refused before its setpoints are looked at (:class:`AuthFailure`).
        """
        from vision_rc.sim.cell import SetpointError

        try:
            chunk = msg.SetpointChunk.decode(payload)
        except DecodeError as exc:
            return self._refuse("decode", str(exc))
        if self.verifier is not None:
            failure = self.verifier.check(payload, chunk)
            if failure is not None:
                return self._refuse(failure, f"chunk at sample {chunk.start_sample}, seq "
                                    f"{chunk.seq}: {AUTH_DETAIL[failure]}")
        if chunk.sample_period_ns != self.cell.Ts_ns:
            return self._refuse("sample_period", f"chunk sample period {chunk.sample_period_ns}"
                                f" ns; the cell runs at {self.cell.Ts_ns} ns")
        expected = self.cell.next_setpoint_sample
        start, positions = chunk.start_sample, chunk.positions
        if start + len(positions) <= expected:
            # wholly in the past: a resend after a gap (normal), or a late chunk
            self.refused["repeated_or_late"] += 1
            log.debug("chunk %d..%d is behind sample %d: dropped", start,
                      start + len(positions), expected)
            return False
        if start < expected:  # overlaps: its tail continues the buffer
            positions = positions[expected - start:]
            start = expected
        if start != expected:
            return self._refuse("discontinuous", f"chunk starts at {chunk.start_sample}; "
                                f"expected {expected}")
        try:
            self.cell.push_setpoints(start, positions)
        except SetpointError as exc:
            return self._refuse("limits", str(exc))
        if self.health == Health.UNDERRUN:
            log.info("setpoints again after %d underrun samples", self.underruns)
            self.health = Health.OK
        return True

    def _refuse(self, reason: str, detail: str) -> bool:
        self.refused[reason] += 1
        log.warning("setpoint chunk refused (%s): %s", reason, detail)
        return False

    # ---------------------------------------------------------------- running

    def _next_event(self, k: int) -> int:
        """The next sample >= k where the sim stops: a stride, frame or via instant."""
        events = [(k // self.stride + 1) * self.stride if k % self.stride else k]
        if self.frame_period:
            events.append(-(-k // self.frame_period) * self.frame_period)
        if self.state_period:
            events.append(-(-k // self.state_period) * self.state_period)
        N = self.schedule.N
        events.append(-(-k // N) * N)
        if self.window_frames is not None:
            events.append(self.window_frames.next_due(k))
        return min(events)

    def advance(self, until: int) -> None:
        """Run the cell to ``until`` (lockstep: as far as the buffer goes), rendering the
        frames and scoring the truth on the way."""
        cell = self.cell
        clock = time.perf_counter
        while True:
            self._events()
            if cell.sample >= until:
                break
            target = min(until, self._next_event(cell.sample + 1))
            t0 = clock()
            try:
                cell.run(target)
            except FaultError as exc:
                if cell.mode != Mode.REALTIME:
                    raise
                self.underruns += 1
                if self.health != Health.UNDERRUN:  # the first of a streak; the rest counted
                    log.warning("%s", exc)
                self.health = Health.UNDERRUN
            self.timing["physics"] += clock() - t0
            if cell.mode == Mode.LOCKSTEP and cell.sample < target:
                break  # the buffer ended
        self._events()

    def _events(self) -> None:
        cell = self.cell
        k = cell.sample
        clock = time.perf_counter
        if k != self._last_frame_sample:
            tag = self.schedule.via_at(k)
            free = ((self.frame_period and k % self.frame_period == 0)
                    or (self.window_frames is not None and self.window_frames.due(k)))
            if tag is None and not free and self.state_period and k % self.state_period == 0:
                free, render = True, False  # a joint state only: no frame due here
            else:
                render = self.camera
            if (tag is not None or free) and not render:
                self._last_frame_sample = k
                t0 = clock()
                # the camera is a camera service, or no frame is due at a joint state's instant
                self._publish_state(int(cell.stamp_ns))
                self.timing["encode+publish"] += clock() - t0
            elif tag is not None or free:
                self._last_frame_sample = k
                t0 = clock()
                faults = len(cell.faults)
                frame = cell.render(*(tag if tag is not None else (None, None)))
                t1 = clock()
                for fault in cell.faults[faults:]:
                    log.warning("%s", fault)
                    self.publish_status(fault)
                self._on_frame(frame)
                self.timing["render"] += t1 - t0
                self.timing["encode+publish"] += clock() - t1
                self.frames += 1
        t0 = clock()
        self._score()
        self.timing["truth"] += clock() - t0

    def _score(self) -> None:
        cell = self.cell
        k = cell.sample
        if k == self._last_truth_sample or k % self.stride:
            return
        self._last_truth_sample = k
        idx = self.schedule.path_index(k)
        publish_pose = self.truth_period and k % self.truth_period == 0
        tag = self.schedule.via_at(k)
        if idx is None and not publish_pose:
            return
        truth = cell.truth()
        task_T_marker = truth.task_T_marker
        if publish_pose:
            self.pub[msg.TRUTH_MARKER_POSE].put(
                msg.PoseStamped(truth.stamp_ns, "task", task_T_marker).encode())
        if idx is None:
            return
        if tag is not None:
            self._close_span()
            cycle, via = tag
            error = pose_error(self.task.task_T_marker[via], task_T_marker)
            self._span = (cycle, via, error, 0.0, 0.0)
        if self._span is not None:
            pos = float(np.linalg.norm(self.path[idx] - task_T_marker[:3, 3]))
            self._span_rotations.append(self.R_desired @ task_T_marker[:3, :3].T)
            c, v, e, pmax, rmax = self._span
            self._span = (c, v, e, max(pmax, pos), rmax)

    def _close_span(self) -> None:
        if self._span is None:
            return
        cycle, via, error, pmax, rmax = self._span
        rmax = largest_angle(self._span_rotations, rmax)
        self._span_rotations = []
        stamp = self.schedule.via_sample(cycle, via) * self.schedule.Ts_ns
        self.pub[msg.TRUTH_ERROR].put(
            msg.TruthError(stamp, cycle, via, error, pmax, rmax).encode())
        self._span = None


def camera_faults(launch: LaunchFile) -> CameraFaults:
    """The cell's :class:`~vision_rc.sim.cell.CameraFaults` from ``[faults]``."""
    from vision_rc.sim.cell import CameraFaults

    f = launch.faults
    at = None if f.camera_bump_at_s is None else round(f.camera_bump_at_s
                                                       / launch.cell_config.Ts)
    bump = np.eye(4)
    bump[:3, :3] = Rotation.from_rotvec(f.camera_bump_rad).as_matrix()
    bump[:3, 3] = f.camera_bump_m
    return CameraFaults(f.marker_hidden_share, at, bump)


def run(launch: LaunchFile, transport: Transport, stop: threading.Event, *,
        secret: RunSecret | None = None) -> int:
    """The service loop; with ``secret`` only chunks signed under it are executed
    (None: every well-formed chunk, as ``--insecure`` and the in-memory cell do)."""
    from vision_rc.sim.cell import Cell

    cfg = launch.cell_config
    faults = camera_faults(launch)
    if launch.faults.marker_hidden_share > 0 or faults.bump_at_sample is not None:
        log.warning("fault injection: marker hidden in %.0f %% of the frames, camera bump %s",
                    100 * faults.marker_hidden_share,
                    "none" if faults.bump_at_sample is None else
                    f"at sample {faults.bump_at_sample}: {launch.faults.camera_bump_m} m, "
                    f"{launch.faults.camera_bump_rad} rad")
    with Cell(cfg, np.random.default_rng(launch.seed), mode=cfg.mode,
              camera_faults=faults) as cell:
        sim = SimService(launch, transport, cell)
        sim.verifier = ChunkVerifier(secret) if secret is not None else None
        setpoints = transport.subscribe(msg.ROBOT_SETPOINTS)
        transport.declare_alive("sim")
        waited = [sim.pub[msg.CAMERA_RGB]] if sim.camera else []
        if wait_for_consumers("sim", launch, transport, stop,
                              [*waited, sim.pub[msg.TRUTH_ERROR]]) is None:
            return 0
        sim.publish_start()
        log.info("sim ready: %s, N = %d, stride %d samples", cfg.mode, cfg.N, sim.stride)
        realtime = cfg.mode == Mode.REALTIME
        last_status = time.monotonic()
        while not stop.is_set():
            if cell.buffered_until > cell.sample:
                payload = setpoints.try_recv()  # never wait while there is work
            else:
                payload = setpoints.recv(timeout=0.01 if realtime else 0.2)
            got = False
            while payload is not None:
                got = sim.accept(payload) or got
                payload = setpoints.try_recv()
            if realtime:
                if cell.sample > 0 or cell.buffered_until > 0:
                    knot = cell.sample // sim.schedule.N
                    sim.advance(cell.sample + sim.stride)
                    if cell.sample // sim.schedule.N != knot:
                        sim.publish_status()
            elif cell.buffered_until > cell.sample:
                # a knot at a time, so a stop request never waits for a long buffer
                sim.advance(min(cell.buffered_until, cell.sample + sim.schedule.N))
                sim.publish_status()
                last_status = time.monotonic()
            elif got:
                sim.publish_status()
                last_status = time.monotonic()
            elif time.monotonic() - last_status > STATUS_HEARTBEAT_S:
                # waiting for setpoints: say again where the cell is and that it waits, so
                # neither a lost status nor a lost chunk leaves the rc and the sim waiting
                # for each other (the rc resends what the sim does not have)
                sim.publish_status(msg.SIM_WAITING)
                last_status = time.monotonic()
        sim.publish_status("stopped")
        if cell.hidden_frames:
            log.info("fault injection: the marker was hidden in %d of %d frames",
                     cell.hidden_frames, sim.frames)
        t = sim.timing
        log.info("timing: physics %.2f s for %d samples (%.1f us/sample), render %.2f s for %d "
                 "frames (%.1f ms/frame), encode+publish %.2f s, truth %.2f s; process CPU "
                 "%.2f s", t["physics"], cell.sample, 1e6 * t["physics"] / max(1, cell.sample),
                 t["render"], sim.frames, 1e3 * t["render"] / max(1, sim.frames),
                 t["encode+publish"], t["truth"], time.process_time())
    return 0


def _options(args: argparse.Namespace) -> dict[str, Any]:
    return {"secret": run_secret(args, "sim")}


def main(argv: Sequence[str] | None = None) -> int:
    parser = base_parser("sim", __doc__.splitlines()[0])
    add_secret_arguments(parser)
    return serve("sim", argv, parser, run, _options)

