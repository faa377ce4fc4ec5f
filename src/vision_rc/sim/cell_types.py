"""What the simulated cell hands out and takes in besides arrays: the truth at a sample,
the trace of a run, the measurement faults it injects, and the refusal of a chunk."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from vision_rc.errors import ConfigError, ShapeError, VisionRCError

__all__ = ["CameraFaults", "CellTrace", "CellTruth", "SetpointError"]

FloatArray = NDArray[np.float64]


class SetpointError(VisionRCError, ValueError):
    """A setpoint chunk was refused (limits, shape, continuity); nothing was buffered."""


@dataclass(frozen=True)
class CellTruth:
    """The true state at one sample (scoring only; the rc never sees it)."""

    sample: int
    stamp_ns: int
    link_positions: FloatArray
    base_T_flange: FloatArray
    task_T_flange: FloatArray
    task_T_marker: FloatArray


@dataclass(frozen=True)
class CellTrace:
    """Per-sample record of a :meth:`Cell.run`: row ``i`` is the state at sample
    ``start + i`` (encoders and link angles) and the setpoint applied from it."""

    start: int
    encoders: FloatArray
    link_positions: FloatArray
    setpoints: FloatArray


@dataclass(frozen=True)
class CameraFaults:
    """Measurement faults the cell injects (fault injection; every one off by default).

    ``marker_hidden_share``: the probability that a render shows no marker (drawn per
    render from the cell's own generator). ``bump_at_sample``: from this sample on the
    true camera pose is ``world_T_camera @ camera_T_bumped`` (None: never bumped).
    """

    marker_hidden_share: float = 0.0
    bump_at_sample: int | None = None
    camera_T_bumped: FloatArray | None = None

    def __post_init__(self) -> None:
        if not 0.0 <= self.marker_hidden_share <= 1.0:
            raise ConfigError(f"marker_hidden_share must be in [0, 1], got "
                              f"{self.marker_hidden_share}")
        if self.bump_at_sample is not None and self.bump_at_sample < 0:
            raise ConfigError(f"bump_at_sample must be >= 0, got {self.bump_at_sample}")
        if self.camera_T_bumped is not None:
            T = np.asarray(self.camera_T_bumped, dtype=float)
            if T.shape != (4, 4) or not np.isfinite(T).all():
                raise ShapeError(f"camera_T_bumped must be a finite (4, 4) transform, got "
                                 f"{T.shape}")
