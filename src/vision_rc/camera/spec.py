"""``--source SOURCE`` -> a :class:`~vision_rc.camera.source.FrameSource`.

=====================================  ==============================================
``realsense``                          the first RealSense found (live)
``realsense:SERIAL``                   the RealSense with that serial number (live)
``realsense-file:PATH``                a RealSense recording (.bag or .db3), played
                                       frame by frame through the same pipeline
``video:PATH``                         a video file (RGB only; needs --camera-info)
``video:INDEX``                        capture device INDEX, e.g. ``video:0`` (RGB only;
                                       needs --camera-info)
``images:GLOB[,depth=GLOB]``           image files in name order; optional depth images,
``[,depth_scale=S][,fps=F]``           16-bit counts of S m (default 0.001) or float
                                       metres; stamps i / F (default 30 Hz); needs
                                       --camera-info. No commas inside the globs.
=====================================  ==============================================
"""

from __future__ import annotations

from vision_rc.camera.source import FrameSource, SourceKind, load_camera_info
from vision_rc.errors import ConfigError
from vision_rc.vision.intrinsics import CameraIntrinsics, load_camera

__all__ = ["SOURCE_HELP", "open_source", "parse_images_spec"]

SOURCE_HELP = (
    "where the frames come from: realsense | realsense:SERIAL (a live Intel RealSense) | "
    "realsense-file:PATH (a .bag/.db3 recording) | video:PATH | video:INDEX (cv2, RGB "
    "only) | images:GLOB[,depth=GLOB][,depth_scale=S][,fps=F] (image files in name order; "
    "depth images of 16-bit counts of S m, default 0.001, or float32 metres; stamps i/F, "
    "default 30 Hz; no commas in the globs), e.g. "
    "images:rgb/*.png,depth=depth/*.png,depth_scale=0.001")

_IMAGE_OPTIONS = ("depth", "depth_scale", "fps")


def parse_images_spec(rest: str) -> tuple[str, dict[str, str]]:
    """``GLOB[,key=value...]`` -> the colour glob and the options (checked names)."""
    parts = rest.split(",")
    rgb_glob, options = parts[0], {}
    if not rgb_glob:
        raise ConfigError("images: needs a glob of colour images, e.g. images:rgb/*.png")
    for part in parts[1:]:
        name, sep, value = part.partition("=")
        if not sep or name not in _IMAGE_OPTIONS or not value:
            raise ConfigError(f"images: option {part!r}; expected one of "
                              f"{', '.join(o + '=...' for o in _IMAGE_OPTIONS)} after the "
                              "glob, separated by commas")
        if name in options:
            raise ConfigError(f"images: option {name} given twice")
        options[name] = value
    return rgb_glob, options


def _number(options: dict[str, str], name: str, default: float) -> float:
    try:
        return float(options.get(name, default))
    except ValueError:
        raise ConfigError(f"images: {name}={options[name]!r} is not a number") from None


def open_source(spec: str, camera_info: str | None = None) -> FrameSource:
    """Open the source ``spec`` names (see the module's table); ``camera_info`` is the
    ``--camera-info`` path (required for video and images, optional for a RealSense,
    whose own intrinsics it then replaces)."""
    kind_text, _, rest = spec.partition(":")
    try:
        kind = SourceKind(kind_text)
    except ValueError:
        raise ConfigError(f"--source {spec!r}: unknown source kind {kind_text!r}; expected "
                          f"one of {', '.join(k.value for k in SourceKind)} (e.g. "
                          "realsense, video:0, images:rgb/*.png)") from None
    if kind in (SourceKind.REALSENSE, SourceKind.REALSENSE_FILE):
        from vision_rc.camera.realsense import RealSenseSource

        intr: CameraIntrinsics | None = (load_camera(camera_info) if camera_info is not None
                                         else None)
        if kind is SourceKind.REALSENSE_FILE:
            if not rest:
                raise ConfigError("realsense-file: needs a path, e.g. "
                                  "realsense-file:recording.bag")
            return RealSenseSource(file=rest, intrinsics=intr)
        return RealSenseSource(serial=rest or None, intrinsics=intr)
    if not rest:
        example = ("video:0 or video:clip.mp4" if kind is SourceKind.VIDEO
                   else "images:rgb/*.png")
        raise ConfigError(f"{kind.value}: needs a target after the colon, e.g. {example}")
    if kind is SourceKind.VIDEO:
        from vision_rc.camera.video import VideoSource

        return VideoSource(rest, load_camera_info(camera_info, kind))
    from vision_rc.camera.images import DEFAULT_DEPTH_SCALE_M, ImageSource

    rgb_glob, options = parse_images_spec(rest)
    return ImageSource(rgb_glob, load_camera_info(camera_info, kind),
                       depth_glob=options.get("depth"),
                       depth_scale_m=_number(options, "depth_scale", DEFAULT_DEPTH_SCALE_M),
                       fps=_number(options, "fps", 30.0))
