"""The cell's RGB-D camera and the ArUco marker it watches, rendered by PyBullet.

:class:`RGBDCamera` renders RGB and metric depth (metres along the optical axis) from a
pose ``world_T_camera`` given in the OpenCV optical frame (x right, y down, z forward),
with the intrinsics of :class:`CameraIntrinsics` (ROS ``camera_info`` YAML in calib/).
PyBullet's rasteriser does not put the principal point where a textbook OpenGL
projection says it should (TinyRenderer lands half a pixel off in v); the camera
measures nothing at run time but renders through a projection that is corrected by the
renderer's measured offset, so the intrinsics it publishes are the ones it renders with
(``tests/vision/test_vision_camera.py`` projects known 3-D points to check this).

TinyRenderer point-samples each pixel at its centre, with no anti-aliasing: an edge that
runs along the pixel grid then carries no sub-pixel information and the marker's corners
quantise to whole pixels. A real sensor integrates light over each pixel's area. The
camera models that where it matters, on the markers' outlines: every
:class:`MarkerVisual` in its client (found through PyBullet user data on the marker's
body, so the scene says where its fine detail is) is rendered again in bands along the
edges of its black square (or a window around the whole quad) at ``supersample`` times
the resolution, through a projection of the same intrinsics scaled to that window,
and box-filtered back down (``cv2.INTER_AREA`` on whole blocks is the exact pixel-area
mean). The fine render runs in a private DIRECT client that holds only copies of the
markers (TinyRenderer's cost grows with the projected size of every triangle in view,
and a window zoomed 30x onto the flange made the robot's meshes cost 35 ms a frame);
its pixels replace a frame pixel only where the marker covers the whole pixel and the
frame's own depth there is the marker's (nothing in front of it). The code cells, the
quad's outer rim, the rest of the frame and the depth image stay point-sampled at pixel
centres.

The marker it supersamples is :class:`~vision_rc.sim.marker.MarkerVisual`; its noise model
is :class:`~vision_rc.sim.camera_noise.CameraNoise`; a camera looking at one free-floating
marker for the tracker's tests is :class:`~vision_rc.sim.marker_scene.FloatingMarkerScene`.
"""

from __future__ import annotations

import base64
import json
import weakref
from dataclasses import dataclass

import cv2
import numpy as np
import pybullet as pb
from numpy.typing import NDArray

from vision_rc.errors import ConfigError
from vision_rc.sim.camera_noise import CameraNoise
from vision_rc.sim.marker import MARKER_USER_DATA_KEY, textured_quad
from vision_rc.transforms import as_transform, invert, transform_from_pos_quat
from vision_rc.vision.frames import RGBDFrame
from vision_rc.vision.intrinsics import CameraIntrinsics
from vision_rc.vision.markers import aruco_dictionary

__all__ = [
    "RENDERER_PIXEL_OFFSET",
    "SUPERSAMPLE",
    "SUPERSAMPLE_PASSES",
    "CameraIntrinsics",
    "CameraNoise",
    "RGBDCamera",
    "RGBDFrame",
    "aruco_dictionary",
]

#: Where PyBullet's rasteriser puts a point relative to the OpenCV pinhole model
#: (u_rendered - u_ideal, v_rendered - v_ideal), in pixels, per renderer, for a
#: projection built with pixel centres at integer coordinates. Measured with
#: ``tests/vision/test_vision_camera.py::test_renderer_offset_is_what_the_camera_corrects``
#: (area centroids of rendered squares against their projected polygons).
RENDERER_PIXEL_OFFSET: dict[int, tuple[float, float]] = {
    pb.ER_TINY_RENDERER: (0.5, -0.5),
}

_OPTICAL_T_GL = np.diag([1.0, -1.0, -1.0, 1.0])  # OpenGL camera: x right, y up, z back

#: Pixel-area integration factor on the markers (``supersample`` x ``supersample`` point
#: samples averaged per pixel). Measured with ``benchmarks/bench_tracker.py`` (grid
#: alignment table): see benchmarks/RESULTS.md.
SUPERSAMPLE = 4

#: The fine render is made this many times, its samples shifted along the pixel diagonal
#: by ``1 / (passes k)`` of a pixel from one pass to the next, symmetric about the pixel
#: centre. One pass of k x k samples resolves an edge that runs along the pixel grid to
#: only 1 / k of a pixel (its coverage takes k + 1 values): a marker whose edges are
#: nearly grid-aligned -- where the learning puts it -- then has its in-plane angle
#: quantised (about 0.08 deg of noise about the optical axis at the demo's view, 0.01 deg
#: when it is 2.5 deg off the grid). Two passes halve that step.
SUPERSAMPLE_PASSES = 2
#: Depth agreement (m) between the frame and the marker copy for a pixel to be replaced.
_OCCLUSION_TOLERANCE_M = 2e-3

