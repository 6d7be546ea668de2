"""A reader's QoS its writer cannot serve is logged by the node (rclpy's event callbacks via our Spinner)."""

from __future__ import annotations

import os
import time

import pytest

rclpy = pytest.importorskip("rclpy")

from geometry_msgs.msg import TwistStamped  # noqa: E402
from rclpy.context import Context  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402

from surge_sil.interface import TOPIC_MEASURED_SPEED  # noqa: E402
from surge_sil.nodes.spinning import Spinner  # noqa: E402


def test_a_best_effort_publisher_of_a_reliable_input_is_logged_naming_topic_and_policy(
    capfd: pytest.CaptureFixture[str],
) -> None:
    """QoS events are waitables, run on the Spinner's slow path (every ~1 s): the warning must come."""
    from surge_sil.nodes.controller_node import ControllerNode

    context = Context()
    rclpy.init(args=[], context=context, domain_id=int(os.environ.get("ROS_DOMAIN_ID", "0")))
    overrides = [Parameter("sync", value="latest"), Parameter("expected_subscribers", value=0)]
    controller = ControllerNode(context=context, parameter_overrides=overrides)
    user = Node("user_sensor", context=context)
    user.create_publisher(
        TwistStamped, TOPIC_MEASURED_SPEED, QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT)
    )
    spinner = Spinner([controller])
    told = f"[controller_node]: New publisher discovered on topic '{TOPIC_MEASURED_SPEED}', offering"
    seen = ""
    try:
        end = time.monotonic() + 4.0
        while told not in seen and time.monotonic() < end:
            spinner.spin_once()
            seen += capfd.readouterr().err
    finally:
        spinner.shutdown()
        user.destroy_node()
        controller.destroy_node()
        context.try_shutdown()
    assert told in seen and "Last incompatible policy: RELIABILITY" in seen, seen[-2000:]
