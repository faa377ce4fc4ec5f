"""The ``tracker`` service: RGB-D frames in, marker poses and via-point errors out.

Wraps :class:`vision_rc.vision.tracker.Tracker` (ArUco + depth, the calib/ beliefs).
Reads ``camera/rgb`` and ``camera/depth`` (paired by time stamp); writes
``tracker/pose`` (accepted poses, base frame) and ``tracker/error`` (one per via-point
frame: the 6-D error, or a refusal with its reason -- the rc leaves refusals out).

Via-point frames go through a FIFO and every one is measured, by a tracker of their
own, in order: their errors are a function of the frames alone, run after run. Which
frames those are the :class:`~vision_rc.task.via_frames.ViaFrameSelector` decides from
the stamps through the :class:`~vision_rc.task.schedule.Schedule`: the sim's frames at
the via-point instants, and for a free-running camera the frame nearest each instant
within ``[tracker] via_tolerance_ms`` of the launch file (default: half the camera's
frame period, measured from the stamps). A frame off the instant is measured against the
desired path at its own instant (:class:`~vision_rc.task.desired.DesiredPath`, the
periodic B-spline through the via-points), and its error is that via-point's error,
stamped with the via-point's instant (docs/architecture.md §4). With ``[tracker]
via_window_ms`` every frame within that of the instant is measured
(:class:`~vision_rc.task.via_frames.ViaFrameWindow`) and their errors are fused into the
via-point's one (:func:`~vision_rc.task.via_frames.fuse_window`), published when the window
is closed; refused frames are left out, and so are accepted ones far from the rest of
the window (:data:`WINDOW_SPREAD_M`, :data:`WINDOW_SPREAD_RAD` from a robust line through
them); a window without a frame left is a refusal (the most frequent reason, or
``window_disagrees``). Free-running frames go
through a ring of one (only the latest is measured, by a second tracker) and feed
``tracker/pose`` for display.

Fault injection (a test knob, off by default: the launch file's ``[faults]
tracker_outlier_share``): that share of the *accepted* via-point errors is replaced by a
wrong one -- an offset of 15-40 mm or a pose flip of 15-40 deg, as a mis-detection or
the planar ambiguity of a square marker gives -- still marked accepted, so the rc has to
find it on its own. Which ones is :func:`injected_outlier` of the seed and ``(cycle,
via)``, so a test can say afterwards which errors were wrong; each one is logged.
"""

from __future__ import annotations

import argparse
import logging
import threading
import time
from collections import Counter, OrderedDict
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any, cast

import numpy as np
from numpy.typing import NDArray

from vision_rc.config.launch import LaunchFile
from vision_rc.config.via_window import via_tolerance_ns, via_window_ns
from vision_rc.errors import ConfigError, DecodeError
from vision_rc.services.base import base_parser, serve, wait_for_consumers
from vision_rc.task.desired import DesiredPath
from vision_rc.task.via_frames import (
    ViaFrameSelector,
    ViaFrameWindow,
    ViaMatch,
    WindowClosed,
    fuse_window,
)
from vision_rc.wire import messages as msg
from vision_rc.wire.transport import Mailbox, Transport

if TYPE_CHECKING:  # the vision stack (cv2) is imported when a tracker is made, not here
    from vision_rc.vision.frames import RGBDFrame
    from vision_rc.vision.tracker import TrackerConfig, TrackResult

__all__ = ["FramePairer", "KnotFrame", "TrackerService", "injected_outlier", "main", "run",
           "via_tolerance_ns"]

log = logging.getLogger(__name__)

RgbPixels = NDArray[np.uint8]  #: (H, W, 3)
DepthMetres = NDArray[np.float32]  #: (H, W), 0 = no return
#: a paired frame: (stamp_ns, rgb, depth)
FramePair = tuple[int, RgbPixels, DepthMetres]
#: a via-point frame: (stamp_ns, rgb, depth, its via-point; None: the one at its stamp)
KnotFrame = tuple[int, RgbPixels, DepthMetres, ViaMatch | None]
#: a predicate-routed via-point frame (its via-point is the one at its stamp)
_BY_STAMP = ViaMatch(-1, -1, 0)
#: a frame of a via-point window this far from a robust line through the window's errors
#: (position, rotation; two frames: from their mean) is left out of it: the rc's own
#: outlier gate (``[rc] outlier_gate_m`` / ``outlier_gate_deg``) at its defaults; about
#: the line the frames of one window differ by the tracker's noise (0.03-0.07 mm)
WINDOW_SPREAD_M = 0.005
WINDOW_SPREAD_RAD = float(np.radians(2.0))
#: seconds the loop waits for a frame before it looks at ``stop`` again
STOP_POLL_S = 0.05


