"""Real camera sources for the ``camera`` service (:mod:`vision_rc.services.camera`).

One module per kind of source, each a :class:`~vision_rc.camera.source.FrameSource`
yielding :class:`~vision_rc.camera.source.CameraFrame` (colour, metric depth aligned to
it or None, intrinsics, device stamp):

- :mod:`~vision_rc.camera.realsense`: a RealSense, live or a recording (``pyrealsense2``);
- :mod:`~vision_rc.camera.video`: a video file or capture device (``cv2``, RGB only);
- :mod:`~vision_rc.camera.images`: image files with optional depth images;
- :mod:`~vision_rc.camera.spec`: the ``--source`` syntax;
- :mod:`~vision_rc.camera.clock`: device time -> the cell's clock;
- :mod:`~vision_rc.camera.recording`: frames -> a RealSense recording (the SDK's recorder).

Nothing heavy (no ``pyrealsense2``) is imported here.
"""

from vision_rc.camera.source import CameraFrame, FrameSource, SourceKind

__all__ = ["CameraFrame", "FrameSource", "SourceKind"]