#: Margin (pixels) of a supersampled window beyond the projected quad.
_WINDOW_MARGIN_PX = 3
#: Half width (pixels) of the supersampled band along each edge of the black square:
#: the detector's +-2.5 px edge profiles, the 0.5 px blur and a pixel to spare.
_BAND_PX = 4


def _rgb(rgba: NDArray[np.uint8]) -> NDArray[np.uint8]:
    """The RGB channels of an (H, W, 4) RGBA image as a contiguous (H, W, 3) copy (OpenCV's
    channel drop: the same bytes as ``rgba[:, :, :3]``, many times faster than numpy's
    strided copy)."""
    out: NDArray[np.uint8] = np.asarray(cv2.cvtColor(rgba, cv2.COLOR_RGBA2RGB), dtype=np.uint8)
    return out


def _area(box: tuple[int, int, int, int]) -> int:
    return max(box[2] - box[0], 0) * max(box[3] - box[1], 0)


def _gl_projection(fx: float, fy: float, cx: float, cy: float, width: int, height: int,
                   near: float, far: float, offset_px: tuple[float, float]) -> list[float]:
    """Column-major OpenGL projection that renders pixel centres at OpenCV coordinates.

    The principal point is shifted by ``-offset_px`` (pixels of the image rendered) so
    that a renderer which lands ``offset_px`` away from the textbook mapping ends up
    exactly on ``(fx, fy, cx, cy)``.
    """
    w, h = width, height
    cx -= offset_px[0]
    cy -= offset_px[1]
    proj = np.array([
        [2 * fx / w, 0.0, 1.0 - 2 * (cx + 0.5) / w, 0.0],
        [0.0, 2 * fy / h, 2 * (cy + 0.5) / h - 1.0, 0.0],
        [0.0, 0.0, -(far + near) / (far - near), -2 * far * near / (far - near)],
        [0.0, 0.0, -1.0, 0.0],
    ])
    return [float(x) for x in proj.T.ravel()]


@dataclass(frozen=True)
class _Window:
    """Pixels [u0, u1) x [v0, v1) of the frame, rendered ``k`` times finer."""

    u0: int
    v0: int
    u1: int
    v1: int
    projections: tuple[list[float], ...]  # one per pass
    marker_body: int = -1  # the marker in the camera's client; -1: the whole scene


def _disconnect(client_id: int) -> None:
    if pb.isConnected(client_id):
        pb.disconnect(client_id)