def tracker_config(launch: LaunchFile) -> TrackerConfig:
    """The tracker's beliefs, from the files the cell config names."""
    from vision_rc.config.calib import load_transform
    from vision_rc.vision.intrinsics import CameraIntrinsics
    from vision_rc.vision.markers import MarkerSpec
    from vision_rc.vision.tracker import TrackerConfig

    cfg = launch.cell_config
    return TrackerConfig(
        marker=MarkerSpec.from_yaml(cfg.marker),
        intrinsics=CameraIntrinsics.from_camera_info(cfg.camera_info),
        base_T_camera=load_transform(cfg.base_T_camera, "base", "camera"),
        flange_T_marker=load_transform(cfg.flange_T_marker, "flange", "marker"))


def injected_outlier(seed: int, share: float, cycle: int, via_index: int
                     ) -> NDArray[np.float64] | None:
    """The wrong error added at ``(cycle, via_index)`` by fault injection, or None.

    A function of its arguments only (not of arrival order): half the outliers are a
    position offset of 15-40 mm in a random direction, half a flip, a rotation of 15-40
    deg about a random axis perpendicular to the optical axis.
    """
    if share <= 0:
        return None
    rng = np.random.default_rng([seed, 7, cycle, via_index])
    if rng.random() >= share:
        return None
    direction = rng.normal(size=3)
    direction /= np.linalg.norm(direction)
    fraction = rng.uniform()  # where in the 15-40 (mm or deg) range
    out = np.zeros(6)
    if rng.random() < 0.5:
        out[:3] = (0.015 + 0.025 * fraction) * direction
    else:
        axis = np.array([direction[0], direction[1], 0.0])
        out[3:] = np.radians(15.0 + 25.0 * fraction) * axis / np.linalg.norm(axis)
    return out


class FramePairer:
    """Pairs rgb and depth halves by stamp; routes complete frames to two mailboxes.

    ``selector`` decides which frames are via-point frames (:class:`ViaFrameSelector`:
    the nearest frame within the tolerance of each via-point instant; they go to
    ``knot_frames`` with their :class:`ViaMatch`; :class:`ViaFrameWindow`: every frame in
    each via-point's window, followed by a :class:`WindowClosed` in the same FIFO). A
    plain predicate of the stamp routes the frames it accepts with no match (their
    via-point is then the one at their stamp).
    The rest go to ``latest``, a ring of one.
    """

    def __init__(self, selector: (ViaFrameSelector[FramePair] | ViaFrameWindow[FramePair]
                                  | Callable[[int], bool]),
                 keep: int = 8) -> None:
        self._selector = selector
        self._halves: OrderedDict[int, dict[str, RgbPixels | DepthMetres]] = OrderedDict()
        self._lock = threading.Lock()
        self._keep = keep
        self.knot_frames: Mailbox[KnotFrame | WindowClosed] = Mailbox()
        self.latest: Mailbox[FramePair] = Mailbox(1)
        self.refused: Counter[str] = Counter()
        self.wake = threading.Event()

    def on_rgb(self, payload: bytes) -> None:
        try:
            image = msg.RgbImage.decode(payload)
        except DecodeError as exc:
            self._refuse("rgb_decode", exc)
            return
        self._add(image.stamp_ns, "rgb", image.pixels)

    def on_depth(self, payload: bytes) -> None:
        try:
            image = msg.DepthImage.decode(payload)
        except DecodeError as exc:
            self._refuse("depth_decode", exc)
            return
        self._add(image.stamp_ns, "depth", image.depth_m)

    def _refuse(self, reason: str, exc: Exception) -> None:
        self.refused[reason] += 1
        log.warning("frame refused (%s): %s", reason, exc)

    def _add(self, stamp: int, kind: str, data: RgbPixels | DepthMetres) -> None:
        with self._lock:
            entry = self._halves.setdefault(stamp, {})
            if kind in entry:
                self.refused["repeated_frame"] += 1
                return
            entry[kind] = data
            if len(entry) < 2:
                while len(self._halves) > self._keep:
                    self._halves.popitem(last=False)
                    self.refused["unpaired_frame"] += 1
                return
            del self._halves[stamp]
            frame: FramePair = (stamp, cast(RgbPixels, entry["rgb"]),
                                cast(DepthMetres, entry["depth"]))
            decided: list[tuple[FramePair, ViaMatch | None] | WindowClosed]
            if isinstance(self._selector, ViaFrameSelector | ViaFrameWindow):
                decided = list(self._selector.offer(stamp, frame))
            else:
                decided = [(frame, _BY_STAMP if self._selector(stamp) else None)]
        self._route(decided)

    def flush(self) -> None:
        """Hand on a frame the selector holds (the stream has ended: an offline replay)."""
        if isinstance(self._selector, ViaFrameSelector | ViaFrameWindow):
            with self._lock:
                decided: list[tuple[FramePair, ViaMatch | None] | WindowClosed] = list(
                    self._selector.flush())
            self._route(decided)

    def _route(self, decided: list[tuple[FramePair, ViaMatch | None] | WindowClosed]) -> None:
        for entry in decided:
            if isinstance(entry, WindowClosed):
                self.knot_frames.put(entry)
                continue
            frame, match = entry
            if match is None:
                self.latest.put(frame)
            else:
                self.knot_frames.put((*frame, None if match is _BY_STAMP else match))
        if decided:
            self.wake.set()


