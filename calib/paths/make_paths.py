"""Write the path files of this folder (run from the checkout: python calib/paths/make_paths.py).

* ``rounded_rectangle.csv`` -- 40 via-points at equal arc length on a 0.30 m x 0.20 m
  rectangle with 50 mm corner radii in the task frame's yz plane (centred on the task
  origin, counter-clockwise as the camera sees it, starting at the middle of the bottom
  edge), the marker facing the camera as on the Fig. 15 curve but tilted along the path:
  up to 4 deg about task y and 4 deg about task z (``4 sin(t)``, ``4 cos(t)`` deg at
  phase ``t`` of the cycle).
* ``arm6_joint_loop.csv`` -- 40 joint-space via-points of the checkout's arm
  (``vision_rc:urdf/arm6.urdf``) around its home pose, for ``vision-rc run --space joint``.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

HERE = Path(__file__).resolve().parent
#: the marker's orientation on the Fig. 15 curve (vision_rc.task.path.TASK_R_MARKER)
TASK_R_MARKER = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
HOME = np.array([0.0, 0.35, -0.55, 0.0, 0.2, 0.0])


def rounded_rectangle(n: int = 40, width: float = 0.30, height: float = 0.20,
                      radius: float = 0.05) -> np.ndarray:
    """``(n, 2)`` (y, z) points at equal arc length, from the bottom edge's middle."""
    a, b = width / 2 - radius, height / 2 - radius
    # pieces: straight (length, start, direction) or arc (centre, start angle)
    pieces: list[tuple[str, float, tuple[float, ...]]] = [
        ("line", a, (0.0, -height / 2, 1.0, 0.0)),
        ("arc", math.pi / 2 * radius, (a, -b, -math.pi / 2)),
        ("line", 2 * b, (width / 2, -b, 0.0, 1.0)),
        ("arc", math.pi / 2 * radius, (a, b, 0.0)),
        ("line", 2 * a, (a, height / 2, -1.0, 0.0)),
        ("arc", math.pi / 2 * radius, (-a, b, math.pi / 2)),
        ("line", 2 * b, (-width / 2, b, 0.0, -1.0)),
        ("arc", math.pi / 2 * radius, (-a, -b, math.pi)),
        ("line", a, (-a, -height / 2, 1.0, 0.0)),
    ]
    total = sum(length for _, length, _ in pieces)
    out = []
    for s in np.arange(n) * total / n:
        for kind, length, p in pieces:
            if s <= length + 1e-12:
                if kind == "line":
                    out.append((p[0] + s * p[2], p[1] + s * p[3]))
                else:
                    ang = p[2] + s / radius
                    out.append((p[0] + radius * math.cos(ang), p[1] + radius * math.sin(ang)))
                break
            s -= length
    return np.array(out)


def main() -> None:
    n = 40
    yz = rounded_rectangle(n)
    t = 2 * math.pi * np.arange(n) / n
    tilt_deg = 4.0
    lines = ["# 40 via-points on a 0.30 m x 0.20 m rectangle with 50 mm corner radii (task",
             "# frame yz plane), the marker tilted by up to 4 deg about task y and z along",
             "# the path. Written by calib/paths/make_paths.py. x,y,z in m, rx,ry,rz: the",
             "# rotation vector of task_R_marker in rad.",
             "x,y,z,rx,ry,rz"]
    for (y, z), ti in zip(yz, t, strict=True):
        tilt = Rotation.from_euler("yz", [tilt_deg * math.sin(ti), tilt_deg * math.cos(ti)],
                                   degrees=True)
        rv = (tilt * Rotation.from_matrix(TASK_R_MARKER)).as_rotvec()
        lines.append(",".join(f"{v:.9f}" for v in (0.0, y, z, *rv)))
    (HERE / "rounded_rectangle.csv").write_text("\n".join(lines) + "\n")
    amp = np.array([0.25, 0.10, 0.12, 0.30, 0.20, 0.40])
    q = HOME + amp * np.column_stack([np.sin(t), np.sin(2 * t), 1 - np.cos(t),
                                      np.sin(t + 1.0), np.cos(2 * t) - 1, np.sin(t)])
    lines = ["# 40 joint-space via-points of vision_rc:urdf/arm6.urdf around its home pose",
             "# (calib/cell.toml), one closed loop. Written by calib/paths/make_paths.py; rad.",
             ",".join(f"q{k + 1}" for k in range(6))]
    lines += [",".join(f"{v:.9f}" for v in row) for row in q]
    (HERE / "arm6_joint_loop.csv").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
