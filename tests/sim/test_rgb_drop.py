"""The renderer drops the alpha channel with OpenCV (vision_rc.sim.renderer._rgb): the same
bytes as numpy's ``rgba[:, :, :3]``, contiguous, for a frame and for odd window sizes."""

from __future__ import annotations

import numpy as np

from vision_rc.sim.renderer import _rgb


def test_dropping_alpha_keeps_every_rgb_byte() -> None:
    rng = np.random.default_rng(9)
    for h, w in ((480, 640), (37, 250), (1, 1), (96, 800)):
        rgba = rng.integers(0, 256, size=(h, w, 4), dtype=np.uint8)
        rgb = _rgb(rgba)
        assert rgb.shape == (h, w, 3) and rgb.dtype == np.uint8
        assert rgb.flags.c_contiguous and rgb.flags.writeable
        assert rgb.tobytes() == np.ascontiguousarray(rgba[:, :, :3]).tobytes()
