"""Message types of the bench's topics, their ros2msg schemas, and the stamp read straight from CDR bytes.

Schemas come from rosbags' Jazzy typestore, so a bag's schema text and RIHS01 hash are exactly what
``ros2 bag`` writes. Stamps are read from the serialized payload without deserializing it: in every
stamped type the bench records, the first field is a ``std_msgs/Header`` or a ``builtin_interfaces/Time``,
so ``sec`` (int32) and ``nanosec`` (uint32) sit right after the 4-byte CDR encapsulation header.
"""

from __future__ import annotations

import struct
from functools import cache

from rosbags.typesys import Stores, get_typestore
from rosbags.typesys.store import Typestore

from surge_sil.bags.errors import UnknownMessageTypeError

TWIST_STAMPED = "geometry_msgs/msg/TwistStamped"
WRENCH_STAMPED = "geometry_msgs/msg/WrenchStamped"
CLOCK = "rosgraph_msgs/msg/Clock"

#: Message type of every topic the bench publishes (COMMON topic table); the recorder's defaults.
TOPIC_TYPES: dict[str, str] = {
    "/surge/reference": TWIST_STAMPED,
    "/surge/true_speed": TWIST_STAMPED,
    "/surge/measured_speed": TWIST_STAMPED,
    "/surge/thrust_cmd": WRENCH_STAMPED,
    "/surge/disturbance": WRENCH_STAMPED,
    "/clock": CLOCK,
}

_STAMP_FIELD_TYPES = ("std_msgs/msg/Header", "builtin_interfaces/msg/Time")
_CDR_LITTLE_ENDIAN_STAMP = struct.Struct("<iI")
_CDR_BIG_ENDIAN_STAMP = struct.Struct(">iI")
_CDR_ENCAPSULATION_SIZE = 4


@cache
def typestore() -> Typestore:
    """Jazzy typestore (all standard message packages), built once per process."""
    return get_typestore(Stores.ROS2_JAZZY)


def _require_known(msgtype: str) -> None:
    if msgtype not in typestore().fielddefs:
        raise UnknownMessageTypeError(
            f"message type '{msgtype}' is not in the ROS 2 Jazzy typestore; "
            "use a standard type such as geometry_msgs/msg/TwistStamped"
        )


def message_definition(msgtype: str) -> tuple[str, str]:
    """Concatenated ros2msg definition (the MCAP schema text) and RIHS01 type hash of ``msgtype``."""
    _require_known(msgtype)
    text, _ = typestore().generate_msgdef(msgtype, ros_version=2)
    return text, typestore().hash_rihs01(msgtype)


def is_stamped(msgtype: str) -> bool:
    """Whether ``msgtype`` starts with a Header or Time, so ``cdr_stamp_ns`` can read its stamp."""
    _require_known(msgtype)
    _, fields = typestore().fielddefs[msgtype]
    if not fields:
        return False
    _, (_, first_type) = fields[0]
    return first_type in _STAMP_FIELD_TYPES


def cdr_stamp_ns(payload: bytes) -> int:
    """Stamp in integer nanoseconds of a CDR payload whose first field is a Header or Time."""
    big_endian = payload[1] % 2 == 0  # encapsulation ids: even = big-endian (CDR_BE, PL_CDR_BE, CDR2_BE)
    layout = _CDR_BIG_ENDIAN_STAMP if big_endian else _CDR_LITTLE_ENDIAN_STAMP
    sec, nanosec = layout.unpack_from(payload, _CDR_ENCAPSULATION_SIZE)
    return sec * 1_000_000_000 + nanosec
