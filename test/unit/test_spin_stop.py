"""A stop request (SIGINT) ends a Spinner's loop within WAIT_LIMIT_NS, not at its next slow poll.

A Python signal handler runs only once the wait set's wait returns; the wait used to last up to the
slow path's 50 ms, which every run's end paid while its sources were being stopped.
"""

from __future__ import annotations

import os
import signal
import statistics
import threading
import time
from collections.abc import Iterator

import pytest

rclpy = pytest.importorskip("rclpy")

from rclpy.context import Context  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402

from surge_sil.interface import NS_PER_S  # noqa: E402
from surge_sil.nodes.spinning import SLOW_POLL_NS, WAIT_LIMIT_NS, Spinner, stop_requests  # noqa: E402


@pytest.fixture()
def node() -> Iterator[Node]:
    """A node with one subscription (so the spinner waits on a wait set) and no publisher anywhere."""
    context = Context()
    rclpy.init(args=[], context=context, domain_id=int(os.environ.get("ROS_DOMAIN_ID", "0")))
    node = Node("spin_stop_probe", context=context)
    node.create_subscription(Clock, "/spin_stop_probe", lambda _: None, 10, raw=True)
    yield node
    node.destroy_node()
    context.try_shutdown()


def test_a_stop_request_ends_the_spin_within_the_wait_limit(node: Node) -> None:
    latencies = []
    sent: list[float] = []

    def interrupt() -> None:
        sent.append(time.monotonic())
        os.kill(os.getpid(), signal.SIGINT)

    with stop_requests() as stops:
        spinner = Spinner([node], stops)
        for attempt in range(12):  # signals at different phases of the spinner's waits
            stops.count = 0
            timer = threading.Timer(0.03 + 0.004 * attempt, interrupt)
            timer.start()
            assert spinner.spin_until(lambda: False) is False
            latencies.append(time.monotonic() - sent[-1])
            timer.join()
        spinner.shutdown()
    assert WAIT_LIMIT_NS < SLOW_POLL_NS
    # the wait limit, with room for a loaded machine; a wait up to the slow poll gives a median near 25 ms
    assert statistics.median(latencies) < 1.5 * WAIT_LIMIT_NS / NS_PER_S, latencies
