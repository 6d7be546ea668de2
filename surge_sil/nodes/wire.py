"""The ROS side of the wire contract: QoS profiles and the message class of a ``pkg/msg/Name`` type.

Names, types and codecs are surge_sil.interface's (no rclpy); this module turns them into what rclpy needs.
"""

from __future__ import annotations

import importlib
import importlib.util
from pathlib import Path

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from surge_sil.bags.errors import UnknownMessageTypeError
from surge_sil.interface import message_module

__all__ = ["BENCH_QOS", "REALTIME_QOS", "RECORDER_QOS", "REPLAY_QOS", "STALL_QOS", "message_class"]

#: Lockstep needs every message: reliable, keep-all, volatile (nodes wait for matching instead of latching).
BENCH_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_ALL,
    depth=1,  # ignored with KEEP_ALL; QoSProfile requires it
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)

#: Outputs of a loop on the wall clock (the plant in real time, a controller taking the latest inputs):
#: reliable, but the last 1000 samples only (5 s at 200 Hz), so a stuck reader loses its oldest samples
#: instead of stalling the loop (a keep-all writer blocks once its history is full, then fails the publish).
REALTIME_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1000,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)

#: The recorder's subscriptions: like BENCH_QOS (reliable, keep-all), with a depth for rclpy's sake.
RECORDER_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_ALL,
    depth=10_000,  # DDS ignores depth with KEEP_ALL; rclpy requires one
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)

#: The replay node's publishers: reliable, the last 1000 messages kept for late readers' repairs.
REPLAY_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1000,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)

#: TOPIC_WRITER_STALLS: reliable, the latest few (a reader needs only to hear that a wait goes on).
STALL_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=10,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)


def message_class(msgtype: str) -> type:
    """The rclpy message class of ``pkg/msg/Name``; a one-line UnknownMessageTypeError if not installed."""
    package, separator, name = msgtype.partition("/msg/")
    # a bag's type may be any text: only a ROS interface package is imported (importing runs its code)
    if separator and package.isidentifier() and name.isidentifier() and _is_interface_package(package):
        try:
            found = getattr(importlib.import_module(message_module(msgtype)), name)
        except (ImportError, AttributeError):
            found = None
        if isinstance(found, type):
            return found
    raise UnknownMessageTypeError(f"message type '{msgtype[:200]}' is not installed (expected pkg/msg/Name)")


def _is_interface_package(package: str) -> bool:
    """Whether top-level ``package`` is a rosidl-generated one: its C type support beside a ``msg`` package.

    Looked up without importing it (``find_spec`` of a top-level name runs none of its code).
    """
    try:
        spec = importlib.util.find_spec(package)
    except (ImportError, ValueError):
        return False
    for directory in (spec.submodule_search_locations or []) if spec is not None else []:
        root = Path(directory)
        if (root / "msg" / "__init__.py").is_file() and any(root.glob(f"{package}_s__rosidl_typesupport_c*")):
            return True
    return False
