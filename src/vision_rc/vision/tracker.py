"""The tracker: one RGB-D frame in, one trusted marker pose (or a counted refusal) out.

``Tracker(config).process(frame, via=None) -> TrackResult``. Per frame it

1. detects the configured marker (:mod:`vision_rc.vision.detect`);
2. refuses a marker cut by the image border or too small to trust (``partial``);
3. solves both IPPE-square poses (:mod:`vision_rc.vision.pose`) and refuses a best
   reprojection error above the limit (``high_reprojection``);
4. fits the marker plane in the depth image (:mod:`vision_rc.vision.depth`);
5. picks the right planar solution (reprojection ratio, depth normal, continuity with
   the pose last accepted at the same via-point) or refuses (``ambiguous_flip``);
6. refuses a pose that the depth plane contradicts (``depth_disagrees``);
7. fuses the corners and the plane into one pose;
8. refuses a jump no robot can make since the last accepted pose (``implausible_jump``);
9. expresses the pose in the base frame through the nominal ``base_T_camera`` and, for
   a frame tagged with a via-point, computes the 6-D error ``via - measured``.

A refusal is a :class:`TrackResult` with ``accepted=False`` and a reason; the counters
say how many of each. Nothing it returns holds a NaN: a non-finite intermediate is a
refusal (``numerical``).
"""

from __future__ import annotations

import enum
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import cv2
import numpy as np
from numpy.typing import NDArray

from vision_rc.errors import ConfigError, ShapeError
from vision_rc.transforms import as_transform, invert, pose_error
from vision_rc.vision.depth import FusedPose, PlaneFit, fit_marker_plane, fuse_pose
from vision_rc.vision.detect import Detection, DetectorConfig, MarkerDetector, to_gray
from vision_rc.vision.intrinsics import CameraIntrinsics
from vision_rc.vision.markers import MarkerSpec, marker_object_points
from vision_rc.vision.pose import FlipChoice, marker_pose_candidates, resolve_flip

__all__ = [
    "FrameLike",
    "Quality",
    "RejectReason",
    "TrackResult",
    "Tracker",
    "TrackerConfig",
    "ViaPoint",
]


class RejectReason(enum.StrEnum):
    """Why a frame was refused (the counters use these names)."""

    NO_MARKER = "no_marker"
    PARTIAL = "partial"
    HIGH_REPROJECTION = "high_reprojection"
    AMBIGUOUS_FLIP = "ambiguous_flip"
    DEPTH_DISAGREES = "depth_disagrees"
    IMPLAUSIBLE_JUMP = "implausible_jump"
    NUMERICAL = "numerical"


class FrameLike(Protocol):
    """What the tracker reads from a frame (:class:`vision_rc.vision.frames.RGBDFrame`)."""

    @property
    def rgb(self) -> NDArray[np.uint8]: ...
    @property
    def depth(self) -> NDArray[np.float32] | None: ...
    @property
    def intrinsics(self) -> CameraIntrinsics: ...
    @property
    def stamp_ns(self) -> int: ...
    @property
    def cycle(self) -> int | None: ...
    @property
    def via_index(self) -> int | None: ...


@dataclass(frozen=True)
class ViaPoint:
    """A via-point the frame was taken at: its index and the desired base_T_marker."""

    index: int
    base_T_marker: NDArray[np.float64]
    cycle: int | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "base_T_marker",
                           as_transform(self.base_T_marker, "via base_T_marker"))


