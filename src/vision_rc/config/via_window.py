"""Which frames measure a via-point: the launch file's ``[tracker]`` and ``[sim]`` settings.

Two ways, chosen in ``[tracker]`` (docs/architecture.md §4, "a free-running camera"):

* ``via_tolerance_ms`` -- the **nearest** frame within this of each via-point instant is
  its measurement (default: half the camera's frame period, measured from the stamps);
* ``via_window_ms`` -- **every** frame within this of the instant is measured, each
  against the desired path at its own instant, and their errors are fused into one
  (:func:`vision_rc.task.via_frames.fuse_window`). Averaging the frames of a window takes
  out most of the single frame's noise and, because the marker moves across the pixel
  grid between them, much of the bias a single pose has (benchmarks/RESULTS.md §1.1).

With ``via_window_ms`` set, a sim that is the cell's camera renders, besides the frame on
each instant, frames every ``1 / [sim] via_frame_rate_hz`` (default 30 Hz, a real RGB-D
camera's rate) out to the window's edges -- the frames a real camera would have given.
"""

from __future__ import annotations

from vision_rc.config.launch import LaunchFile
from vision_rc.config.validate import number, table
from vision_rc.errors import ConfigError

__all__ = ["DEFAULT_VIA_FRAME_RATE_HZ", "via_frame_period_samples", "via_tolerance_ns",
           "via_window_ns"]

#: the sim's frames in a via-point window come at a real RGB-D camera's rate
DEFAULT_VIA_FRAME_RATE_HZ = 30.0


def via_tolerance_ns(launch: LaunchFile) -> int | None:
    """``[tracker] via_tolerance_ms`` in ns (None: not set, half the camera's frame
    period measured from the frames' stamps)."""
    where = f"{launch.path} [tracker]"
    settings = table(launch.raw, "tracker", where)
    if "via_tolerance_ms" not in settings:
        return None
    return round(number(settings, "via_tolerance_ms", 0.0, where, 0.0) * 1e6)


def via_window_ns(launch: LaunchFile) -> int:
    """``[tracker] via_window_ms`` in ns: the half-width of the window of frames fused into
    one via-point measurement (0: not set, the nearest frame alone).

    Refused: a window of half a knot span or more (two windows would share frames), and a
    window together with ``via_tolerance_ms`` (the two are different ways to choose).
    """
    where = f"{launch.path} [tracker]"
    settings = table(launch.raw, "tracker", where)
    if "via_window_ms" not in settings:
        return 0
    window_ms = number(settings, "via_window_ms", 0.0, where, 0.0)
    knot_ms = launch.schedule.knot_ns * 1e-6
    if not window_ms < knot_ms / 2:
        raise ConfigError(f"{where}: via_window_ms = {window_ms:g} ms; it must be less than "
                          f"half the knot span ({knot_ms / 2:g} ms), else one frame would be "
                          "in two via-points' windows (67 ms takes the 5 frames of a 30 Hz "
                          "camera)")
    if window_ms > 0 and "via_tolerance_ms" in settings:
        raise ConfigError(f"{where}: via_window_ms and via_tolerance_ms are both set; set one "
                          "(via_window_ms: every frame of the window is fused; "
                          "via_tolerance_ms: the nearest frame alone)")
    return round(window_ms * 1e6)


def via_frame_period_samples(launch: LaunchFile) -> int:
    """Samples between the sim's frames in a via-point window (``[sim]
    via_frame_rate_hz``, default :data:`DEFAULT_VIA_FRAME_RATE_HZ`)."""
    where = f"{launch.path} [sim]"
    rate = number(table(launch.raw, "sim", where), "via_frame_rate_hz",
                  DEFAULT_VIA_FRAME_RATE_HZ, where, 0.0)
    Ts = launch.cell_config.Ts
    if not rate > 0 or rate * Ts > 1.0:
        raise ConfigError(f"{where}: via_frame_rate_hz = {rate:g}; it must be > 0 and at most "
                          f"the controller's rate {1 / Ts:g} Hz")
    return max(1, round(1.0 / (rate * Ts)))
