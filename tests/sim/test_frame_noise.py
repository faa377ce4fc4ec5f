"""Each frame's camera noise comes from its own generator, seeded by the run's seed and the
frame's sample: a via-point frame reads the same whatever other frames were rendered (a
lower free-running camera rate leaves the via-point results as they were)."""

from __future__ import annotations

import numpy as np
import pytest

from vision_rc.apps.run import joint_via_points
from vision_rc.config.cell import CellConfig
from vision_rc.errors import ConfigError
from vision_rc.sim import Cell
from vision_rc.sim.camera_noise import frame_rng


def _via_frame(config: CellConfig, seed: int, extra_renders: int):
    vias = joint_via_points(config, 60)
    with Cell(config, np.random.default_rng(seed)) as cell:
        for k in range(extra_renders):  # free-running frames before the via-point
            cell.reset(vias[k], sample=100 * (k + 1))
            cell.render()
        cell.reset(vias[10], sample=2500)
        return cell.render(cycle=0, via_index=10)


def test_a_via_point_frame_is_the_same_whatever_was_rendered_before(
        default_config: CellConfig) -> None:
    alone = _via_frame(default_config, 0, 0)
    after_others = _via_frame(default_config, 0, 2)
    assert np.array_equal(alone.rgb, after_others.rgb)
    assert np.array_equal(alone.depth, after_others.depth)


def test_another_seed_gives_other_noise(default_config: CellConfig) -> None:
    assert not np.array_equal(_via_frame(default_config, 0, 0).rgb,
                              _via_frame(default_config, 1, 0).rgb)


def test_two_frames_at_one_sample_have_their_own_noise(default_config: CellConfig) -> None:
    with Cell(default_config, np.random.default_rng(0)) as cell:
        first, second = cell.render(), cell.render()
    assert not np.array_equal(first.rgb, second.rgb)


def test_a_frame_generator_depends_on_its_key_only() -> None:
    stream = np.random.default_rng(5).spawn(3)[1]
    before = stream.bit_generator.state
    draw = frame_rng(stream, 1250, 0).integers(0, 1 << 30, 4)
    assert np.array_equal(draw, frame_rng(stream, 1250, 0).integers(0, 1 << 30, 4))
    assert not np.array_equal(draw, frame_rng(stream, 1251, 0).integers(0, 1 << 30, 4))
    assert stream.bit_generator.state == before  # the stream is read, never advanced


def test_a_negative_key_is_refused() -> None:
    with pytest.raises(ConfigError, match="whole numbers >= 0"):
        frame_rng(np.random.default_rng(0), -1)
