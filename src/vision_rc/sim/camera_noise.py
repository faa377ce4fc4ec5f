"""The noise of the simulated RGB-D camera (:class:`CameraNoise`): what a structured-light
sensor of the Xtion class adds to a clean render, and the generator each frame draws it
from (:func:`frame_rng`: seeded by the run's camera stream and the frame's sample, so a
frame's noise does not depend on how many other frames were rendered before it)."""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray
from scipy.special import ndtri

from vision_rc.errors import ConfigError

__all__ = ["CameraNoise", "frame_rng"]


@dataclass(frozen=True)
class CameraNoise:
    """Sensor noise of an RGB-D camera like the Xtion (all zero = a perfect sensor).

    RGB: optical blur (Gaussian, ``blur_sigma_px``) then additive Gaussian pixel noise of
    ``pixel_sigma`` grey levels, rounded to uint8. Depth: Gaussian with
    ``sigma = depth_sigma_m + depth_sigma_per_m2 * z**2`` (structured-light disparity
    noise grows with z^2), then quantized in disparity: ``1 / (q z)`` is rounded to whole
    steps with ``q = depth_step_per_m2``, which makes the depth step about ``q * z**2``
    (0 = no quantization); pixels beyond ``max_range_m`` or
    nearer than ``min_range_m`` read 0 (no return), as the sensor reports them.
    """

    pixel_sigma: float = 0.0
    blur_sigma_px: float = 0.0
    depth_sigma_m: float = 0.0
    depth_sigma_per_m2: float = 0.0
    depth_step_per_m2: float = 0.0
    min_range_m: float = 0.0
    max_range_m: float = float("inf")

    def __post_init__(self) -> None:
        for name in ("pixel_sigma", "blur_sigma_px", "depth_sigma_m", "depth_sigma_per_m2",
                     "depth_step_per_m2", "min_range_m"):
            value = getattr(self, name)
            if not np.isfinite(value) or value < 0:
                raise ConfigError(f"CameraNoise.{name} must be finite and >= 0, got {value}")
        if self.pixel_sigma > 29.0:
            raise ConfigError(f"CameraNoise.pixel_sigma must be at most 29 grey levels (its "
                              f"4.3-sigma tail fits int8), got {self.pixel_sigma}")
        if not self.max_range_m > self.min_range_m:
            raise ConfigError(f"CameraNoise.max_range_m ({self.max_range_m}) must exceed "
                              f"min_range_m ({self.min_range_m})")

    @classmethod
    def xtion(cls) -> CameraNoise:
        """Noise levels of a structured-light RGB-D camera of the ASUS Xtion class.

        Depth: sigma about 1.5 mm + 1.2 mm/m^2 * z^2 (about 3 mm at 1.5 m) and a
        disparity step of 1/8 px on a 580 px, 75 mm baseline (about 2.9 mm/m^2 * z^2);
        RGB: 2 grey levels of noise and a 0.5 px blur; range 0.5-3.5 m.
        """
        return cls(pixel_sigma=2.0, blur_sigma_px=0.5, depth_sigma_m=1.5e-3,
                   depth_sigma_per_m2=1.2e-3, depth_step_per_m2=1.0 / (580.0 * 0.075 * 8),
                   min_range_m=0.5, max_range_m=3.5)

    def apply(self, rgb: NDArray[np.uint8], depth: NDArray[np.float32],
              rng: np.random.Generator) -> tuple[NDArray[np.uint8], NDArray[np.float32]]:
        """Noisy copies of a clean ``rgb`` (H, W, 3) and ``depth`` (H, W, metres).

        The RGB noise is drawn as its rounded values: for a whole grey level ``x``,
        ``rint(x + n) = x + rint(n)``, so one 16-bit uniform per sample through a table of
        ``rint(sigma * Phi^-1(u))`` (``_rounded_normal_table``) gives the same
        distribution as rounding a Gaussian draw, to 2^-16 in probability (tails cut at
        4.3 sigma), and ``cv2.add`` adds it with uint8 saturation in one pass. Depth works
        in float32 in place (the renderer's depth is float32; a float32 step at 3.5 m is
        0.2 um). Same generator state, same frames.
        """
        out_rgb: NDArray[Any] = rgb
        if self.blur_sigma_px > 0:
            out_rgb = cv2.GaussianBlur(rgb, (0, 0), self.blur_sigma_px)
        if self.pixel_sigma > 0:
            table = _rounded_normal_table(self.pixel_sigma)
            draws = rng.integers(0, table.size, size=out_rgb.shape, dtype=np.uint16)
            # saturating uint8 + int8 in one pass (the same as clip(rint(x + n), 0, 255))
            out_rgb = cv2.add(out_rgb, np.take(table, draws), dtype=cv2.CV_8U)
        z = np.array(depth, dtype=np.float32)  # a copy: the caller's depth stays clean
        returned = z > 0  # no return stays no return
        if self.depth_sigma_m > 0 or self.depth_sigma_per_m2 > 0:
            sigma = np.square(z)
            sigma *= np.float32(self.depth_sigma_per_m2)
            sigma += np.float32(self.depth_sigma_m)
            sigma *= rng.standard_normal(size=z.shape, dtype=np.float32)
            z += sigma
        if self.depth_step_per_m2 > 0:
            # disparity ~ 1/z is what the sensor counts in whole sub-pixel steps; z <= 0
            # gives no level (1/0 = inf levels -> z = 0, negative -> out of range below)
            with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
                z *= np.float32(self.depth_step_per_m2)
                np.reciprocal(z, out=z)
                np.rint(z, out=z)  # whole disparity levels
                z *= np.float32(self.depth_step_per_m2)
                np.reciprocal(z, out=z)
        returned &= (z >= self.min_range_m) & (z <= self.max_range_m)
        z *= returned
        return np.ascontiguousarray(out_rgb, dtype=np.uint8), z


def frame_rng(stream: np.random.Generator, *key: int) -> np.random.Generator:
    """The generator of one frame's noise: a child of ``stream``'s seed keyed by ``key``.

    ``key`` names the frame (the cell uses its sample and the count of frames rendered
    at that sample before it), so the same seed and key give the same noise whatever
    else was rendered: a lower free-running rate leaves the via-point frames as they
    were. ``stream`` is only read (its seed sequence), never advanced.
    """
    seed = stream.bit_generator.seed_seq
    if not isinstance(seed, np.random.SeedSequence):
        raise ConfigError("frame_rng needs a generator made from a seed (numpy's "
                          f"SeedSequence), got one seeded by {type(seed).__name__}")
    if any(k < 0 for k in key):
        raise ConfigError(f"frame_rng keys are whole numbers >= 0, got {key}")
    child = np.random.SeedSequence(seed.entropy, spawn_key=(*seed.spawn_key, *key),
                                   pool_size=seed.pool_size)
    return np.random.Generator(type(stream.bit_generator)(child))


@lru_cache(maxsize=8)
def _rounded_normal_table(sigma: float) -> NDArray[np.int8]:
    """``rint(sigma * Phi^-1((i + 0.5) / 2^16))`` for i in 0..2^16-1, clipped to int8."""
    u = (np.arange(1 << 16, dtype=np.float64) + 0.5) / (1 << 16)
    table: NDArray[np.int8] = np.clip(np.rint(sigma * ndtri(u)), -128, 127).astype(np.int8)
    table.flags.writeable = False
    return table
