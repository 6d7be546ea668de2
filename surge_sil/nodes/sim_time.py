"""Sim time from the stamps a node handles, instead of from its TimeSource's own /clock reader.

Every stamp of the bench is a /clock tick t_k, so that reader would only be one more DDS delivery and
process wake-up per tick (and, composed, keep the plant's /clock on DDS); the rest of the TimeSource stays.
"""

from __future__ import annotations

from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.time import Time

from surge_sil.nodes._rclpy_compat import remove_time_source_clock_reader

__all__ = ["set_stamp", "stamp_clock"]


def stamp_clock(node: Node) -> Clock | None:
    """The node's ROS-time clock, its /clock reader removed, for ``set_stamp``; None without use_sim_time."""
    if not node.get_parameter("use_sim_time").value:
        return None
    remove_time_source_clock_reader(node)
    return node.get_clock()


def set_stamp(clock: Clock, stamp_ns: int) -> None:
    """Advance ``clock`` to the stamp of the sample being handled."""
    clock.set_ros_time_override(Time(nanoseconds=stamp_ns, clock_type=ClockType.ROS_TIME))