class TrackerService:
    """Measures frames with two :class:`Tracker` instances and publishes the results."""

    def __init__(self, launch: LaunchFile, transport: Transport) -> None:
        from vision_rc.vision.tracker import Tracker, ViaPoint

        self.launch = launch
        self.schedule = launch.schedule
        config = tracker_config(launch)
        if config.intrinsics is None:  # tracker_config always reads them
            raise ConfigError(f"{launch.path}: the tracker needs the camera intrinsics "
                              "(the cell config's camera_info)")
        self.intrinsics = config.intrinsics
        self.knot_tracker = Tracker(config)
        self.free_tracker = Tracker(config)
        task = launch.task()
        self.task = task
        self._via = ViaPoint
        self.vias = task.base_T_marker
        #: the rc's 6-D desired path, for frames taken off a via-point instant
        self.desired = DesiredPath(task.base_vectors, self.schedule.degree, self.schedule.N)
        self.pose_pub = transport.publisher(msg.TRACKER_POSE)
        self.error_pub = transport.publisher(msg.TRACKER_ERROR)
        #: ``[tracker] via_window_ms`` (ns): 0, the nearest frame measures a via-point
        self.window_ns = via_window_ns(launch)
        selector: ViaFrameSelector[FramePair] | ViaFrameWindow[FramePair]
        if self.window_ns:
            selector = ViaFrameWindow(self.schedule, self.window_ns)
        else:
            try:
                selector = ViaFrameSelector(self.schedule, via_tolerance_ns(launch))
            except ConfigError as exc:
                raise ConfigError(f"{launch.path} [tracker] via_tolerance_ms: {exc}") from None
        self.selector = selector
        self.pairer = FramePairer(selector)
        #: the measured frames of the open window(s): key -> [(offset ns, result)]
        self._window: dict[tuple[int, int], list[tuple[int, TrackResult]]] = {}
        #: frames fused into the via-point errors, and the windows fused
        self.window_frames = 0
        self.windows = 0
        self.window_outliers = 0
        self.measured = 0  # via-point errors published
        #: via-point frames measured off their instant, and the largest |offset| (ns)
        self.off_instant = 0
        self.largest_offset_ns = 0
        self.outlier_share = launch.faults.tracker_outlier_share
        self.seed = launch.seed
        self.injected: list[tuple[int, int]] = []

    def frame(self, stamp: int, rgb: RgbPixels, depth: DepthMetres,
              match: ViaMatch | None = None) -> RGBDFrame:
        from vision_rc.vision.frames import RGBDFrame

        tag = match.key if match is not None else self.schedule.via_at_stamp(stamp)
        cycle, via = tag if tag is not None else (None, None)
        return RGBDFrame(rgb=np.asarray(rgb), depth=np.asarray(depth),
                         intrinsics=self.intrinsics, stamp_ns=stamp, cycle=cycle,
                         via_index=via)

    def desired_pose(self, via_index: int, offset_ns: int) -> NDArray[np.float64]:
        """``base_T_marker`` where the path should be ``offset_ns`` after via-point
        ``via_index``: the nominal via-point itself at offset 0 (bit for bit: the sim's
        frames take the same numbers as ever), else the desired path at that instant."""
        if offset_ns == 0:
            out: NDArray[np.float64] = self.vias[via_index]
            return out
        vector = self.desired.at_via(via_index, offset_ns / self.schedule.knot_ns)
        pose: NDArray[np.float64] = self.task.pose_from_vector(vector)
        return pose

    def measure_knot(self, item: KnotFrame | WindowClosed) -> msg.PoseError | None:
        """One via-point frame: its error against the desired path at the frame's instant
        (the via-point itself for a frame on the instant), keyed and stamped as that
        via-point's error. In a window (``[tracker] via_window_ms``) a frame is only
        measured and kept (None), and the :class:`WindowClosed` after the window's frames
        publishes their fused error."""
        if isinstance(item, WindowClosed):
            return self._close_window(item.key)
        stamp, rgb, depth, match = item
        if match is None:
            tag = self.schedule.via_at_stamp(stamp)
            if tag is None:
                raise ValueError(f"frame at {stamp} ns is not at a via-point instant; "
                                 "measure_knot takes the via-point frames only")
            match = ViaMatch(*tag, 0)
        frame = self.frame(stamp, rgb, depth, match)
        cycle, via_index = match.key
        if not match.exact:
            self.off_instant += 1
            self.largest_offset_ns = max(self.largest_offset_ns, abs(match.offset_ns))
        via = self._via(via_index, self.desired_pose(via_index, match.offset_ns), cycle)
        result = self.knot_tracker.process(frame, via)
        self._publish_pose(result)
        if self.window_ns:
            self._window.setdefault(match.key, []).append((match.offset_ns, result))
            return None
        error = result.error if result.accepted else None
        return self._publish_error(cycle, via_index, error, _quality(result),
                                   str(result.reason) if result.reason is not None
                                   else "no_error")

    def _close_window(self, key: tuple[int, int]) -> msg.PoseError:
        """The fused error of via-point ``key``'s window (:func:`fuse_window` of its
        accepted frames), or a refusal with the most frequent reason of its frames."""
        results = self._window.pop(key, [])
        used = [(offset, r) for offset, r in results if r.accepted and r.error is not None]
        self.windows += 1
        offsets = np.array([o for o, _r in used], dtype=np.int64)
        errors = np.array([r.error for _o, r in used]).reshape(len(used), 6)
        if len(used) > 1:  # a frame far from the others (a mis-detection, a flip) is left out
            apart = _apart_from_window(offsets, errors)
            keep = ((np.linalg.norm(apart[:, :3], axis=1) <= WINDOW_SPREAD_M)
                    & (np.linalg.norm(apart[:, 3:], axis=1) <= WINDOW_SPREAD_RAD))
            if not keep.all():
                self.window_outliers += int((~keep).sum())
                log.warning("(cycle %d, via %d): %d of %d frames of the window left out, "
                            "over %.0f mm or %.0f deg from the others", *key,
                            int((~keep).sum()), len(used), WINDOW_SPREAD_M * 1e3,
                            np.degrees(WINDOW_SPREAD_RAD))
            used = [u for u, k in zip(used, keep, strict=True) if k]
            offsets, errors = offsets[keep], errors[keep]
        self.window_frames += len(used)
        if not used:
            reasons = Counter(str(r.reason) if r.reason is not None else "no_error"
                              for _o, r in results)
            reason = ("window_disagrees" if any(r.accepted for _o, r in results)
                      else reasons.most_common(1)[0][0] if reasons else "no_frame")
            return self._publish_error(*key, None, 0.0, reason)
        error = fuse_window(offsets, errors)
        quality = float(np.mean([_quality(r) for _o, r in used]))
        return self._publish_error(*key, error, quality, "")

    def _publish_error(self, cycle: int, via_index: int, error: NDArray[np.float64] | None,
                       quality: float, reason: str) -> msg.PoseError:
        """Publish the error of via-point ``via_index`` of ``cycle`` (None: a refusal for
        ``reason``), with a fault-injected outlier added where the seed says so."""
        # the rc keys (and checks) an error by its via-point's instant
        via_stamp = self.schedule.via_stamp(cycle, via_index)
        if error is not None:
            wrong = injected_outlier(self.seed, self.outlier_share, cycle, via_index)
            if wrong is not None:
                error = error + wrong
                self.injected.append((cycle, via_index))
                log.warning("fault injection: outlier at (cycle %d, via %d): %s", cycle,
                            via_index, np.round(wrong, 4).tolist())
            out = msg.PoseError(via_stamp, cycle, via_index, error, quality, True, "")
        else:
            out = msg.PoseError(via_stamp, cycle, via_index, np.zeros(6), 0.0, False, reason)
        self.error_pub.put(out.encode())
        self.measured += 1
        return out

    def measure_free(self, item: FramePair) -> None:
        self._publish_pose(self.free_tracker.process(self.frame(*item)))

    def _publish_pose(self, result: TrackResult) -> None:
        if result.accepted and result.base_T_marker is not None:
            self.pose_pub.put(msg.PoseStamped(result.stamp_ns, "base",
                                              result.base_T_marker).encode())


