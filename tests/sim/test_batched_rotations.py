"""The sim takes scipy's rotations in batches where it has several at once -- the true path's
rotation errors over a knot span, the quaternions of a TF message's edges -- and gets, bit for
bit, what one call per rotation gave."""

from __future__ import annotations

import numpy as np
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from scipy.spatial.transform import Rotation

from vision_rc.services.sim import largest_angle
from vision_rc.wire import messages as m


def _near_identity(count: int, seed: int, size: float) -> np.ndarray:
    rng = np.random.default_rng(seed)
    R = Rotation.from_rotvec(rng.normal(size=(count, 3)) * size).as_matrix()
    # a true marker's rotation is a product of float64 matrices: not exactly orthogonal
    out: np.ndarray = R + rng.normal(size=R.shape) * 1e-12
    return out


def test_the_largest_angle_of_a_span_is_the_running_max_of_each_rotations_angle() -> None:
    for seed, size in ((1, 1e-4), (2, 1e-2), (3, 1.0)):
        rotations = list(_near_identity(25, seed, size))
        one_by_one = 0.0
        for R in rotations:
            one_by_one = max(one_by_one, float(np.linalg.norm(
                Rotation.from_matrix(R).as_rotvec())))
        assert largest_angle(rotations).hex() == one_by_one.hex()
        assert largest_angle(rotations, 10.0) == 10.0
    assert largest_angle([], 0.25) == 0.25


def _one_call_per_edge(tfs: m.Transforms) -> bytes:
    """The TF message as it was encoded, one scipy call per edge."""
    msg = FrameTransforms()
    for tf in tfs.transforms:
        entry = msg.transforms.add(parent_frame_id=tf.parent, child_frame_id=tf.child)
        entry.timestamp.seconds, entry.timestamp.nanos = divmod(tfs.stamp_ns, 1_000_000_000)
        quat = Rotation.from_matrix(tf.T[:3, :3]).as_quat()
        entry.translation.x, entry.translation.y, entry.translation.z = (
            float(v) for v in tf.T[:3, 3])
        entry.rotation.x, entry.rotation.y, entry.rotation.z, entry.rotation.w = (
            float(v) for v in quat)
    return bytes(msg.SerializeToString())


def test_a_tf_message_encodes_as_with_one_rotation_per_edge() -> None:
    rng = np.random.default_rng(4)
    edges = []
    # random turns, the identity and a half turn about y
    for i, R in enumerate([*_near_identity(6, 5, 1.0), np.eye(3), np.diag([-1.0, 1.0, -1.0])]):
        T = np.eye(4)
        T[:3, :3] = R
        T[:3, 3] = rng.normal(size=3)
        edges.append(m.Transform(f"link{i}", f"link{i + 1}", T))
    tfs = m.Transforms(1_234_567_890_123, tuple(edges))
    assert tfs.encode() == _one_call_per_edge(tfs)
    assert m.Transforms(5, ()).encode() == _one_call_per_edge(m.Transforms(5, ()))