@dataclass(frozen=True)
class TrackerConfig:
    """Everything the tracker needs; defaults suit the cell's Xtion-class camera.

    ``base_T_camera`` is the system's (rough) belief, ``flange_T_marker`` the nominal
    marker mount. ``intrinsics=None`` takes each frame's own intrinsics.
    Thresholds: ``max_reprojection_px`` (RMS of the 4 corners), ``border_margin_px`` and
    ``min_side_px`` (partial markers), ``max_depth_distance_m`` / ``max_depth_normal_deg``
    (PnP against the depth plane, after the flip is chosen), ``min_depth_inliers``
    (fraction of the quad's depth pixels on the plane; less means something in front of
    it), ``max_speed_m_s`` / ``max_angular_speed_rad_s`` plus ``jump_margin_m`` /
    ``jump_margin_rad`` (implausible jumps between accepted frames, from their
    ``stamp_ns``); after ``jump_reset_after`` refusals in a row the old pose is
    forgotten (the marker really is elsewhere). The fusion weighs the corners with the
    detector's edge fit of each frame (its covariance, from the scatter of the edge
    points) plus ``edge_bias_px`` of a bias common to the four sides (which the
    scatter cannot show; it makes the square look larger or smaller, i.e. PnP's range,
    so range stays the depth image's) and ``corner_floor_px`` per coordinate (pixel-grid
    errors that leave no scatter either: near grid alignment a rendered corner is off by
    ~0.02 px with a fit that claims 0.004); ``corner_sigma_px`` is the corner noise for
    corners without an edge fit (``edge_covariance=False``, or no edge step);
    ``depth_shrink`` how far about its centre the black square is scaled to pick the
    depth pixels on the marker plane (1.15 stays 0.05 of the side inside a one-cell
    quiet zone, which reaches 1.25); ``depth_floor_m`` a systematic
    depth error no averaging removes, added to the plane's offset uncertainty.
    """

    marker: MarkerSpec = field(default_factory=MarkerSpec)
    base_T_camera: NDArray[np.float64] = field(default_factory=lambda: np.eye(4))
    flange_T_marker: NDArray[np.float64] = field(default_factory=lambda: np.eye(4))
    intrinsics: CameraIntrinsics | None = None
    detector: DetectorConfig = field(default_factory=DetectorConfig)
    use_depth: bool = True
    corner_sigma_px: float = 0.1
    edge_covariance: bool = True
    edge_bias_px: float = 0.05
    corner_floor_px: float = 0.02
    max_reprojection_px: float = 1.0
    border_margin_px: float = 3.0
    min_side_px: float = 12.0
    depth_shrink: float = 1.15
    depth_min_points: int = 40
    depth_floor_m: float = 3e-4
    max_depth_distance_m: float = 0.03
    max_depth_normal_deg: float = 15.0
    min_depth_inliers: float = 0.7
    max_speed_m_s: float = 3.0
    max_angular_speed_rad_s: float = 6.0
    jump_margin_m: float = 0.05
    jump_margin_rad: float = float(np.radians(10.0))
    jump_reset_after: int = 5

    def __post_init__(self) -> None:
        object.__setattr__(self, "base_T_camera",
                           as_transform(self.base_T_camera, "base_T_camera"))
        object.__setattr__(self, "flange_T_marker",
                           as_transform(self.flange_T_marker, "flange_T_marker"))
        if not (np.isfinite(self.edge_bias_px) and self.edge_bias_px >= 0):
            raise ConfigError(f"TrackerConfig.edge_bias_px must be finite and >= 0 (px), got "
                              f"{self.edge_bias_px}")
        positive = ("corner_sigma_px", "corner_floor_px", "max_reprojection_px", "min_side_px",
                    "depth_shrink", "max_depth_distance_m", "max_depth_normal_deg", "max_speed_m_s",
                    "max_angular_speed_rad_s")
        for name in positive:
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ConfigError(f"TrackerConfig.{name} must be finite and > 0, got {value}")
        if not 0 <= self.min_depth_inliers <= 1:
            raise ConfigError(f"TrackerConfig.min_depth_inliers must be in [0, 1], got "
                              f"{self.min_depth_inliers}")

    @classmethod
    def from_calib(cls, calib_dir: str | Path, **overrides: Any) -> TrackerConfig:
        """Read ``marker.yaml``, ``camera_info.yaml``, ``base_T_camera.yaml`` and
        ``flange_T_marker.yaml`` from a calib/ directory (the nominal beliefs)."""
        from vision_rc.config.calib import load_transform

        d = Path(calib_dir)
        kwargs: dict[str, Any] = {
            "marker": MarkerSpec.from_yaml(d / "marker.yaml"),
            "intrinsics": CameraIntrinsics.from_camera_info(d / "camera_info.yaml"),
            "base_T_camera": load_transform(d / "base_T_camera.yaml", "base", "camera"),
            "flange_T_marker": load_transform(d / "flange_T_marker.yaml", "flange", "marker"),
        }
        kwargs.update(overrides)
        return cls(**kwargs)