def _apart_from_window(offsets_ns: NDArray[np.int64], errors: NDArray[np.float64]
                       ) -> NDArray[np.float64]:
    """How far each frame's error ``(k, 6)`` lies from the rest of its window: from a
    Theil-Sen line through them (per coordinate, robust to a wrong frame; the error may
    drift along the path by millimetres within the window while it is still large), or,
    for two frames, from their mean (which of two is wrong cannot be told)."""
    if len(offsets_ns) < 3:
        apart: NDArray[np.float64] = errors - errors.mean(axis=0)
        return apart
    from scipy.stats import theilslopes

    t = np.asarray(offsets_ns, dtype=float) * 1e-9
    line = np.array([theilslopes(errors[:, c], t)[:2] for c in range(errors.shape[1])])
    apart = errors - (line[:, 1] + np.outer(t, line[:, 0]))
    return apart


def _quality(result: TrackResult) -> float:
    """A [0, 1] figure of merit from the reprojection error (1 = perfect corners)."""
    reproj = float(result.quality.reprojection_px)
    return float(np.clip(1.0 / (1.0 + reproj), 0.0, 1.0)) if np.isfinite(reproj) else 0.0


def run(launch: LaunchFile, transport: Transport, stop: threading.Event) -> int:
    service = TrackerService(launch, transport)
    pairer = service.pairer
    transport.subscribe(msg.CAMERA_RGB, callback=pairer.on_rgb)
    transport.subscribe(msg.CAMERA_DEPTH, callback=pairer.on_depth)
    transport.declare_alive("tracker")
    if wait_for_consumers("tracker", launch, transport, stop, [service.error_pub]) is None:
        return 0
    log.info("tracker ready")
    busy, frames = 0.0, 0
    while not stop.is_set():
        item = pairer.knot_frames.try_recv()
        if item is not None:
            t0 = time.perf_counter()
            result = service.measure_knot(item)
            busy += time.perf_counter() - t0
            if result is not None and not result.accepted:
                log.info("cycle %d via %d refused: %s", result.cycle, result.via_index,
                         result.reason)
            continue
        free = pairer.latest.try_recv()
        if free is not None:
            t0 = time.perf_counter()
            service.measure_free(free)
            busy += time.perf_counter() - t0
            frames += 1
            continue
        # no flush on a quiet spell: a frame held for being early waits for the next
        # frame's stamp, not the wall clock (the sim's lockstep runs stay repeatable)
        pairer.wake.wait(STOP_POLL_S)
        pairer.wake.clear()
    if service.injected:
        log.info("fault injection: %d outliers injected %s", len(service.injected),
                 service.injected)
    counts = dict(service.knot_tracker.counters)
    log.info("tracker stopped: %d via-point frames %s; frames refused on the wire %s",
             service.knot_tracker.counters["frames"], counts, dict(pairer.refused))
    if service.window_ns:
        log.info("via-point windows of +-%.1f ms: %d windows fused from %d accepted frames "
                 "(%d left out, far from the rest of their window)", 1e-6 * service.window_ns,
                 service.windows, service.window_frames, service.window_outliers)
    elif service.off_instant and isinstance(service.selector, ViaFrameSelector):
        log.info("free-running camera: %d via-point frames off their instant (within %.1f "
                 "ms, the largest %.1f ms off), measured against the desired path there",
                 service.off_instant, 1e-6 * service.selector.tolerance_ns,
                 1e-6 * service.largest_offset_ns)
    total = service.knot_tracker.counters["frames"] + frames
    log.info("timing: detect+pose %.2f s for %d frames (%.1f ms/frame), %d free-running frames "
             "dropped by the ring of one", busy, total, 1e3 * busy / max(1, total),
             pairer.latest.dropped)
    return 0


def _options(args: argparse.Namespace) -> dict[str, Any]:
    return {}


def main(argv: Sequence[str] | None = None) -> int:
    parser = base_parser("tracker", __doc__.splitlines()[0])
    return serve("tracker", argv, parser, run, _options)
