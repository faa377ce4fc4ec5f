"""The tracker service on a free-running camera: frames a few ms off the via-point
instants, rendered where a robot with a known deliberate offset from the desired path
would hold the marker at those instants (docs/architecture.md §4, "a free-running
camera")."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from vision_rc.config.launch import load_launch_file
from vision_rc.sim.marker_scene import FloatingMarkerScene
from vision_rc.sim.renderer import CameraNoise
from vision_rc.task.desired import DesiredPath
from vision_rc.task.via_frames import WindowClosed, fuse_window
from vision_rc.transforms import invert, pose_error
from vision_rc.vision.intrinsics import CameraIntrinsics
from vision_rc.vision.markers import MarkerSpec
from vision_rc.wire import messages as m
from vision_rc.wire.transport import MemoryBus

DATA = Path(__file__).resolve().parents[1] / "data"
MS = 1_000_000
#: the true path is the desired one minus this (x, y, z m; rotation 0): the error to find
OFFSET = np.array([0.002, -0.0015, 0.001, 0.0, 0.0, 0.0])
#: a 32 Hz camera (31 ms frames) against 100 ms knots: each via-point's nearest frame is
#: a different few ms off its instant (3.7, -3.3, -10.3, 13.7, 6.7, -0.3, ... ms)
PERIOD_NS = 31 * MS
PHASE_NS = 3_700_000
#: what the tracker's noise may add (Xtion-class depth and image noise at 1.25 m; it
#: measures the offset to ~0.1 mm, 0.1 deg here)
NOISE_M, NOISE_RAD = 5e-4, np.radians(0.25)


@pytest.fixture(scope="module")
def launch():
    return load_launch_file(DATA / "record.toml")  # 12 via-points, T = 0.1 s


def _desired_vector(launch, stamp_ns: int) -> np.ndarray:
    """The desired path (the rc's 6-D base-frame vector) at ``stamp_ns``."""
    task, cfg, s = launch.task(), launch.cell_config, launch.schedule
    desired = DesiredPath(task.base_vectors, cfg.degree, cfg.N)
    return desired.at_knot((stamp_ns - s.via_stamp(0, 0)) / s.knot_ns)


def _true_base_T_marker(launch, stamp_ns: int) -> np.ndarray:
    """Where the robot holds the marker at ``stamp_ns``: the desired path there, off by
    the deliberate :data:`OFFSET`."""
    return launch.task().pose_from_vector(_desired_vector(launch, stamp_ns) - OFFSET)


@pytest.fixture(scope="module")
def stream(launch):
    """Cycle 0 seen by the free-running camera: ``[(stamp_ns, frame, true base_T_marker)]``
    from 100 ms before via-point 0 to 50 ms after the last one."""
    cfg, s = launch.cell_config, launch.schedule
    intr = CameraIntrinsics.from_camera_info(cfg.camera_info)
    spec = MarkerSpec.from_yaml(cfg.marker)
    camera_T_base = invert(launch.task().base_T_camera)  # nominal: what the tracker believes
    start = s.via_stamp(0, 0) - 3 * PERIOD_NS + PHASE_NS
    end = s.via_stamp(0, cfg.n - 1) + 50 * MS
    out = []
    with FloatingMarkerScene(intr, CameraNoise.xtion(), np.random.default_rng(5),
                             dictionary=spec.aruco_dictionary(), marker_id=spec.marker_id,
                             side_m=spec.side_m) as scene:
        for stamp in range(start, end, PERIOD_NS):
            truth = _true_base_T_marker(launch, stamp)
            out.append((stamp, scene.render(camera_T_base @ truth, stamp_ns=stamp), truth))
    return out


def _run_tracker(launch, stream):
    """The frames through the tracker service's own path (wire messages in, the pairer,
    the selector, measure_knot): its errors and the poses it published, by stamp."""
    from vision_rc.services.tracker import TrackerService

    bus = MemoryBus()
    service = TrackerService(launch, bus.transport())
    poses: dict[int, np.ndarray] = {}

    def on_pose(payload: bytes) -> None:
        pose = m.PoseStamped.decode(payload)
        poses[pose.stamp_ns] = pose.T

    bus.transport().subscribe(m.TRACKER_POSE, callback=on_pose)
    errors: list[tuple[int, m.PoseError]] = []  # (frame stamp, error)

    def drain() -> None:
        last = None  # the stamp of the last frame measured (a window's: the last of it)
        while (item := service.pairer.knot_frames.try_recv()) is not None:
            if not isinstance(item, WindowClosed):
                last = item[0]
            if (error := service.measure_knot(item)) is not None:
                errors.append((last, error))

    for stamp, frame, _truth in stream:
        service.pairer.on_rgb(m.RgbImage(stamp, frame.rgb).encode())
        service.pairer.on_depth(m.DepthImage(stamp, frame.depth).encode())
        drain()
    service.pairer.flush()
    drain()
    return service, errors, poses


def test_the_error_at_an_off_instant_frame_is_the_known_offset_of_the_path(launch, stream):
    service, errors, poses = _run_tracker(launch, stream)
    s, task = launch.schedule, launch.task()
    n = launch.cell_config.n
    # every via-point of cycle 0 is measured once, by the frame nearest its instant
    assert sorted(e.via_index for _, e in errors) == list(range(n))
    assert all(e.cycle == 0 and e.accepted for _, e in errors)
    stamps = [stamp for stamp, _, _ in stream]
    corrected, uncorrected, moved = [], [], []
    for frame_stamp, e in errors:
        at = s.via_stamp(0, e.via_index)
        assert e.stamp_ns == at  # keyed and stamped as that via-point's error
        assert frame_stamp == min(stamps, key=lambda t, at=at: abs(t - at))
        assert 0 < abs(frame_stamp - at) <= PERIOD_NS // 2  # never on the instant
        # the tracker's error: desired(t_frame) - measured(t_frame) = the offset
        corrected.append(e.error - OFFSET)
        # what the same measurement would say against the via-point itself
        measured = poses[frame_stamp]
        wrong = pose_error(task.base_T_marker[e.via_index], measured)
        uncorrected.append(wrong - OFFSET)
        # how far the desired path moves from the via-point instant to the frame's
        moved.append(pose_error(task.base_T_marker[e.via_index],
                                task.pose_from_vector(_desired_vector(launch, frame_stamp))))
    corrected_, uncorrected_, moved_ = map(np.array, (corrected, uncorrected, moved))
    assert np.abs(corrected_[:, :3]).max() < NOISE_M, corrected_[:, :3]
    assert np.linalg.norm(corrected_[:, 3:], axis=1).max() < NOISE_RAD
    # without the correction the error is off by how far the path moves between the
    # via-point instant and the frame (velocity x offset: up to ~13 mm here) ...
    np.testing.assert_allclose(uncorrected_[:, :3], moved_[:, :3], atol=NOISE_M)
    travel = np.linalg.norm(moved_[:, :3], axis=1)
    assert np.median(travel) > 4 * NOISE_M and travel.max() > 8e-3
    # ... which the correction removes
    assert (np.sqrt(np.mean(np.sum(uncorrected_[:, :3] ** 2, axis=1)))
            > 5 * np.sqrt(np.mean(np.sum(corrected_[:, :3] ** 2, axis=1))))
    assert service.off_instant == n


def test_frames_outside_the_tolerance_give_no_error(launch, stream):
    narrow = launch.with_overrides({"tracker.via_tolerance_ms": 5.0})
    _service, errors, _poses = _run_tracker(narrow, stream)
    s = launch.schedule
    stamps = np.array([stamp for stamp, _, _ in stream])
    offsets = {i: int(np.min(np.abs(stamps - s.via_stamp(0, i))))
               for i in range(launch.cell_config.n)}
    within = sorted(i for i, off in offsets.items() if off <= 5 * MS)
    assert within == [0, 1, 5, 9, 10]  # 3.7, 3.3, 0.3, 2.7, 4.3 ms off; the rest 6-15 ms
    assert sorted(e.via_index for _, e in errors) == within
    for _, e in errors:
        np.testing.assert_allclose(e.error[:3], OFFSET[:3], atol=NOISE_M)


def test_a_tolerance_over_half_a_knot_is_refused_naming_the_setting(launch):
    from vision_rc.errors import ConfigError
    from vision_rc.services.tracker import TrackerService

    wide = launch.with_overrides({"tracker.via_tolerance_ms": 60.0})
    with pytest.raises(ConfigError, match=r"\[tracker\] via_tolerance_ms.*half the knot"):
        TrackerService(wide, MemoryBus().transport())


def test_a_frame_on_the_instant_takes_the_via_point_itself_bit_for_bit(launch, stream):
    """The sim's case: offset 0 measures against the nominal via-point, exactly as a
    tracker given that via-point does (the numbers of every sim run stay the same)."""
    from vision_rc.services.tracker import TrackerService
    from vision_rc.vision.tracker import Tracker, ViaPoint

    s, task = launch.schedule, launch.task()
    service = TrackerService(launch, MemoryBus().transport())
    reference = Tracker(service.knot_tracker.config)
    _stamp, frame, _truth = stream[5]
    for via in (3, 4):
        at = s.via_stamp(0, via)
        item = (at, frame.rgb, frame.depth, None)  # routed by its stamp
        ours = service.measure_knot(item)
        assert ours is not None
        theirs = reference.process(service.frame(at, frame.rgb, frame.depth),
                                   ViaPoint(via, task.base_T_marker[via], 0))
        assert ours.accepted and theirs.accepted
        np.testing.assert_array_equal(ours.error, theirs.error)
        np.testing.assert_array_equal(service.desired_pose(via, 0), task.base_T_marker[via])


def test_a_window_fuses_every_frame_within_it_into_one_error_per_via_point(launch, stream):
    """``[tracker] via_window_ms``: every frame within 40 ms of an instant (2-3 of the
    31 ms camera's) is measured against the desired path at its own instant, and the
    via-point's one error is :func:`fuse_window` of theirs, published when the window is
    closed; the same frames through a tracker of their own give the same numbers."""
    from vision_rc.services.tracker import TrackerService
    from vision_rc.vision.tracker import Tracker, ViaPoint

    windowed = launch.with_overrides({"tracker.via_window_ms": 40.0})
    service, errors, _poses = _run_tracker(windowed, stream)
    s, n = launch.schedule, launch.cell_config.n
    assert [e.via_index for _, e in errors] == list(range(n))  # one each, in order
    assert all(e.cycle == 0 and e.accepted for _, e in errors)
    reference = Tracker(TrackerService(windowed, MemoryBus().transport()).knot_tracker.config)
    in_windows = 0
    for _, e in errors:
        at = s.via_stamp(0, e.via_index)
        assert e.stamp_ns == at
        frames = [(stamp - at, frame) for stamp, frame, _truth in stream
                  if abs(stamp - at) <= 40 * MS]
        assert 2 <= len(frames) <= 3
        in_windows += len(frames)
        theirs = [reference.process(service.frame(at + offset, frame.rgb, frame.depth),
                                    ViaPoint(e.via_index,
                                             service.desired_pose(e.via_index, offset), 0))
                  for offset, frame in frames]
        expected = fuse_window([o for o, _f in frames], np.array([r.error for r in theirs]))
        np.testing.assert_array_equal(e.error, expected)
        np.testing.assert_allclose(e.error[:3], OFFSET[:3], atol=NOISE_M)
    assert service.windows == n and service.window_frames == in_windows


def test_a_window_over_half_a_knot_or_with_a_tolerance_is_refused_naming_the_setting(launch):
    from vision_rc.errors import ConfigError

    with pytest.raises(ConfigError, match=r"\[tracker\]: via_window_ms = 50 ms.*half the knot"):
        launch.with_overrides({"tracker.via_window_ms": 50.0})
    with pytest.raises(ConfigError, match="via_window_ms and via_tolerance_ms are both set"):
        launch.with_overrides({"tracker.via_window_ms": 20.0,
                               "tracker.via_tolerance_ms": 10.0})
    with pytest.raises(ConfigError, match=r"\[sim\]: via_frame_rate_hz = 0"):
        launch.with_overrides({"tracker.via_window_ms": 20.0, "sim.via_frame_rate_hz": 0})


def test_a_frame_far_from_its_windows_median_is_left_out_and_a_split_window_refused(launch):
    """A mis-detection or a flipped pose in one frame of a window must not reach the rc
    diluted: frames beyond the rc's outlier gate (5 mm, 2 deg) from a robust line through
    the window are left out, but an error that drifts along the path by more than that
    across the window is kept whole; when no frame is left (two frames 20 mm apart) the
    via-point is refused."""
    from vision_rc.services.tracker import TrackerService
    from vision_rc.vision.tracker import Quality, TrackResult

    windowed = launch.with_overrides({"tracker.via_window_ms": 40.0})
    bus = MemoryBus()
    published: list[m.PoseError] = []
    bus.transport().subscribe(m.TRACKER_ERROR,
                              callback=lambda p: published.append(m.PoseError.decode(p)))
    service = TrackerService(windowed, bus.transport())

    def accepted(error: list[float]) -> TrackResult:
        return TrackResult(True, None, Quality(reprojection_px=0.1), error=np.array(error))

    near = [[1e-3, 0, 0, 0, 0, 0], [1.1e-3, 0, 0, 0, 0, 0]]
    flipped = [1e-3, 0, 0, np.radians(20.0), 0, 0]
    service._window[(0, 3)] = [(-31 * MS, accepted(near[0])), (0, accepted(flipped)),
                               (31 * MS, accepted(near[1]))]
    out = service.measure_knot(WindowClosed(0, 3))
    assert out is not None and out.accepted
    np.testing.assert_allclose(out.error, fuse_window([-31 * MS, 31 * MS], np.array(near)))
    assert service.window_outliers == 1 and service.window_frames == 2
    # a large error drifting 8 mm per frame along the path: nothing is left out
    drift = [[0.02 + 0.008 * j, 0, 0, 0, 0, 0] for j in (-1, 0, 1)]
    service._window[(0, 5)] = [(j * 31 * MS, accepted(e)) for j, e in zip((-1, 0, 1), drift,
                                                                          strict=True)]
    out = service.measure_knot(WindowClosed(0, 5))
    assert out is not None and out.accepted and service.window_outliers == 1
    np.testing.assert_allclose(out.error[0], 0.02, atol=1e-12)
    service._window[(0, 4)] = [(-31 * MS, accepted([0.0] * 6)),
                               (0, accepted([0.02, 0, 0, 0, 0, 0]))]
    refused = service.measure_knot(WindowClosed(0, 4))
    assert refused is not None and not refused.accepted and refused.reason == "window_disagrees"
    assert [e.accepted for e in published] == [True, True, False]
