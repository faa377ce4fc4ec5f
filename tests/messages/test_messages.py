"""Round trip of every message type, validation of bad input, and a fuzz test over every
decoder (issue 7: refused with a reason, never a crash)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from vision_rc.errors import DecodeError
from vision_rc.transforms import transform_from_pose_vector
from vision_rc.wire import messages as m

#: a fixed profile for these tests only (a global load_profile would change other files')
FUZZ = settings(max_examples=200, deadline=None, derandomize=True,
                suppress_health_check=[HealthCheck.too_slow])

RNG = np.random.default_rng(7)
POSE_A = transform_from_pose_vector([0.4, -0.1, 0.6, 0.1, -0.2, 0.3])
POSE_B = transform_from_pose_vector([0.0, 0.2, 1.1, 3.0, 0.0, 0.1])


def _samples() -> dict[str, object]:
    return {
        m.ROBOT_SETPOINTS: m.SetpointChunk(2000, 1_000_000, RNG.normal(size=(50, 6)), 3, 40),
        m.ROBOT_JOINT_STATES: m.JointStates(5, tuple(f"joint_{i}" for i in range(6)),
                                            RNG.normal(size=6), RNG.normal(size=6)),
        m.CAMERA_RGB: m.RgbImage(123, RNG.integers(0, 256, (48, 64, 3), dtype=np.uint8)),
        m.CAMERA_DEPTH: m.DepthImage(123, RNG.random((48, 64), dtype=np.float32) * 2),
        m.CAMERA_INFO: m.CameraInfo(0, 640, 480, np.array([[600.0, 0, 320], [0, 601.0, 240],
                                                           [0, 0, 1]]), np.zeros(5)),
        m.TRACKER_POSE: m.PoseStamped(9, "base", POSE_A),
        m.TRACKER_ERROR: m.PoseError(9, 2, 17, RNG.normal(size=6) * 1e-3, 0.8, False, "occluded"),
        m.RC_CONTROL_POINTS: m.ControlPoints(9, 4, RNG.normal(size=(60, 6))),
        m.RC_STATUS: m.RcStatus(9, 4, 250, 1.0, 3, "lockstep", "ok", True, 58, 1, 1,
                                {"stale": 2, "repeated": 1}, "fine"),
        m.RC_DESIRED_POSE: m.PoseStamped(9, "base", POSE_B),
        m.SIM_STATUS: m.SimStatus(9, 1000, 1, "ok", 0, {"beyond_limits": 1}),
        m.TRUTH_MARKER_POSE: m.PoseStamped(9, "task", POSE_B),
        m.TRUTH_ERROR: m.TruthError(9, 2, 17, RNG.normal(size=6) * 1e-3, 0.004, 0.01),
        m.TF: m.Transforms(9, (m.Transform("task", "camera", POSE_A),
                               m.Transform("camera", "base", POSE_B))),
        m.SCENE: m.Scene(9, (m.SceneEntity("via", "base", "spheres", RNG.normal(size=(5, 3))),
                             m.SceneEntity("path", "base", "line", RNG.normal(size=(9, 3))))),
    }


SAMPLES = _samples()


def _assert_same(a: object, b: object) -> None:
    assert type(a) is type(b)
    for name, va in vars(a).items():
        vb = getattr(b, name)
        if isinstance(va, np.ndarray):
            np.testing.assert_allclose(vb, va, atol=1e-12)
            assert vb.shape == va.shape
        elif isinstance(va, tuple) and va and hasattr(va[0], "__dict__"):
            assert len(va) == len(vb)
            for xa, xb in zip(va, vb, strict=True):
                _assert_same(xa, xb)
        else:
            assert vb == va, name


def test_every_channel_has_a_sample_and_a_decoder():
    assert set(SAMPLES) == set(m.TOPICS) == set(m.DECODERS)


@pytest.mark.parametrize("name", sorted(m.TOPICS))
def test_round_trip(name):
    msg = SAMPLES[name]
    data = msg.encode()
    back = m.decode(name, data)
    _assert_same(msg, back)
    _assert_same(msg, m.decode(name, back.encode()))


@pytest.mark.parametrize("name", sorted(m.TOPICS))
def test_schema_is_a_descriptor_set_that_parses_the_bytes(name):
    """The MCAP schema alone is enough to decode the bytes (what Foxglove does)."""
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

    fds = descriptor_pb2.FileDescriptorSet.FromString(m.schema_data(name))
    pool = descriptor_pool.DescriptorPool()
    for f in fds.file:
        pool.Add(f)
    cls = message_factory.GetMessageClass(pool.FindMessageTypeByName(m.TOPICS[name].schema_name))
    parsed = cls.FromString(SAMPLES[name].encode())
    assert parsed.SerializeToString() == SAMPLES[name].encode()


def test_keys_and_names():
    assert m.key("cell0", m.TRACKER_ERROR) == "vrc/cell0/tracker/error"
    assert m.name_from_key("cell0", "vrc/cell0/tracker/error") == m.TRACKER_ERROR
    assert m.name_from_key("cell1", "vrc/cell0/tracker/error") is None
    assert m.alive_key("cell0", "sim") == "vrc/cell0/@alive/sim"
    assert m.TOPICS[m.CAMERA_RGB].mcap_topic == "/camera/rgb"
    with pytest.raises(KeyError, match="unknown channel"):
        m.key("cell0", "camera/rbg")
    with pytest.raises(ValueError, match="cell name"):
        m.key("a/b", m.TF)


def test_depth_with_nan_is_refused():
    depth = np.ones((4, 5), dtype=np.float32)
    data = bytearray(m.DepthImage(0, depth).encode())
    nan = np.array([np.nan], dtype="<f4").tobytes()
    i = bytes(data).find(np.ones(1, dtype="<f4").tobytes())
    data[i:i + 4] = nan
    with pytest.raises(DecodeError, match="finite"):
        m.DepthImage.decode(bytes(data))


def test_image_with_wrong_size_is_refused():
    from foxglove_schemas_protobuf.RawImage_pb2 import RawImage

    bad = RawImage(width=4, height=4, step=12, encoding="rgb8", data=b"\0" * 47)
    with pytest.raises(DecodeError, match="expected 48"):
        m.RgbImage.decode(bad.SerializeToString())
    with pytest.raises(DecodeError, match="expected 'rgb8'"):
        m.RgbImage.decode(RawImage(width=4, height=4, step=12, encoding="bgr8",
                                   data=b"\0" * 48).SerializeToString())


def test_setpoint_count_mismatch_is_refused():
    msg = m.SetpointChunkMsg(start_sample=0, sample_period_ns=1, n_samples=3, n_joints=2)
    msg.positions.extend([0.0] * 5)
    with pytest.raises(DecodeError, match="expected 3 x 2 = 6"):
        m.SetpointChunk.decode(msg.SerializeToString())


def test_non_unit_quaternion_is_refused():
    from foxglove_schemas_protobuf.PoseInFrame_pb2 import PoseInFrame

    msg = PoseInFrame(frame_id="base")
    msg.pose.orientation.w = 2.0
    with pytest.raises(DecodeError, match="unit quaternion"):
        m.PoseStamped.decode(msg.SerializeToString())


def test_quality_out_of_range_is_refused():
    msg = m.PoseErrorMsg(quality=1.5)
    with pytest.raises(DecodeError, match=r"quality 1.5"):
        m.PoseError.decode(msg.SerializeToString())


def test_encoders_refuse_nan():
    with pytest.raises(ValueError, match="NaN"):
        m.PoseError(0, 0, 0, np.array([np.nan, 0, 0, 0, 0, 0]), 1.0).encode()
    with pytest.raises(ValueError, match="NaN"):
        m.SetpointChunk(0, 1, np.full((2, 6), np.inf)).encode()


def test_garbage_is_a_decode_error():
    for name in m.TOPICS:
        with pytest.raises(DecodeError):
            m.decode(name, b"\xff\xff\xff\xff\x0f")


@pytest.mark.parametrize("name", sorted(m.TOPICS))
@FUZZ
@given(data=st.binary(max_size=256))
def test_fuzz_decoders_raise_only_decode_error(name, data):
    try:
        out = m.decode(name, data)
    except DecodeError:
        return
    for value in vars(out).values():  # whatever is accepted carries no NaN
        if isinstance(value, np.ndarray) and value.dtype.kind == "f":
            assert np.all(np.isfinite(value))


@pytest.mark.parametrize("name", sorted(m.TOPICS))
@FUZZ
@given(st.data())
def test_fuzz_mutated_valid_messages(name, data):
    """Flip bytes of a valid message: decoded or refused, never another exception."""
    raw = bytearray(SAMPLES[name].encode())
    n = data.draw(st.integers(1, 8))
    for _ in range(n):
        i = data.draw(st.integers(0, len(raw) - 1))
        raw[i] = data.draw(st.integers(0, 255))
    cut = data.draw(st.integers(0, len(raw)))
    try:
        out = m.decode(name, bytes(raw[:cut]))
    except DecodeError:
        return
    for value in vars(out).values():
        if isinstance(value, np.ndarray) and value.dtype.kind == "f":
            assert np.all(np.isfinite(value))


@pytest.mark.parametrize("name", [m.CAMERA_RGB, m.CAMERA_DEPTH])
def test_fast_image_encoding_is_the_canonical_protobuf(name):
    from foxglove_schemas_protobuf.RawImage_pb2 import RawImage

    data = SAMPLES[name].encode()
    assert RawImage.FromString(data).SerializeToString() == data
