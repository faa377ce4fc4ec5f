"""Camera messages: RGB and depth frames as ``foxglove.RawImage`` (with a codec that
copies the pixels once) and the intrinsics as ``foxglove.CameraCalibration``."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Final, cast

import numpy as np
from foxglove_schemas_protobuf.CameraCalibration_pb2 import CameraCalibration
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
from numpy.typing import NDArray

from vision_rc.errors import DecodeError
from vision_rc.wire.codec import (
    MAX_IMAGE_SIDE,
    FloatArray,
    check_finite_out,
    finite,
    parse_message,
    serialize,
    stamp_from_proto,
    stamp_to_proto,
)
from vision_rc.wire.keys import CAMERA_DEPTH, CAMERA_INFO, CAMERA_RGB

__all__ = ["CameraInfo", "DepthImage", "RgbImage"]


@dataclass(frozen=True)
class RgbImage:
    """An RGB frame (``pixels``: (H, W, 3) uint8) at sim time ``stamp_ns``."""

    stamp_ns: int
    pixels: NDArray[np.uint8]
    frame_id: str = "camera"

    def encode(self) -> bytes:
        px = self.pixels
        if px.ndim != 3 or px.shape[2] != 3 or px.dtype != np.uint8:
            raise ValueError(f"rgb pixels must be (H, W, 3) uint8, got {px.shape} {px.dtype}")
        return _encode_raw_image(self.stamp_ns, self.frame_id, px.shape[1], px.shape[0],
                                 "rgb8", 3 * px.shape[1], px)

    @classmethod
    def decode(cls, data: bytes) -> RgbImage:
        msg, payload = _parse_raw_image(data, CAMERA_RGB)
        width, height = _image_size(msg, CAMERA_RGB)
        if msg.encoding != "rgb8":
            raise DecodeError(f"{CAMERA_RGB}: encoding {msg.encoding!r}; expected 'rgb8'")
        pixels = _image_pixels(msg, payload, width, height, 3, np.dtype(np.uint8), CAMERA_RGB)
        return cls(stamp_from_proto(msg.timestamp, CAMERA_RGB),
                   cast(NDArray[np.uint8], pixels), str(msg.frame_id))


@dataclass(frozen=True)
class DepthImage:
    """A depth frame in metres (``depth_m``: (H, W) float32; 0 = no return)."""

    stamp_ns: int
    depth_m: NDArray[np.float32]
    frame_id: str = "camera"

    def encode(self) -> bytes:
        d = self.depth_m
        if d.ndim != 2 or d.dtype != np.float32:
            raise ValueError(f"depth must be (H, W) float32 metres, got {d.shape} {d.dtype}")
        return _encode_raw_image(self.stamp_ns, self.frame_id, d.shape[1], d.shape[0],
                                 "32FC1", 4 * d.shape[1], d.astype("<f4", copy=False))

    @classmethod
    def decode(cls, data: bytes) -> DepthImage:
        msg, payload = _parse_raw_image(data, CAMERA_DEPTH)
        width, height = _image_size(msg, CAMERA_DEPTH)
        if msg.encoding != "32FC1":
            raise DecodeError(f"{CAMERA_DEPTH}: encoding {msg.encoding!r}; expected '32FC1' "
                              "(float32 metres)")
        depth = _image_pixels(msg, payload, width, height, 1, np.dtype("<f4"), CAMERA_DEPTH)
        depth = depth.reshape(height, width)
        # one reduction finds NaN, inf and negatives at once (min of a NaN array is NaN)
        low = float(depth.min()) if depth.size else 0.0
        high = float(depth.max()) if depth.size else 0.0
        if not (np.isfinite(low) and np.isfinite(high)) or low < 0.0:
            raise DecodeError(f"{CAMERA_DEPTH}: depth must be finite and >= 0 m "
                              f"(0 = no return), got range [{low}, {high}]")
        return cls(stamp_from_proto(msg.timestamp, CAMERA_DEPTH),
                   cast(NDArray[np.float32], depth), str(msg.frame_id))


_RAW_IMAGE_DATA_NUMBER: Final = int(RawImage.DESCRIPTOR.fields_by_name["data"].number)
_RAW_IMAGE_DATA_TAG: Final = bytes([(_RAW_IMAGE_DATA_NUMBER << 3) | 2])


def _varint(value: int) -> bytes:
    out = bytearray()
    while True:
        byte, value = value & 0x7F, value >> 7
        out.append(byte | (0x80 if value else 0))
        if not value:
            return bytes(out)


def _encode_raw_image(stamp_ns: int, frame_id: str, width: int, height: int, encoding: str,
                      step: int, pixels: NDArray[Any]) -> bytes:
    """A foxglove.RawImage, byte for byte what ``SerializeToString`` gives, with one copy
    of the pixels instead of three.

    Protobuf copies a bytes field into its arena and again into the output; for a 1 MB
    frame each fresh buffer costs page faults, which is most of the time of a naive
    encode. The small fields go through protobuf; the pixel field (number 6, length
    delimited) is framed per the protobuf wire format and joined in field order, so the
    result equals the canonical serialisation (tests check that).
    """
    head = RawImage(width=width, height=height, encoding=encoding, step=step)
    stamp_to_proto(stamp_ns, head.timestamp)
    tail = RawImage(frame_id=frame_id).SerializeToString()
    view = np.ascontiguousarray(pixels).data.cast("B")
    return b"".join((head.SerializeToString(), _RAW_IMAGE_DATA_TAG, _varint(view.nbytes),
                     view, tail))


def _image_size(msg: Any, what: str) -> tuple[int, int]:
    width, height = int(msg.width), int(msg.height)
    if not (0 < width <= MAX_IMAGE_SIDE and 0 < height <= MAX_IMAGE_SIDE):
        raise DecodeError(f"{what}: image size {width}x{height}; expected 1..{MAX_IMAGE_SIDE} "
                          "pixels a side")
    return width, height


def _read_varint(data: bytes, pos: int, what: str) -> tuple[int, int]:
    value = shift = 0
    while True:
        if pos >= len(data) or shift > 63:
            raise DecodeError(f"{what}: truncated or overlong varint at byte {pos}")
        byte = data[pos]
        pos += 1
        value |= (byte & 0x7F) << shift
        shift += 7
        if not byte & 0x80:
            return value, pos


def _parse_raw_image(data: bytes, what: str) -> tuple[Any, memoryview]:
    """Parse a foxglove.RawImage without copying its pixels.

    Python protobuf copies a bytes field twice on the way out (into its arena, then into
    a ``bytes``), about 0.7 ms for a depth frame. Here the top-level fields are walked
    per the protobuf wire format, the pixel field (6) is kept as a view into ``data``,
    and everything else is parsed -- and validated -- by protobuf itself.
    """
    data = bytes(data)
    pos, payload, rest = 0, None, []
    while pos < len(data):
        start = pos
        tag, pos = _read_varint(data, pos, what)
        number, wire = tag >> 3, tag & 7
        if wire == 0:
            _, pos = _read_varint(data, pos, what)
        elif wire == 1:
            pos += 8
        elif wire == 5:
            pos += 4
        elif wire == 2:
            length, pos = _read_varint(data, pos, what)
            if number == _RAW_IMAGE_DATA_NUMBER:
                if payload is not None:
                    raise DecodeError(f"{what}: the pixel field appears twice")
                payload = memoryview(data)[pos:pos + length]
                pos += length
                if pos > len(data):
                    raise DecodeError(f"{what}: pixel field runs past the end of the message")
                continue
            pos += length
        else:
            raise DecodeError(f"{what}: wire type {wire} at byte {start}; not a RawImage")
        if pos > len(data):
            raise DecodeError(f"{what}: field at byte {start} runs past the end of the message")
        rest.append(data[start:pos])
    msg = parse_message(RawImage, b"".join(rest), what)
    return msg, payload if payload is not None else memoryview(b"")


def _image_pixels(msg: Any, data: memoryview, width: int, height: int, channels: int,
                  dtype: np.dtype[Any], what: str) -> NDArray[Any]:
    row = width * channels * dtype.itemsize
    if int(msg.step) != row:
        raise DecodeError(f"{what}: step {msg.step} for width {width}; expected {row} "
                          "(packed rows)")
    if len(data) != row * height:
        raise DecodeError(f"{what}: {len(data)} data bytes for {width}x{height}; expected "
                          f"{row * height}")
    arr = np.frombuffer(data, dtype=dtype)
    shape = (height, width, channels) if channels > 1 else (height, width)
    return arr.reshape(shape)


@dataclass(frozen=True)
class CameraInfo:
    """Pinhole intrinsics: ``K`` (3, 3), distortion ``D`` (plumb_bob, 5 values)."""

    stamp_ns: int
    width: int
    height: int
    K: FloatArray
    D: FloatArray
    frame_id: str = "camera"
    distortion_model: str = "plumb_bob"

    def encode(self) -> bytes:
        K = np.asarray(self.K, dtype=np.float64)
        D = np.asarray(self.D, dtype=np.float64).ravel()
        if K.shape != (3, 3):
            raise ValueError(f"K must have shape (3, 3), got {K.shape}")
        check_finite_out(K, "K")
        check_finite_out(D, "D")
        P = np.zeros((3, 4))
        P[:, :3] = K
        msg = CameraCalibration(frame_id=self.frame_id, width=self.width, height=self.height,
                                distortion_model=self.distortion_model, D=D.tolist(),
                                K=K.ravel().tolist(), R=np.eye(3).ravel().tolist(),
                                P=P.ravel().tolist())
        stamp_to_proto(self.stamp_ns, msg.timestamp)
        return serialize(msg)

    @classmethod
    def decode(cls, data: bytes) -> CameraInfo:
        msg = parse_message(CameraCalibration, data, CAMERA_INFO)
        width, height = _image_size(msg, CAMERA_INFO)
        if len(msg.K) != 9:
            raise DecodeError(f"{CAMERA_INFO}: K has {len(msg.K)} values; expected 9")
        K = finite(np.array(msg.K, dtype=np.float64).reshape(3, 3), f"{CAMERA_INFO} K")
        D = finite(np.array(msg.D, dtype=np.float64), f"{CAMERA_INFO} D")
        if not (K[0, 0] > 0 and K[1, 1] > 0 and K[2, 2] == 1.0):
            raise DecodeError(f"{CAMERA_INFO}: K needs fx > 0, fy > 0 and K[2,2] = 1, got "
                              f"{K.ravel().tolist()}")
        model = str(msg.distortion_model)
        if model not in {"plumb_bob", "rational_polynomial", ""}:
            raise DecodeError(f"{CAMERA_INFO}: distortion model {model!r}; expected plumb_bob "
                              "or rational_polynomial")
        return cls(stamp_from_proto(msg.timestamp, CAMERA_INFO), width, height, K, D,
                   str(msg.frame_id), model or "plumb_bob")
