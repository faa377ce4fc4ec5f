"""Cell configurations for the sim tests: the default file, or a variant written to tmp."""

from __future__ import annotations

from pathlib import Path

import pytest

from vision_rc.config.cell import DEFAULT_CELL_FILE, CellConfig, load_cell_config

CALIB = DEFAULT_CELL_FILE.parent


def write_cell(tmp: Path, *, urdf: str = "vision_rc:urdf/arm6.urdf", flange: str = "flange",
               home: str = "[0.0, 0.35, -0.55, 0.0, 0.7, 0.0]", mode: str = "lockstep",
               n: int = 60, T: float = 0.5, resolution: float = 6e-8, noise: float = 0.0,
               camera_rate_hz: float = 0.0, truth: Path | None = None) -> CellConfig:
    """A cell file in ``tmp`` that uses the checkout's calib files (absolute paths)."""
    files = {name: CALIB / f"{name}.yaml" for name in
             ("base_T_camera", "camera_T_task", "flange_T_marker", "camera_info", "marker",
              "sim_truth")}
    if truth is not None:
        files["sim_truth"] = truth
    text = f"""
[robot]
urdf = "{urdf}"
flange_link = "{flange}"
home = {home}
[timing]
Ts = 0.001
[scenario]
n = {n}
T = {T}
[sim]
mode = "{mode}"
camera_rate_hz = {camera_rate_hz}
[sim.encoder]
resolution_rad = {resolution}
noise_rad = {noise}
[files]
""" + "".join(f'{k} = "{v}"\n' for k, v in files.items())
    path = tmp / "cell.toml"
    path.write_text(text)
    return load_cell_config(path)


@pytest.fixture
def default_config() -> CellConfig:
    return load_cell_config()


@pytest.fixture
def make_config(tmp_path: Path):
    """``make_config(**overrides)``: a cell file variant in tmp (see :func:`write_cell`)."""

    def make(**overrides: object) -> CellConfig:
        return write_cell(tmp_path, **overrides)  # type: ignore[arg-type]

    return make
