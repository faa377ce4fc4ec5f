from google.protobuf.internal import containers as _containers
from google.protobuf import descriptor as _descriptor
from google.protobuf import message as _message
from collections.abc import Iterable as _Iterable, Mapping as _Mapping
from typing import ClassVar as _ClassVar, Optional as _Optional, Union as _Union

DESCRIPTOR: _descriptor.FileDescriptor

class Pose6(_message.Message):
    __slots__ = ("x", "y", "z", "rx", "ry", "rz")
    X_FIELD_NUMBER: _ClassVar[int]
    Y_FIELD_NUMBER: _ClassVar[int]
    Z_FIELD_NUMBER: _ClassVar[int]
    RX_FIELD_NUMBER: _ClassVar[int]
    RY_FIELD_NUMBER: _ClassVar[int]
    RZ_FIELD_NUMBER: _ClassVar[int]
    x: float
    y: float
    z: float
    rx: float
    ry: float
    rz: float
    def __init__(self, x: _Optional[float] = ..., y: _Optional[float] = ..., z: _Optional[float] = ..., rx: _Optional[float] = ..., ry: _Optional[float] = ..., rz: _Optional[float] = ...) -> None: ...

class Count(_message.Message):
    __slots__ = ("reason", "count")
    REASON_FIELD_NUMBER: _ClassVar[int]
    COUNT_FIELD_NUMBER: _ClassVar[int]
    reason: str
    count: int
    def __init__(self, reason: _Optional[str] = ..., count: _Optional[int] = ...) -> None: ...

class SetpointChunk(_message.Message):
    __slots__ = ("start_sample", "sample_period_ns", "n_samples", "n_joints", "positions", "cycle", "knot", "seq", "run_id", "tag")
    START_SAMPLE_FIELD_NUMBER: _ClassVar[int]
    SAMPLE_PERIOD_NS_FIELD_NUMBER: _ClassVar[int]
    N_SAMPLES_FIELD_NUMBER: _ClassVar[int]
    N_JOINTS_FIELD_NUMBER: _ClassVar[int]
    POSITIONS_FIELD_NUMBER: _ClassVar[int]
    CYCLE_FIELD_NUMBER: _ClassVar[int]
    KNOT_FIELD_NUMBER: _ClassVar[int]
    SEQ_FIELD_NUMBER: _ClassVar[int]
    RUN_ID_FIELD_NUMBER: _ClassVar[int]
    TAG_FIELD_NUMBER: _ClassVar[int]
    start_sample: int
    sample_period_ns: int
    n_samples: int
    n_joints: int
    positions: _containers.RepeatedScalarFieldContainer[float]
    cycle: int
    knot: int
    seq: int
    run_id: bytes
    tag: bytes
    def __init__(self, start_sample: _Optional[int] = ..., sample_period_ns: _Optional[int] = ..., n_samples: _Optional[int] = ..., n_joints: _Optional[int] = ..., positions: _Optional[_Iterable[float]] = ..., cycle: _Optional[int] = ..., knot: _Optional[int] = ..., seq: _Optional[int] = ..., run_id: _Optional[bytes] = ..., tag: _Optional[bytes] = ...) -> None: ...

class PoseError(_message.Message):
    __slots__ = ("stamp_ns", "cycle", "via_index", "error", "quality", "accepted", "reason", "position_norm", "rotation_angle")
    STAMP_NS_FIELD_NUMBER: _ClassVar[int]
    CYCLE_FIELD_NUMBER: _ClassVar[int]
    VIA_INDEX_FIELD_NUMBER: _ClassVar[int]
    ERROR_FIELD_NUMBER: _ClassVar[int]
    QUALITY_FIELD_NUMBER: _ClassVar[int]
    ACCEPTED_FIELD_NUMBER: _ClassVar[int]
    REASON_FIELD_NUMBER: _ClassVar[int]
    POSITION_NORM_FIELD_NUMBER: _ClassVar[int]
    ROTATION_ANGLE_FIELD_NUMBER: _ClassVar[int]
    stamp_ns: int
    cycle: int
    via_index: int
    error: Pose6
    quality: float
    accepted: bool
    reason: str
    position_norm: float
    rotation_angle: float
    def __init__(self, stamp_ns: _Optional[int] = ..., cycle: _Optional[int] = ..., via_index: _Optional[int] = ..., error: _Optional[_Union[Pose6, _Mapping]] = ..., quality: _Optional[float] = ..., accepted: _Optional[bool] = ..., reason: _Optional[str] = ..., position_norm: _Optional[float] = ..., rotation_angle: _Optional[float] = ...) -> None: ...