class RGBDCamera:
    """A PyBullet RGB-D camera at ``world_T_camera`` (OpenCV optical frame).

    ``render()`` returns an :class:`RGBDFrame`; noise draws from ``rng`` so the same seed
    gives the same frames. ``renderer`` is ``pb.ER_TINY_RENDERER`` (headless, default)
    or ``pb.ER_BULLET_HARDWARE_OPENGL`` where an EGL context has been loaded by the
    caller; an offset for a renderer that was not measured is a ConfigError, since the
    published intrinsics would then be unverified. (Here the EGL plugin loads, on Mesa
    llvmpipe, but its shape converter cannot take the marker's in-memory mesh, "issue
    extracting mesh from COLLADA/STL file", so TinyRenderer is the renderer.)

    ``supersample`` (default :data:`SUPERSAMPLE`) is the pixel-area integration on the
    markers (1 = point samples everywhere, the bare renderer); ``supersample_region``
    ``"markers"`` renders a window around each :class:`MarkerVisual` in view that finely,
    ``"frame"`` the whole RGB image (the reference the windows are checked against).
    """

    def __init__(self, client_id: int, intrinsics: CameraIntrinsics,
                 world_T_camera: NDArray[np.float64], noise: CameraNoise | None = None,
                 rng: np.random.Generator | None = None, *, near_m: float = 0.05,
                 far_m: float = 10.0, renderer: int = pb.ER_TINY_RENDERER,
                 pixel_offset: tuple[float, float] | None = None,
                 light_ambient: float = 0.75, light_diffuse: float = 0.25,
                 supersample: int = SUPERSAMPLE,
                 supersample_region: str = "markers",
                 supersample_passes: int = SUPERSAMPLE_PASSES) -> None:
        if any(abs(d) > 0 for d in intrinsics.distortion):
            raise ConfigError("the renderer is a pinhole camera: give intrinsics with zero "
                              f"distortion, got {intrinsics.distortion}")
        if not 0 < near_m < far_m:
            raise ConfigError(f"need 0 < near_m < far_m, got near_m={near_m} far_m={far_m}")
        if not (isinstance(supersample, int | np.integer) and 1 <= supersample <= 16):
            raise ConfigError(f"supersample must be a whole factor 1..16, got {supersample!r}")
        if supersample_region not in ("markers", "frame"):
            raise ConfigError("supersample_region must be 'markers' or 'frame', got "
                              f"{supersample_region!r}")
        if pixel_offset is None:
            if renderer not in RENDERER_PIXEL_OFFSET:
                raise ConfigError(f"renderer {renderer} has no measured pixel offset; pass "
                                  "pixel_offset=(du, dv) measured for it")
            pixel_offset = RENDERER_PIXEL_OFFSET[renderer]
        self.client_id = client_id
        self.intrinsics = intrinsics
        self.noise = noise if noise is not None else CameraNoise()
        self.rng = rng if rng is not None else np.random.default_rng(0)
        self.near_m, self.far_m = near_m, far_m
        self.renderer = renderer
        self.pixel_offset = pixel_offset
        self.light_ambient, self.light_diffuse = light_ambient, light_diffuse
        if not (isinstance(supersample_passes, int | np.integer)
                and 1 <= supersample_passes <= 8):
            raise ConfigError("supersample_passes must be a whole number 1..8, got "
                              f"{supersample_passes!r}")
        self.supersample = int(supersample)
        self.supersample_region = supersample_region
        self.supersample_passes = int(supersample_passes)
        self._detail_client = -1  # private DIRECT client with copies of the markers
        # marker body -> (its copy, half side of the quad, of the black square) in m
        self._detail_copies: dict[int, tuple[int, float, float]] = {}
        self._finalizer: weakref.finalize[[int], RGBDCamera] | None = None
        self._projection = _gl_projection(intrinsics.fx, intrinsics.fy, intrinsics.cx,
                                          intrinsics.cy, intrinsics.width, intrinsics.height,
                                          near_m, far_m, pixel_offset)
        self.world_T_camera = np.eye(4)
        self._view: list[float] = []
        self.set_pose(world_T_camera)

    def set_pose(self, world_T_camera: NDArray[np.float64]) -> None:
        """Move the camera (OpenCV optical frame in world coordinates)."""
        self.world_T_camera = as_transform(world_T_camera, "world_T_camera")
        gl_T_world = invert(self.world_T_camera @ _OPTICAL_T_GL)
        self._view = [float(x) for x in gl_T_world.T.ravel()]

    def _get_image(self, width: int, height: int, projection: list[float],
                   client_id: int | None = None
                   ) -> tuple[NDArray[np.uint8], NDArray[np.float32]]:
        """(RGBA (H, W, 4), OpenGL depth buffer (H, W)) from the renderer."""
        cid = self.client_id if client_id is None else client_id
        _, _, rgba, depth_buffer, _ = pb.getCameraImage(
            width, height, viewMatrix=self._view, projectionMatrix=projection,
            renderer=self.renderer, flags=pb.ER_NO_SEGMENTATION_MASK, shadow=0,
            lightDirection=[float(-x) for x in self.world_T_camera[:3, 2]],  # headlight
            lightAmbientCoeff=self.light_ambient, lightDiffuseCoeff=self.light_diffuse,
            lightSpecularCoeff=0.0, physicsClientId=cid)
        rgba = np.reshape(np.asarray(rgba, dtype=np.uint8), (height, width, 4))
        buf = np.reshape(np.asarray(depth_buffer, dtype=np.float32), (height, width))
        return rgba, buf

    def _window(self, u0: int, v0: int, u1: int, v1: int) -> _Window:
        """The projection that renders frame pixels [u0, u1) x [v0, v1) k times finer.

        Fine pixel j of the window has its centre at frame u = u0 - 0.5 + (j + 0.5) / k,
        so the window's principal point is k (cx - u0 + 0.5) - 0.5 (same for v), and
        the k x k block of fine pixels under a frame pixel covers exactly its area.
        """
        k, intr, passes = self.supersample, self.intrinsics, self.supersample_passes
        projections = []
        for i in range(passes):
            # pass i samples at +(i + 0.5) / passes - 0.5 of a fine pixel, along the diagonal
            shift = 0.5 - (i + 0.5) / passes
            projections.append(_gl_projection(
                k * intr.fx, k * intr.fy, k * (intr.cx - u0 + 0.5) - 0.5 + shift,
                k * (intr.cy - v0 + 0.5) - 0.5 + shift, k * (u1 - u0), k * (v1 - v0),
                self.near_m, self.far_m, self.pixel_offset))
        return _Window(u0, v0, u1, v1, tuple(projections))

    def detail_windows(self) -> list[_Window]:
        """The windows this frame supersamples: the whole frame, or one per marker in view.

        A marker is any body in this client that carries :data:`MARKER_USER_DATA_KEY`
        (every :class:`MarkerVisual`). Its windows are four bands, ``_BAND_PX`` either
        side of each projected edge of the black square (what a detector's corners are
        fitted to), or, where those would cover more than the quad (a marker turned
        towards 45 deg in the image), the bounding box of the whole quad plus a few
        pixels; clipped to the image. A quad that reaches behind the near plane gets none.
        Inside the black square the code cells stay point-sampled (the cost of the fine
        render is per textured pixel, about 150 ns here).
        """
        intr, cid = self.intrinsics, self.client_id
        if self.supersample == 1:
            return []
        if self.supersample_region == "frame":
            return [self._window(0, 0, intr.width, intr.height)]
        camera_T_world = invert(self.world_T_camera)
        windows = []
        for i in range(pb.getNumBodies(physicsClientId=cid)):
            body = pb.getBodyUniqueId(i, physicsClientId=cid)
            if body not in self._detail_copies:
                key = pb.getUserDataId(body, MARKER_USER_DATA_KEY, physicsClientId=cid)
                if key < 0:
                    continue
                self._copy_marker(body, pb.getUserData(key, physicsClientId=cid))
            _, half, outline_half = self._detail_copies[body]
            pos, quat = pb.getBasePositionAndOrientation(body, physicsClientId=cid)
            camera_T_quad = camera_T_world @ transform_from_pos_quat(pos, quat)
            corners = np.array([[-half, half, 0.0], [half, half, 0.0], [half, -half, 0.0],
                                [-half, -half, 0.0]])
            in_camera = corners @ camera_T_quad[:3, :3].T + camera_T_quad[:3, 3]
            if np.any(in_camera[:, 2] <= self.near_m):
                continue
            quad = [self._box(intr.project(in_camera), _WINDOW_MARGIN_PX)]
            outline = intr.project(corners * (outline_half / half) @ camera_T_quad[:3, :3].T
                                   + camera_T_quad[:3, 3])
            bands = [self._box(outline[[j, (j + 1) % 4]], _BAND_PX) for j in range(4)]
            chosen = bands if sum(map(_area, bands)) < _area(quad[0]) else quad
            for u0, v0, u1, v1 in chosen:
                if u1 > u0 and v1 > v0:
                    win = self._window(u0, v0, u1, v1)
                    windows.append(_Window(u0, v0, u1, v1, win.projections, body))
        return windows

    def _box(self, uv: NDArray[np.float64], margin_px: int) -> tuple[int, int, int, int]:
        """Whole-pixel bounding box [u0, u1) x [v0, v1) of ``uv`` plus a margin, clipped."""
        lo = np.floor(uv.min(axis=0)).astype(int) - margin_px
        hi = np.ceil(uv.max(axis=0)).astype(int) + margin_px + 1
        w, h = self.intrinsics.width, self.intrinsics.height
        return (max(int(lo[0]), 0), max(int(lo[1]), 0), min(int(hi[0]), w),
                min(int(hi[1]), h))

    def _copy_marker(self, body: int, user_data: bytes | str) -> None:
        """Put a copy of the marker ``body`` (from its user data) in the detail client."""
        try:
            spec = json.loads(user_data)
            half = float(spec["half_m"])
            outline_half = float(spec["outline_half_m"])
            png = np.frombuffer(base64.b64decode(spec["texture_png"]), dtype=np.uint8)
            texture = cv2.imdecode(png, cv2.IMREAD_COLOR)
        except (ValueError, KeyError, TypeError) as exc:
            raise ConfigError(f"body {body} carries {MARKER_USER_DATA_KEY!r} user data that "
                              f"is not a marker quad ({exc!r})") from exc
        if texture is None or not 0 < outline_half < half:
            raise ConfigError(f"body {body}: marker user data without a texture or size")
        if self._detail_client < 0:
            self._detail_client = pb.connect(pb.DIRECT)
            self._finalizer = weakref.finalize(self, _disconnect, self._detail_client)
        rgb: NDArray[np.uint8] = np.asarray(cv2.cvtColor(texture, cv2.COLOR_BGR2RGB),
                                            dtype=np.uint8)
        copy = textured_quad(self._detail_client, half, rgb)
        self._detail_copies[body] = (copy, half, outline_half)

    def close(self) -> None:
        """Release the detail client (the camera's client belongs to its owner)."""
        if self._finalizer is not None:
            self._finalizer()
        self._detail_client, self._detail_copies, self._finalizer = -1, {}, None

    def _render_window(self, win: _Window, rgb: NDArray[np.uint8],
                       z: NDArray[np.float32]) -> None:
        """Replace ``rgb`` pixels of ``win`` by their pixel-area means, in place."""
        k = self.supersample
        ww, wh = win.u1 - win.u0, win.v1 - win.v0
        frame = (slice(win.v0, win.v1), slice(win.u0, win.u1))
        if win.marker_body < 0:  # the whole scene at k x
            total = np.zeros((wh, ww, 3), dtype=np.float32)
            for projection in win.projections:
                fine, _ = self._get_image(k * ww, k * wh, projection)
                total += cv2.resize(_rgb(fine).astype(np.float32), (ww, wh),
                                    interpolation=cv2.INTER_AREA)
            rgb[frame] = np.rint(total / len(win.projections)).astype(np.uint8)
            return
        copy = self._detail_copies[win.marker_body][0]
        pos, quat = pb.getBasePositionAndOrientation(win.marker_body,
                                                     physicsClientId=self.client_id)
        pb.resetBasePositionAndOrientation(copy, pos, quat,
                                           physicsClientId=self._detail_client)
        total = np.zeros((wh, ww, 3), dtype=np.float32)
        replace = np.ones((wh, ww), dtype=bool)
        for projection in win.projections:
            fine, buf = self._get_image(k * ww, k * wh, projection, self._detail_client)
            hit = buf < 1.0
            coverage = cv2.resize(hit.astype(np.float32), (ww, wh),
                                  interpolation=cv2.INTER_AREA)
            # the copy's depth at the frame pixel centres (the block mean of a plane)
            fine_z = self._metric_depth(buf)
            fine_z[~hit] = 0.0
            copy_z = cv2.resize(fine_z, (ww, wh), interpolation=cv2.INTER_AREA)
            replace &= (coverage > 1.0 - 1e-6) & (np.abs(z[frame] - copy_z)
                                                   < _OCCLUSION_TOLERANCE_M)
            total += cv2.resize(_rgb(fine).astype(np.float32), (ww, wh),
                                interpolation=cv2.INTER_AREA)
        mean = np.rint(total / len(win.projections)).astype(np.uint8)
        rgb[frame][replace] = mean[replace]

    def _metric_depth(self, buf: NDArray[np.float32]) -> NDArray[np.float32]:
        """Metres along z from an OpenGL depth buffer (0 where nothing was hit)."""
        near, far = np.float32(self.near_m), np.float32(self.far_m)
        z = np.multiply(buf, far - near)  # z = far near / (far - (far - near) buf)
        np.subtract(far, z, out=z)
        np.divide(far * near, z, out=z)
        z[buf >= 1.0] = 0.0  # background: no return
        return z

    def render_clean(self) -> tuple[NDArray[np.uint8], NDArray[np.float32]]:
        """Noise-free RGB (H, W, 3) and metric depth (H, W) of the current scene.

        RGB is pixel-area integrated in :meth:`detail_windows` (``supersample`` x
        ``supersample`` samples per pixel), point-sampled elsewhere; depth is the
        renderer's value at each pixel centre, metres along z, 0 where nothing is hit.
        """
        w, h = self.intrinsics.width, self.intrinsics.height
        rgba, buf = self._get_image(w, h, self._projection)
        rgb = _rgb(rgba)
        z = self._metric_depth(buf)
        for win in self.detail_windows():
            self._render_window(win, rgb, z)
        return rgb, z

    def render(self, stamp_ns: int = 0, cycle: int | None = None,
               via_index: int | None = None, *,
               rng: np.random.Generator | None = None) -> RGBDFrame:
        """Render one noisy frame; its noise is drawn from ``rng`` (the frame's own
        generator, :func:`~vision_rc.sim.camera_noise.frame_rng`), else from this
        camera's shared generator."""
        rgb, depth = self.render_clean()
        rgb, depth = self.noise.apply(rgb, depth, self.rng if rng is None else rng)
        return RGBDFrame(rgb, depth, self.intrinsics, self.world_T_camera.copy(),
                         stamp_ns, cycle, via_index)
