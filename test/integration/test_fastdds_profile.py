"""The graph's Fast DDS profile takes effect in real processes: readers acknowledge within ~50 ms.

A node that stops waits until its readers hold everything it published (``wait_for_all_acked``); readers
acknowledge on the writer's heartbeat, which is 3 s by default. The profile's 50 ms heartbeat is what
lets a whole `surge-sil run` end ~2.5 s sooner, so this checks it on a real reliable topic across
processes, and that Fast DDS parses the file without complaint.
"""

from __future__ import annotations

import subprocess
import sys
import textwrap

import pytest

from surge_sil.graph.launcher import fastdds_profile, node_environment

pytestmark = pytest.mark.integration

SUBSCRIBER = textwrap.dedent(
    """
    import rclpy
    from std_msgs.msg import Float64
    from surge_sil.nodes.spinning import Spinner, init_ros
    from surge_sil.nodes.wire import BENCH_QOS
    stops = init_ros([])
    node = rclpy.create_node("ack_probe_reader")
    node.create_subscription(Float64, "/ack_probe", lambda message: None, BENCH_QOS)
    print("ready", flush=True)
    Spinner([node], stops).spin_until(lambda: False)
    node.destroy_node()
    rclpy.try_shutdown()
    """
)

PUBLISHER = textwrap.dedent(
    """
    import time
    import rclpy
    from rclpy.duration import Duration
    from std_msgs.msg import Float64
    from surge_sil.nodes.spinning import Spinner, init_ros
    from surge_sil.nodes.wire import BENCH_QOS
    stops = init_ros([])
    node = rclpy.create_node("ack_probe_writer")
    publisher = node.create_publisher(Float64, "/ack_probe", BENCH_QOS)
    deadline = time.monotonic() + 30
    Spinner([node], stops).spin_until(
        lambda: publisher.get_subscription_count() >= 1 or time.monotonic() > deadline
    )
    time.sleep(0.5)  # the reader has matched this writer too
    publisher.publish(Float64(data=1.0))
    started = time.monotonic()
    acked = publisher.wait_for_all_acked(Duration(seconds=5))
    print(f"{acked} {time.monotonic() - started:.3f}", flush=True)
    node.destroy_node()
    rclpy.try_shutdown()
    """
)


@pytest.mark.timeout(60)
def test_readers_acknowledge_within_a_heartbeat_of_the_profile(ros_env: dict[str, str]) -> None:
    env = node_environment(ros_env, fastdds_profile())
    assert env["FASTRTPS_DEFAULT_PROFILES_FILE"].endswith("fastdds_sil.xml")
    reader = subprocess.Popen(
        [sys.executable, "-c", SUBSCRIBER], env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    try:
        assert reader.stdout is not None and reader.stdout.readline().strip() == "ready"
        writer = subprocess.run(
            [sys.executable, "-c", PUBLISHER], env=env, capture_output=True, text=True, timeout=45, check=True
        )
    finally:
        reader.send_signal(2)
        _, reader_errors = reader.communicate(timeout=15)
    acked, seconds = writer.stdout.split()
    assert acked == "True"
    assert float(seconds) < 1.0, f"acknowledged after {seconds} s: the 50 ms heartbeat did not apply"
    for output in (writer.stderr, reader_errors):
        assert "XMLPARSER" not in output and "Error" not in output, output
