"""CDR codecs of the bench's messages: stamped speed/force, clock, stamps and frames, vectorised decode.

A TwistStamped/WrenchStamped is a Header followed by six float64, so encoding and decoding it with
``struct`` costs ~1 µs instead of the ~20 µs of rclpy's Python message conversion. Alignment padding is
written as zeros (rclpy leaves it uninitialised), so a seed fixes every payload byte. No rclpy here:
payloads are plain bytes, checked against ``rclpy.serialization`` by a unit test.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence

import numpy as np

from surge_sil.interface.topics import FLOAT64, FRAME_ID, ODOMETRY, TWIST_STAMPED, WRENCH_STAMPED

__all__ = [
    "FIXED_LAYOUTS",
    "MAX_STAMP_NS",
    "NS_PER_S",
    "StampedCodec",
    "cdr_frame_id",
    "cdr_stamp_ns",
    "decode_clock",
    "decode_fixed",
    "encode_clock",
]

NS_PER_S = 1_000_000_000
MAX_STAMP_NS = 2**31 * NS_PER_S - 1  # a builtin_interfaces/Time's seconds are an int32 (until 2038-01-19)

_CDR_LE = b"\x00\x01\x00\x00"  # CDR little-endian encapsulation header, options 0
_ENCAPSULATION_SIZE = 4
_STAMP_LE = struct.Struct("<iI")
_STAMP_BE = struct.Struct(">iI")
_UINT_LE = struct.Struct("<I")
_UINT_BE = struct.Struct(">I")
_DOUBLE_LE = struct.Struct("<d")
_DOUBLE_BE = struct.Struct(">d")
_SIX_DOUBLES = struct.Struct("<6d")
_HEADER_STRING_OFFSET = 12  # encapsulation (4) + sec (4) + nanosec (4): the frame_id length


def _little_endian(payload: bytes | memoryview) -> bool:
    """Encapsulation ids: odd = little-endian (CDR_LE, PL_CDR_LE, CDR2_LE), even = big-endian."""
    return bool(payload[1] & 1)


class StampedCodec:
    """Encode/decode a Header + six-float64 message (TwistStamped, WrenchStamped); x is the first float."""

    def __init__(self, frame_id: str = FRAME_ID) -> None:
        text = frame_id.encode() + b"\x00"
        end = _HEADER_STRING_OFFSET + 4 + len(text)
        padding = (-(end - 4)) % 8  # float64 aligned to 8 relative to the end of the encapsulation header
        self._after_stamp = _UINT_LE.pack(len(text)) + text + b"\x00" * padding
        self.frame_id = frame_id

    def encode(self, stamp_ns: int, x: float) -> bytes:
        """Serialized message stamped ``stamp_ns`` with linear.x / force.x = ``x`` (other fields 0)."""
        sec, nanosec = divmod(stamp_ns, NS_PER_S)
        return (
            _CDR_LE + _STAMP_LE.pack(sec, nanosec) + self._after_stamp + _SIX_DOUBLES.pack(x, 0, 0, 0, 0, 0)
        )

    @staticmethod
    def decode(payload: bytes) -> tuple[int, float]:
        """(stamp [ns], first float64) of any serialized TwistStamped/WrenchStamped, either endianness."""
        little = _little_endian(payload)
        sec, nanosec = (_STAMP_LE if little else _STAMP_BE).unpack_from(payload, 4)
        length = (_UINT_LE if little else _UINT_BE).unpack_from(payload, _HEADER_STRING_OFFSET)[0]
        end = _HEADER_STRING_OFFSET + 4 + length
        offset = end + (-(end - 4)) % 8
        value = (_DOUBLE_LE if little else _DOUBLE_BE).unpack_from(payload, offset)[0]
        return sec * NS_PER_S + nanosec, value


def encode_clock(stamp_ns: int) -> bytes:
    """Serialized rosgraph_msgs/Clock at ``stamp_ns``."""
    sec, nanosec = divmod(stamp_ns, NS_PER_S)
    return _CDR_LE + _STAMP_LE.pack(sec, nanosec)


def cdr_stamp_ns(payload: bytes | memoryview) -> int:
    """Stamp [ns] of a CDR payload whose first field is a Header or a Time (Clock, every stamped type)."""
    sec, nanosec = (_STAMP_LE if _little_endian(payload) else _STAMP_BE).unpack_from(
        payload, _ENCAPSULATION_SIZE
    )
    return sec * NS_PER_S + nanosec


#: A serialized rosgraph_msgs/Clock is a Time right after the encapsulation header.
decode_clock = cdr_stamp_ns


def cdr_frame_id(payload: bytes) -> str:
    """header.frame_id of a serialized stamped message (TwistStamped, WrenchStamped, Odometry)."""
    layout = _UINT_LE if _little_endian(payload) else _UINT_BE
    length = layout.unpack_from(payload, _HEADER_STRING_OFFSET)[0]
    return payload[_HEADER_STRING_OFFSET + 4 : _HEADER_STRING_OFFSET + 3 + length].decode(errors="replace")


_AXES = ("x", "y", "z")


def _fixed_layouts() -> dict[tuple[str, str], tuple[int, int]]:
    """(msgtype, field) -> (strings after the stamp, offset of the float64 after the 8-aligned strings)."""
    layouts: dict[tuple[str, str], tuple[int, int]] = {(FLOAT64, "data"): (-1, 0)}
    for index, (part, axis) in enumerate((p, a) for p in ("linear", "angular") for a in _AXES):
        layouts[(TWIST_STAMPED, f"twist.{part}.{axis}")] = (1, 8 * index)
        # Odometry: child_frame_id, then PoseWithCovariance (7 + 36 float64) before the twist.
        layouts[(ODOMETRY, f"twist.twist.{part}.{axis}")] = (2, 8 * (43 + index))
    for index, (part, axis) in enumerate((p, a) for p in ("force", "torque") for a in _AXES):
        layouts[(WRENCH_STAMPED, f"wrench.{part}.{axis}")] = (1, 8 * index)
    for index, name in enumerate(("position.x", "position.y", "position.z")):
        layouts[(ODOMETRY, f"pose.pose.{name}")] = (2, 8 * index)
    return layouts


#: Message fields ``decode_fixed`` reads without deserializing.
FIXED_LAYOUTS = _fixed_layouts()
#: Bytes of each fixed-layout type after its 8-aligned strings (all of it for Float64): Twist/Wrench six
#: float64; Odometry a PoseWithCovariance (7 + 36) and a TwistWithCovariance (6 + 36).
_FIXED_BODY_SIZES = {FLOAT64: 8, TWIST_STAMPED: 48, WRENCH_STAMPED: 48, ODOMETRY: 8 * (43 + 42)}


def _gather(buffer: np.ndarray, offsets: np.ndarray, dtype: str) -> np.ndarray:
    """Read one little-endian scalar of ``dtype`` at each byte offset of ``buffer`` (vectorised)."""
    width = np.dtype(dtype).itemsize
    return buffer[offsets[:, None] + np.arange(width)].copy().view(dtype).ravel()


def decode_fixed(
    msgtype: str, field_path: str, payloads: Sequence[bytes], log_times: np.ndarray
) -> tuple[np.ndarray, np.ndarray] | None:
    """Vectorised (stamp ns, value) decode of little-endian CDR payloads; None if the layout is not fixed.

    None too when a payload's size is not its type's exact layout: the generic decoder then judges it.
    """
    layout = FIXED_LAYOUTS.get((msgtype, field_path))
    if layout is None or not payloads:
        return None
    strings, value_offset = layout
    lengths = np.fromiter(map(len, payloads), dtype=np.int64, count=len(payloads))
    starts = np.concatenate(([0], np.cumsum(lengths)[:-1]))
    buffer = np.frombuffer(b"".join(payloads), dtype=np.uint8)
    if lengths.min() < 4 or np.any(buffer[starts] != 0) or np.any(buffer[starts + 1] != 1):
        return None  # not plain little-endian CDR: let the generic deserializer handle it
    body_size = _FIXED_BODY_SIZES[msgtype]
    if strings < 0:  # no header: value right after the encapsulation, stamp = log time
        if np.any(lengths != 4 + body_size):
            return None
        return log_times, _gather(buffer, starts + 4, "<f8")
    if lengths.min() < 16:
        return None
    body = starts + 4  # CDR alignment counts from the end of the 4-byte encapsulation header
    seconds = _gather(buffer, body, "<i4").astype(np.int64)
    nanoseconds = _gather(buffer, body + 4, "<u4").astype(np.int64)
    position = np.full(len(payloads), 8, dtype=np.int64)
    for _ in range(strings):
        position = (position + 3) & ~3
        if np.any(position + 4 > lengths - 4):
            return None
        position = position + 4 + _gather(buffer, body + position, "<u4").astype(np.int64)
    position = (position + 7) & ~7
    if np.any(position + body_size != lengths - 4):
        return None
    stamps = seconds * NS_PER_S + nanoseconds
    return stamps, _gather(buffer, body + position + value_offset, "<f8")
