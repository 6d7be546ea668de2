"""The ros2msg schemas of message types, and whether a type carries a stamp the CDR codecs can read.

Schemas come from rosbags' Jazzy typestore, so a bag's schema text and RIHS01 hash are exactly what
``ros2 bag`` writes. Stamps are read from the serialized payload without deserializing it: in every
stamped type the bench records, the first field is a ``std_msgs/Header`` or a ``builtin_interfaces/Time``,
so ``sec`` (int32) and ``nanosec`` (uint32) sit right after the 4-byte CDR encapsulation header.
"""

from __future__ import annotations

from functools import cache

from rosbags.typesys import Stores, get_typestore
from rosbags.typesys.store import Typestore

from surge_sil.bags.errors import UnknownMessageTypeError
from surge_sil.interface.topics import HEADER, TIME, TWIST_STAMPED

__all__ = ["is_stamped", "message_definition", "typestore"]


@cache
def typestore() -> Typestore:
    """Jazzy typestore (all standard message packages), built once per process."""
    return get_typestore(Stores.ROS2_JAZZY)


def _require_known(msgtype: str) -> None:
    if msgtype not in typestore().fielddefs:
        raise UnknownMessageTypeError(
            f"message type '{msgtype}' is not in the ROS 2 Jazzy typestore; "
            f"use a standard type such as {TWIST_STAMPED}"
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
    return first_type in (HEADER, TIME)