@dataclass(frozen=True)
class Quality:
    """How much to trust a measurement (also filled, as far as it got, for a refusal).

    ``reprojection_px``: RMS corner reprojection of the chosen PnP solution;
    ``flip``: how the planar ambiguity was decided (:class:`~.pose.FlipChoice`);
    ``depth_points`` / ``depth_inliers`` / ``depth_residual_m``: the plane fit;
    ``depth_distance_m`` / ``depth_normal_deg``: the PnP pose against the depth plane
    (distance of its origin from the plane, angle between normals); ``fused``: whether
    depth went into the pose; ``sigma``: 1-sigma of the pose (rx, ry, rz rad; x, y, z
    m, camera frame) from the weighted fit.
    """

    marker_side_px: float = 0.0
    corners_refined: bool = False
    reprojection_px: float = float("inf")
    flip: FlipChoice | None = None
    depth_points: int = 0
    depth_inliers: float = 0.0
    depth_residual_m: float = 0.0
    depth_distance_m: float = 0.0
    depth_normal_deg: float = 0.0
    fused: bool = False
    sigma: tuple[float, ...] = ()

    def as_dict(self) -> dict[str, Any]:
        """JSON-friendly mapping (no inf/NaN: unknown values become None)."""
        def clean(v: float) -> float | None:
            return float(v) if np.isfinite(v) else None

        return {
            "marker_side_px": clean(self.marker_side_px),
            "corners_refined": self.corners_refined,
            "reprojection_px": clean(self.reprojection_px),
            "flip": None if self.flip is None else self.flip.decided_by,
            "flip_separation_deg": None if self.flip is None else clean(
                self.flip.separation_deg),
            "depth_points": self.depth_points,
            "depth_inliers": clean(self.depth_inliers),
            "depth_residual_m": clean(self.depth_residual_m),
            "depth_distance_m": clean(self.depth_distance_m),
            "depth_normal_deg": clean(self.depth_normal_deg),
            "fused": self.fused,
            "sigma": [clean(s) for s in self.sigma],
        }


@dataclass(frozen=True)
class TrackResult:
    """The tracker's answer for one frame.

    Accepted: ``camera_T_marker``, ``base_T_marker`` and ``base_T_flange`` (nominal
    calibration) are set; ``error`` is the 6-D ``via - measured`` (position m, rotation
    vector rad, base frame) when the frame had a via-point. Refused: ``reason`` says
    why and the poses are None. ``pnp_camera_T_marker`` is the image-only pose (what
    the corners alone say), for comparison with the fused one.
    """

    accepted: bool
    reason: RejectReason | None
    quality: Quality
    stamp_ns: int = 0
    cycle: int | None = None
    via_index: int | None = None
    camera_T_marker: NDArray[np.float64] | None = None
    base_T_marker: NDArray[np.float64] | None = None
    base_T_flange: NDArray[np.float64] | None = None
    error: NDArray[np.float64] | None = None
    pnp_camera_T_marker: NDArray[np.float64] | None = None
    corners: NDArray[np.float64] | None = None


