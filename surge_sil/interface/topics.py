"""The bench's wire contract: topic names, message types, frame, default fields, QoS and who reads what.

One home for these facts: nodes, bags, analysis, replay, graph and the launch file import them from here.
No rclpy: the QoS is plain data that ``surge_sil.nodes`` turns into an rclpy ``QoSProfile``.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = [
    "CLOCK",
    "CONTROLLER_INPUTS",
    "DEFAULT_FIELDS",
    "FLOAT64",
    "FRAME_ID",
    "HEADER",
    "ODOMETRY",
    "TIME",
    "TOPICS",
    "TOPIC_CLOCK",
    "TOPIC_DISTURBANCE",
    "TOPIC_LOCKSTEP_TICKS",
    "TOPIC_MEASURED_SPEED",
    "TOPIC_REFERENCE",
    "TOPIC_THRUST_CMD",
    "TOPIC_TRUE_SPEED",
    "TOPIC_TYPES",
    "TOPIC_WRITER_STALLS",
    "TWIST_STAMPED",
    "WRENCH_STAMPED",
    "Topic",
    "message_module",
    "readers_of",
]

TWIST_STAMPED = "geometry_msgs/msg/TwistStamped"
WRENCH_STAMPED = "geometry_msgs/msg/WrenchStamped"
ODOMETRY = "nav_msgs/msg/Odometry"
FLOAT64 = "std_msgs/msg/Float64"
CLOCK = "rosgraph_msgs/msg/Clock"
#: The two types a stamped message can begin with (what ``codecs.cdr_stamp_ns`` reads).
HEADER = "std_msgs/msg/Header"
TIME = "builtin_interfaces/msg/Time"

TOPIC_REFERENCE = "/surge/reference"
TOPIC_TRUE_SPEED = "/surge/true_speed"
TOPIC_MEASURED_SPEED = "/surge/measured_speed"
TOPIC_THRUST_CMD = "/surge/thrust_cmd"
TOPIC_DISTURBANCE = "/surge/disturbance"
TOPIC_CLOCK = "/clock"
#: Sparse lockstep ticks (rosgraph_msgs/Clock, t_k every ``tick_period`` samples) that ``surge-sil run``'s
#: sources keep their lookahead by instead of every /clock tick; not recorded (a bag's /clock has them all).
TOPIC_LOCKSTEP_TICKS = "/surge/lockstep_ticks"
#: A node of the graph whose publish waits for room (a slow reader outside the graph) says so here
#: (diagnostic_msgs/DiagnosticStatus, WARN, about every 100 ms while it waits); the lockstep plant's step
#: timeout waits with it. Not recorded, and no bench node's output: only a waiting node creates its writer.
TOPIC_WRITER_STALLS = "/surge/writer_stalls"

#: Frame of every stamped bench message (the vehicle body).
FRAME_ID = "base_link"

#: Default field per message type: what "the value" of a topic means when no field is given.
DEFAULT_FIELDS: dict[str, str] = {
    TWIST_STAMPED: "twist.linear.x",
    WRENCH_STAMPED: "wrench.force.x",
    ODOMETRY: "twist.twist.linear.x",
    FLOAT64: "data",
}


@dataclass(frozen=True)
class Topic:
    """One bench topic: its name, message type, the node that publishes it and the nodes that read it."""

    name: str
    msgtype: str
    publisher: str
    readers: tuple[str, ...]


#: Every topic of the bench graph, in the order bags list them. The recorder reads every one of them too.
TOPICS: tuple[Topic, ...] = (
    Topic(TOPIC_REFERENCE, TWIST_STAMPED, "reference_node", ("controller_node",)),
    Topic(TOPIC_TRUE_SPEED, TWIST_STAMPED, "plant_node", ("sensor_node",)),
    Topic(TOPIC_MEASURED_SPEED, TWIST_STAMPED, "sensor_node", ("controller_node",)),
    Topic(TOPIC_THRUST_CMD, WRENCH_STAMPED, "controller_node", ("plant_node",)),
    Topic(TOPIC_DISTURBANCE, WRENCH_STAMPED, "wave_node", ("plant_node",)),
    Topic(TOPIC_CLOCK, CLOCK, "plant_node", ("wave_node", "reference_node")),
)

#: What a controller reads, in table order (reference, measured speed): replay regression feeds these.
CONTROLLER_INPUTS: tuple[str, ...] = tuple(t.name for t in TOPICS if "controller_node" in t.readers)

#: Message type of every bench topic (the recorder's defaults).
TOPIC_TYPES: dict[str, str] = {topic.name: topic.msgtype for topic in TOPICS}


def message_module(msgtype: str) -> str:
    """The Python module rosidl generates for the type ``pkg/msg/Name``: ``pkg.msg``."""
    return msgtype.partition("/msg/")[0] + ".msg"


def readers_of(topic: str, nodes: tuple[str, ...] | list[str], *, recorder: str = "recorder_node") -> int:
    """How many of ``nodes`` read ``topic`` (the recorder, when among them, reads every topic)."""
    entry = next(t for t in TOPICS if t.name == topic)
    return sum(1 for node in nodes if node in entry.readers or node == recorder)
