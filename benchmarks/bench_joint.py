"""Speed of the in-process joint-space loop (issue 3), with its parts timed separately.

    .venv/bin/python benchmarks/bench_joint.py [--cycles K]

Prints a markdown table: the whole loop against real time (1 kHz, 6 DOF); per sample,
the PyBullet part (joint-state read, torque write, stepSimulation), the drive model
(motor + transmission + PID, numpy), the generator (BSplineGenerator.push per knot,
amortised), and streaming IK along the Fig. 15 path at 1 kHz (what the workspace rc does
every sample), with one FK + Jacobian evaluation measured in the same run as baseline.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import pinocchio as pin
import pybullet as pb

from vision_rc.apps.run import joint_via_points, run_joint
from vision_rc.config.calib import load_transform
from vision_rc.config.cell import load_cell_config
from vision_rc.core.bspline import BSplineGenerator, periodic_control_points, sample_periodic
from vision_rc.kinematics import RobotModel, StreamingIK
from vision_rc.sim import Cell
from vision_rc.task.path import base_targets, fig15_via_points, flange_targets
from vision_rc.transforms import pose_vector_from_transform, transform_from_pose_vector


def _per_sample(fn, samples: int) -> float:
    t = time.perf_counter()
    fn()
    return (time.perf_counter() - t) / samples


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--cycles", type=int, default=6)
    args = parser.parse_args()
    config = load_cell_config()
    rows: list[tuple[str, str]] = []

    wall = time.perf_counter()
    result = run_joint(config, args.cycles, seed=0)
    wall = time.perf_counter() - wall
    sim_s = result.samples * config.Ts
    t = result.timing_s
    rows.append(("whole joint-space loop", f"{wall / result.samples * 1e6:.1f} us/sample, "
                 f"{sim_s / wall:.1f}x real time ({result.samples} samples, {wall:.2f} s)"))
    rows.append(("  of which cell.run (physics + drives + trace)",
                 f"{t['cell_s'] / result.samples * 1e6:.1f} us/sample"))
    rows.append(("  of which generator + rc", f"{t['generator_rc_s'] / result.samples * 1e6:.2f}"
                 " us/sample"))
    rows.append(("  of which IK of the 60 via-points (once)", f"{t['ik_s'] * 1e3:.1f} ms"))

    samples = 20000
    with Cell(config, np.random.default_rng(0)) as cell:
        body, joints, cid = cell._body, cell._joints, cell._client  # timing the parts
        zeros = [0.0] * cell.nq

        def physics() -> None:
            for _ in range(samples):
                states = pb.getJointStates(body, joints, physicsClientId=cid)
                np.array([s[0] for s in states])
                np.array([s[1] for s in states])
                pb.setJointMotorControlArray(body, joints, pb.TORQUE_CONTROL, forces=zeros,
                                             physicsClientId=cid)
                pb.stepSimulation(physicsClientId=cid)

        rows.append(("PyBullet: read states, write torques, step",
                     f"{_per_sample(physics, samples) * 1e6:.1f} us/sample"))
        cell.reset(cell.home)
        drives = cell.drives
        r, q, qd = cell.home.copy(), cell.link_positions(), np.zeros(cell.nq)
        y = cell.encoders()

        def drive() -> None:
            for _ in range(samples):
                drives.step(r, y, q, qd)

        rows.append(("drive model (motor, transmission, PID)",
                     f"{_per_sample(drive, samples) * 1e6:.1f} us/sample"))
        cell.reset(cell.home)
        cell.push_setpoints(0, np.tile(cell.home, (samples, 1)))
        rows.append(("cell.run, no trace (physics + drives + buffer)",
                     f"{_per_sample(lambda: cell.run(samples), samples) * 1e6:.1f} us/sample"))

    vias = joint_via_points(config, 60)
    generator = BSplineGenerator.periodic_start(periodic_control_points(vias), config.N)
    knots = 600

    def generate() -> None:
        for k in range(knots):
            generator.push(vias[k % 60])

    rows.append(("generator (push per knot, N = 500)",
                 f"{_per_sample(generate, knots * config.N) * 1e9:.0f} ns/sample"))

    robot = RobotModel(config.urdf, config.flange_link)
    task = fig15_via_points(60)
    targets = flange_targets(
        base_targets(task, load_transform(config.base_T_camera),
                     load_transform(config.camera_T_task)),
        load_transform(config.flange_T_marker))
    # the pose reference at 1 kHz: the periodic spline of the 6-D pose vectors (T = 0.5 s)
    pose_vias = np.array([pose_vector_from_transform(T) for T in targets])
    stream = sample_periodic(periodic_control_points(pose_vias), 3, config.N)
    stream_T = np.array([transform_from_pose_vector(p) for p in stream])
    ik = StreamingIK(robot, joint_via_points(config, 60, robot)[0], config.Ts)
    iterations = np.zeros(len(stream_T), dtype=int)

    def track() -> None:
        for i, T in enumerate(stream_T):
            ik.step(T)
            iterations[i] = ik.iterations

    ik_s = _per_sample(track, len(stream_T))
    data, model, frame = robot.data, robot.model, robot.flange_frame
    q = ik.q.copy()

    def fk_jacobian() -> None:
        for _ in range(samples):
            pin.computeJointJacobians(model, data, q)
            pin.updateFramePlacement(model, data, frame)
            pin.getFrameJacobian(model, data, frame, pin.LOCAL)

    fk_s = _per_sample(fk_jacobian, samples)
    hist = np.bincount(iterations)
    rows.append(("streaming IK, Fig. 15 path at 1 kHz (6 DOF)",
                 f"{ik_s * 1e6:.1f} us/sample ({len(stream_T)} samples; DLS iterations per "
                 f"sample: {dict(enumerate(hist.tolist()))})"))
    rows.append(("  baseline: one pinocchio FK + Jacobian", f"{fk_s * 1e6:.2f} us "
                 f"(IK = {ik_s / fk_s:.1f}x)"))

    print("| part | time |\n|---|---|")
    for name, value in rows:
        print(f"| {name} | {value} |")


if __name__ == "__main__":
    main()
