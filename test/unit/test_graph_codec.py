"""The nodes' hand-written CDR codecs agree with rclpy's (de)serialization, and zero their padding."""

from __future__ import annotations

import struct

import pytest
from geometry_msgs.msg import TwistStamped, WrenchStamped
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock

from surge_sil.interface import StampedCodec, decode_clock, encode_clock


@pytest.mark.parametrize("frame_id", ["", "a", "base_link", "abcdefg", "abcdefgh"])
@pytest.mark.parametrize("msg_type", [TwistStamped, WrenchStamped])
def test_stamped_codec_round_trips_through_rclpy(frame_id: str, msg_type: type) -> None:
    payload = StampedCodec(frame_id).encode(3_005_000_000, -1.25)
    message = deserialize_message(payload, msg_type)
    assert (message.header.stamp.sec, message.header.stamp.nanosec) == (3, 5_000_000)
    assert message.header.frame_id == frame_id
    if msg_type is TwistStamped:
        first, second = message.twist.linear, message.twist.angular
    else:
        first, second = message.wrench.force, message.wrench.torque
    assert (first.x, first.y, first.z, second.x, second.y, second.z) == (-1.25, 0.0, 0.0, 0.0, 0.0, 0.0)
    assert len(payload) == len(serialize_message(message))
    assert StampedCodec.decode(serialize_message(message)) == (3_005_000_000, -1.25)


def test_padding_is_zero_so_a_seed_fixes_every_byte() -> None:
    payload = StampedCodec("base_link").encode(0, 1.0)
    text_end = 4 + 8 + 4 + len(b"base_link\x00")
    assert payload[text_end : text_end + 6] == b"\x00" * 6  # alignment before the first float64


def test_clock_codec_matches_rclpy() -> None:
    message = Clock()
    message.clock.sec, message.clock.nanosec = 7, 9
    assert encode_clock(7_000_000_009) == serialize_message(message)
    assert decode_clock(serialize_message(message)) == 7_000_000_009


def test_big_endian_payloads_decode() -> None:
    frame = b"map\x00"
    body = struct.pack(">iII", 2, 500, len(frame)) + frame
    body += b"\x00" * ((-len(body)) % 8) + struct.pack(">6d", 4.5, 0, 0, 0, 0, 0)
    assert StampedCodec.decode(b"\x00\x00\x00\x00" + body) == (2_000_000_500, 4.5)