class Tracker:
    """Stateful per camera: remembers the last accepted pose (jumps) and the last pose
    at each via-point (flip continuity). ``counters`` counts frames, acceptances and
    each refusal reason."""

    def __init__(self, config: TrackerConfig | None = None) -> None:
        self.config = config if config is not None else TrackerConfig()
        self.detector = MarkerDetector(self.config.marker.aruco_dictionary(),
                                       self.config.detector)
        self.counters: Counter[str] = Counter()
        self._last: tuple[int, NDArray[np.float64]] | None = None
        self._jump_streak = 0
        self._at_via: dict[int, NDArray[np.float64]] = {}

    def reset(self) -> None:
        """Forget the motion history (keeps the counters)."""
        self._last = None
        self._jump_streak = 0
        self._at_via.clear()

    def process(self, frame: FrameLike, via: ViaPoint | None = None) -> TrackResult:
        """Measure the marker in one frame (see the module docstring for the steps).

        ``via`` defaults to none; a frame whose ``via_index`` is set but that comes
        without a ``via`` gets a pose but no error.
        """
        self.counters["frames"] += 1
        result = self._process(frame, via)
        self.counters["accepted" if result.accepted else str(result.reason)] += 1
        return result

    # -- the steps -------------------------------------------------------------------
    def _refuse(self, frame: FrameLike, reason: RejectReason, quality: Quality,
                corners: NDArray[np.float64] | None = None) -> TrackResult:
        return TrackResult(False, reason, quality, int(frame.stamp_ns), frame.cycle,
                           frame.via_index, corners=corners)

    def _process(self, frame: FrameLike, via: ViaPoint | None) -> TrackResult:
        """Detect, solve, check with depth, fuse, gate: the pose of one frame or a refusal.

        One function on purpose (about 90 lines): the gates run in the order of
        :class:`RejectReason`, each refusal carrying the quality record measured up to its
        gate; split into steps, that record and the candidates would travel through each.
        """
        cfg = self.config
        intr = cfg.intrinsics if cfg.intrinsics is not None else frame.intrinsics
        rgb = np.asarray(frame.rgb)
        if rgb.shape[:2] != (intr.height, intr.width):
            raise ShapeError(f"frame is {rgb.shape[1]}x{rgb.shape[0]} but the intrinsics are "
                             f"{intr.width}x{intr.height}")
        via_index = via.index if via is not None else frame.via_index
        found = self.detector.detect(to_gray(rgb), {cfg.marker.marker_id})
        if not found:
            return self._refuse(frame, RejectReason.NO_MARKER, Quality())
        det: Detection = max(found, key=lambda d: d.side_px)
        q: dict[str, Any] = {"marker_side_px": det.side_px, "corners_refined": det.refined}
        c = det.corners
        m = cfg.border_margin_px

        def refuse(reason: RejectReason) -> TrackResult:
            return self._refuse(frame, reason, Quality(**q), c)

        if (det.side_px < cfg.min_side_px or np.any(c < m)
                or np.any(c[:, 0] > intr.width - 1 - m) or np.any(c[:, 1] > intr.height - 1 - m)):
            return refuse(RejectReason.PARTIAL)

        candidates = marker_pose_candidates(c, cfg.marker.side_m, intr.camera_matrix,
                                            intr.dist_coeffs)
        if not candidates:
            return refuse(RejectReason.NUMERICAL)
        q["reprojection_px"] = candidates[0].reprojection_px
        if candidates[0].reprojection_px > cfg.max_reprojection_px:
            return refuse(RejectReason.HIGH_REPROJECTION)

        plane: PlaneFit | None = None
        if cfg.use_depth and frame.depth is not None:
            plane = fit_marker_plane(frame.depth, intr, c, shrink=cfg.depth_shrink,
                                     min_points=cfg.depth_min_points,
                                     depth_floor_m=cfg.depth_floor_m)
            if plane is not None:
                q.update(depth_points=plane.n_points, depth_inliers=plane.inlier_fraction,
                         depth_residual_m=plane.residual_m)
                if plane.inlier_fraction < cfg.min_depth_inliers:
                    return refuse(RejectReason.DEPTH_DISAGREES)

        previous = self._at_via.get(via_index) if via_index is not None else None
        flip = resolve_flip(
            candidates,
            depth_normal=None if plane is None else plane.normal,
            depth_normal_sigma_rad=0.0 if plane is None else float(plane.normal_sigma_rad.max()),
            previous=previous)
        q["flip"] = flip
        if flip.decided_by == "ambiguous":
            return refuse(RejectReason.AMBIGUOUS_FLIP)
        chosen = candidates[flip.index]
        q["reprojection_px"] = chosen.reprojection_px
        pnp_T = chosen.camera_T_marker
        if chosen.reprojection_px > cfg.max_reprojection_px:
            return refuse(RejectReason.HIGH_REPROJECTION)

        if plane is not None:
            distance = float(plane.normal @ pnp_T[:3, 3] - plane.offset_m)
            normal_deg = float(np.degrees(np.arccos(np.clip(plane.normal @ pnp_T[:3, 2], -1, 1))))
            q.update(depth_distance_m=distance, depth_normal_deg=normal_deg)
            if abs(distance) > cfg.max_depth_distance_m or normal_deg > cfg.max_depth_normal_deg:
                return refuse(RejectReason.DEPTH_DISAGREES)

        fused: FusedPose = fuse_pose(pnp_T, c, cfg.marker.side_m, intr, plane,
                                     corner_sigma_px=cfg.corner_sigma_px,
                                     corner_covariance=self._corner_covariance(det))
        camera_T_marker = fused.camera_T_marker
        q.update(fused=plane is not None, sigma=tuple(float(s) for s in fused.sigma))
        if not (np.all(np.isfinite(camera_T_marker)) and np.all(np.isfinite(fused.sigma))):
            return refuse(RejectReason.NUMERICAL)
        # the fused pose must still reproject (a bad depth plane cannot drag it away)
        if _reprojection_rms(camera_T_marker, c, cfg.marker.side_m, intr) > \
                cfg.max_reprojection_px + chosen.reprojection_px:
            return refuse(RejectReason.DEPTH_DISAGREES)

        stamp = int(frame.stamp_ns)
        if self._last is not None and self._is_jump(stamp, camera_T_marker):
            self._jump_streak += 1
            if self._jump_streak >= cfg.jump_reset_after:
                self.reset()
            return refuse(RejectReason.IMPLAUSIBLE_JUMP)
        self._jump_streak = 0
        self._last = (stamp, camera_T_marker)
        if via_index is not None:
            self._at_via[via_index] = camera_T_marker

        base_T_marker = cfg.base_T_camera @ camera_T_marker
        base_T_flange = base_T_marker @ invert(cfg.flange_T_marker)
        error = None if via is None else pose_error(via.base_T_marker, base_T_marker)
        if error is not None and not np.all(np.isfinite(error)):
            return refuse(RejectReason.NUMERICAL)
        return TrackResult(True, None, Quality(**q), stamp, frame.cycle, via_index,
                           camera_T_marker, base_T_marker, base_T_flange, error, pnp_T, c)

    def _corner_covariance(self, det: Detection) -> NDArray[np.float64] | None:
        """The edge fit's corner covariance, plus the common edge bias along ``outward``
        and ``corner_floor_px`` per coordinate (None: use ``corner_sigma_px``)."""
        cfg = self.config
        if not cfg.edge_covariance or det.edges is None:
            return None
        g = det.edges.outward
        return (det.edges.covariance + cfg.edge_bias_px**2 * np.outer(g, g)
                + cfg.corner_floor_px**2 * np.eye(8))

    def _is_jump(self, stamp_ns: int, camera_T_marker: NDArray[np.float64]) -> bool:
        assert self._last is not None
        last_stamp, last_T = self._last
        cfg = self.config
        dt = max(stamp_ns - last_stamp, 0) * 1e-9
        moved = float(np.linalg.norm(camera_T_marker[:3, 3] - last_T[:3, 3]))
        turned = float(np.linalg.norm(cv2.Rodrigues(last_T[:3, :3].T @ camera_T_marker[:3, :3])[0]))
        return (moved > cfg.max_speed_m_s * dt + cfg.jump_margin_m
                or turned > cfg.max_angular_speed_rad_s * dt + cfg.jump_margin_rad)


def _reprojection_rms(camera_T_marker: NDArray[np.float64], corners: NDArray[np.float64],
                      side_m: float, intr: CameraIntrinsics) -> float:
    px, _ = cv2.projectPoints(marker_object_points(side_m), cv2.Rodrigues(
        camera_T_marker[:3, :3])[0], camera_T_marker[:3, 3], intr.camera_matrix,
        intr.dist_coeffs)
    return float(np.sqrt(np.mean(np.sum((px.reshape(4, 2) - corners) ** 2, axis=1))))