class TruthError(_message.Message):
    __slots__ = ("stamp_ns", "cycle", "via_index", "error", "position_norm", "rotation_angle", "span_pos_max", "span_rot_max")
    STAMP_NS_FIELD_NUMBER: _ClassVar[int]
    CYCLE_FIELD_NUMBER: _ClassVar[int]
    VIA_INDEX_FIELD_NUMBER: _ClassVar[int]
    ERROR_FIELD_NUMBER: _ClassVar[int]
    POSITION_NORM_FIELD_NUMBER: _ClassVar[int]
    ROTATION_ANGLE_FIELD_NUMBER: _ClassVar[int]
    SPAN_POS_MAX_FIELD_NUMBER: _ClassVar[int]
    SPAN_ROT_MAX_FIELD_NUMBER: _ClassVar[int]
    stamp_ns: int
    cycle: int
    via_index: int
    error: Pose6
    position_norm: float
    rotation_angle: float
    span_pos_max: float
    span_rot_max: float
    def __init__(self, stamp_ns: _Optional[int] = ..., cycle: _Optional[int] = ..., via_index: _Optional[int] = ..., error: _Optional[_Union[Pose6, _Mapping]] = ..., position_norm: _Optional[float] = ..., rotation_angle: _Optional[float] = ..., span_pos_max: _Optional[float] = ..., span_rot_max: _Optional[float] = ...) -> None: ...

class ControlPoints(_message.Message):
    __slots__ = ("stamp_ns", "cycle", "frame_id", "n_points", "dim", "values")
    STAMP_NS_FIELD_NUMBER: _ClassVar[int]
    CYCLE_FIELD_NUMBER: _ClassVar[int]
    FRAME_ID_FIELD_NUMBER: _ClassVar[int]
    N_POINTS_FIELD_NUMBER: _ClassVar[int]
    DIM_FIELD_NUMBER: _ClassVar[int]
    VALUES_FIELD_NUMBER: _ClassVar[int]
    stamp_ns: int
    cycle: int
    frame_id: str
    n_points: int
    dim: int
    values: _containers.RepeatedScalarFieldContainer[float]
    def __init__(self, stamp_ns: _Optional[int] = ..., cycle: _Optional[int] = ..., frame_id: _Optional[str] = ..., n_points: _Optional[int] = ..., dim: _Optional[int] = ..., values: _Optional[_Iterable[float]] = ...) -> None: ...

class RcStatus(_message.Message):
    __slots__ = ("stamp_ns", "cycle", "knot", "kp", "degree", "mode", "health", "learning", "used", "missing", "rejected", "refused", "message")
    STAMP_NS_FIELD_NUMBER: _ClassVar[int]
    CYCLE_FIELD_NUMBER: _ClassVar[int]
    KNOT_FIELD_NUMBER: _ClassVar[int]
    KP_FIELD_NUMBER: _ClassVar[int]
    DEGREE_FIELD_NUMBER: _ClassVar[int]
    MODE_FIELD_NUMBER: _ClassVar[int]
    HEALTH_FIELD_NUMBER: _ClassVar[int]
    LEARNING_FIELD_NUMBER: _ClassVar[int]
    USED_FIELD_NUMBER: _ClassVar[int]
    MISSING_FIELD_NUMBER: _ClassVar[int]
    REJECTED_FIELD_NUMBER: _ClassVar[int]
    REFUSED_FIELD_NUMBER: _ClassVar[int]
    MESSAGE_FIELD_NUMBER: _ClassVar[int]
    stamp_ns: int
    cycle: int
    knot: int
    kp: float
    degree: int
    mode: str
    health: str
    learning: bool
    used: int
    missing: int
    rejected: int
    refused: _containers.RepeatedCompositeFieldContainer[Count]
    message: str
    def __init__(self, stamp_ns: _Optional[int] = ..., cycle: _Optional[int] = ..., knot: _Optional[int] = ..., kp: _Optional[float] = ..., degree: _Optional[int] = ..., mode: _Optional[str] = ..., health: _Optional[str] = ..., learning: _Optional[bool] = ..., used: _Optional[int] = ..., missing: _Optional[int] = ..., rejected: _Optional[int] = ..., refused: _Optional[_Iterable[_Union[Count, _Mapping]]] = ..., message: _Optional[str] = ...) -> None: ...

class SimStatus(_message.Message):
    __slots__ = ("stamp_ns", "sample", "knot", "health", "underruns", "refused", "message", "buffer_end")
    STAMP_NS_FIELD_NUMBER: _ClassVar[int]
    SAMPLE_FIELD_NUMBER: _ClassVar[int]
    KNOT_FIELD_NUMBER: _ClassVar[int]
    HEALTH_FIELD_NUMBER: _ClassVar[int]
    UNDERRUNS_FIELD_NUMBER: _ClassVar[int]
    REFUSED_FIELD_NUMBER: _ClassVar[int]
    MESSAGE_FIELD_NUMBER: _ClassVar[int]
    BUFFER_END_FIELD_NUMBER: _ClassVar[int]
    stamp_ns: int
    sample: int
    knot: int
    health: str
    underruns: int
    refused: _containers.RepeatedCompositeFieldContainer[Count]
    message: str
    buffer_end: int
    def __init__(self, stamp_ns: _Optional[int] = ..., sample: _Optional[int] = ..., knot: _Optional[int] = ..., health: _Optional[str] = ..., underruns: _Optional[int] = ..., refused: _Optional[_Iterable[_Union[Count, _Mapping]]] = ..., message: _Optional[str] = ..., buffer_end: _Optional[int] = ...) -> None: ...
