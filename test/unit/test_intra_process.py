"""Composed nodes hand raw messages over in memory, and still over DDS to any reader outside the process.

Real rclpy nodes on loopback DDS: two in one context on one Spinner (a composed run), and a reader in a
second context (another DDS participant, as ``ros2 topic echo`` is) where a test needs one.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

rclpy = pytest.importorskip("rclpy")

from rclpy.context import Context  # noqa: E402
from rclpy.lifecycle import LifecycleNode  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rosbags.rosbag2 import Reader  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402

from surge_sil.interface.codecs import encode_clock  # noqa: E402
from surge_sil.nodes.spinning import WAIT_LIMIT_NS, Spinner  # noqa: E402
from surge_sil.nodes.wire import BENCH_QOS  # noqa: E402

TOPIC = "/intra_process_probe"


def new_context() -> Context:
    context = Context()
    rclpy.init(args=[], context=context, domain_id=int(os.environ.get("ROS_DOMAIN_ID", "0")))
    return context


@pytest.fixture()
def contexts() -> Iterator[Callable[[], Context]]:
    """Contexts (DDS participants) made on demand, all shut down at the end."""
    made: list[Context] = []

    def make() -> Context:
        made.append(new_context())
        return made[-1]

    yield make
    for context in made:
        context.try_shutdown()


def matched(publisher: object, readers: int, timeout_s: float = 10.0) -> None:
    deadline = time.monotonic() + timeout_s
    while publisher.get_subscription_count() < readers:
        assert time.monotonic() < deadline, "DDS never matched the readers"
        time.sleep(0.01)


def test_a_message_between_composed_nodes_goes_in_memory(contexts: Callable[[], Context]) -> None:
    context = contexts()
    talker, listener = Node("talker", context=context), Node("listener", context=context)
    heard: list[bytes] = []
    listener.create_subscription(Clock, TOPIC, heard.append, BENCH_QOS, raw=True)
    publisher = talker.create_publisher(Clock, TOPIC, BENCH_QOS)
    matched(publisher, 1)
    spinner = Spinner([talker, listener], intra_process=True)
    spinner.spin_once()  # routes them
    payload = encode_clock(5_000_000)
    publisher.publish(payload)
    assert spinner.routes.pending, "published through DDS, not handed over"
    assert spinner.drain() == 1
    assert heard == [payload] and heard[0] is payload  # the publisher's own bytes
    publisher.publish(Clock())  # a message object is serialized once, for every in-process reader
    spinner.drain()
    assert heard[1] == encode_clock(0)
    spinner.shutdown()
    assert "publish" not in vars(publisher), "shutdown leaves the publisher rerouted"


def test_a_reader_outside_the_process_gets_every_message_and_ours_each_once(
    contexts: Callable[[], Context],
) -> None:
    context = contexts()
    talker, listener = Node("talker", context=context), Node("listener", context=context)
    ours: list[bytes] = []
    listener.create_subscription(Clock, TOPIC, ours.append, BENCH_QOS, raw=True)
    publisher = talker.create_publisher(Clock, TOPIC, BENCH_QOS)
    echo = Node("echo", context=contexts())  # another participant, as `ros2 topic echo` would be
    theirs: list[bytes] = []
    echo.create_subscription(Clock, TOPIC, theirs.append, BENCH_QOS, raw=True)
    matched(publisher, 2)
    spinner = Spinner([talker, listener], intra_process=True)
    outside = Spinner([echo])
    spinner.spin_once()
    sent = [encode_clock(k * 5_000_000) for k in range(20)]
    for payload in sent:
        publisher.publish(payload)
    assert not spinner.routes.pending  # through DDS, to all three readers' participants
    deadline = time.monotonic() + 10.0
    while (len(ours) < len(sent) or len(theirs) < len(sent)) and time.monotonic() < deadline:
        spinner.spin_once()
        outside.spin_once()
    time.sleep(0.2)
    spinner.drain()
    outside.drain()
    assert ours == sent and theirs == sent  # each message once, in order, on both sides
    echo.destroy_node()  # the outside reader leaves: once the count says so, messages go in memory again
    deadline = time.monotonic() + 10.0
    while publisher.get_subscription_count() > 1 and time.monotonic() < deadline:
        time.sleep(0.01)
    spinner.routes.recount()
    publisher.publish(encode_clock(10**9))
    assert spinner.routes.pending
    spinner.shutdown()
    outside.shutdown()


def test_a_lifecycle_publisher_and_a_message_reader_stay_on_dds(contexts: Callable[[], Context]) -> None:
    context = contexts()
    managed, listener = LifecycleNode("managed", context=context), Node("listener", context=context)
    plain = Node("plain", context=context)
    raw_heard: list[bytes] = []
    typed_heard: list[Clock] = []
    listener.create_subscription(Clock, TOPIC, raw_heard.append, BENCH_QOS, raw=True)
    listener.create_subscription(Clock, TOPIC + "_typed", typed_heard.append, BENCH_QOS)
    gated = managed.create_lifecycle_publisher(Clock, TOPIC, BENCH_QOS)
    to_typed = plain.create_publisher(Clock, TOPIC + "_typed", BENCH_QOS)
    matched(gated, 1)
    matched(to_typed, 1)
    spinner = Spinner([managed, listener, plain], intra_process=True)
    spinner.spin_once()
    assert "publish" not in vars(gated)  # it gates its own publish on its state: not rerouted
    to_typed.publish(Clock())  # a reader that wants messages, not bytes, is a DDS reader
    assert not spinner.routes.pending
    deadline = time.monotonic() + 10.0
    while not typed_heard and time.monotonic() < deadline:
        spinner.spin_once()
    assert len(typed_heard) == 1 and isinstance(typed_heard[0], Clock)
    spinner.shutdown()
    managed.destroy_node()


def test_a_drain_with_a_budget_returns_while_composed_nodes_keep_talking(
    contexts: Callable[[], Context],
) -> None:
    context = contexts()
    ping, pong = Node("ping", context=context), Node("pong", context=context)
    to_pong = ping.create_publisher(Clock, TOPIC + "_a", BENCH_QOS)
    to_ping = pong.create_publisher(Clock, TOPIC + "_b", BENCH_QOS)
    count = [0]

    def bounce(publisher: object) -> Callable[[bytes], None]:
        def callback(payload: bytes) -> None:
            count[0] += 1
            publisher.publish(payload)

        return callback

    pong.create_subscription(Clock, TOPIC + "_a", bounce(to_ping), BENCH_QOS, raw=True)
    ping.create_subscription(Clock, TOPIC + "_b", bounce(to_pong), BENCH_QOS, raw=True)
    matched(to_pong, 1)
    matched(to_ping, 1)
    spinner = Spinner([ping, pong], intra_process=True)
    spinner.spin_once()
    to_pong.publish(encode_clock(0))  # a loop that never ends by itself, as a composed lockstep run
    started = time.monotonic_ns()
    spinner.drain(WAIT_LIMIT_NS)
    took = time.monotonic_ns() - started
    assert spinner.unfinished and count[0] > 100
    assert took < 5 * WAIT_LIMIT_NS, f"a drain with a {WAIT_LIMIT_NS} ns budget took {took} ns"
    for _ in range(3):  # spin_once also returns (deadlines, stop requests and services get their turn)
        spinner.spin_once()
    spinner.shutdown()


def test_deliveries_pending_for_a_destroyed_subscription_are_dropped(contexts: Callable[[], Context]) -> None:
    context = contexts()
    talker, listener = Node("talker", context=context), Node("listener", context=context)
    heard: list[bytes] = []
    subscription = listener.create_subscription(Clock, TOPIC, heard.append, BENCH_QOS, raw=True)
    publisher = talker.create_publisher(Clock, TOPIC, BENCH_QOS)
    matched(publisher, 1)
    spinner = Spinner([talker, listener], intra_process=True)
    spinner.spin_once()
    publisher.publish(encode_clock(0))
    assert spinner.routes.pending
    listener.destroy_subscription(subscription)  # as a node does in a deadline or a service callback,
    spinner.routes.route(talker.publishers, listener.subscriptions)  # after which the Spinner routes again
    assert not spinner.routes.pending and heard == []
    spinner.shutdown()


def test_a_node_removed_from_the_spinner_gets_nothing_more_and_the_others_still_do(
    contexts: Callable[[], Context],
) -> None:
    context = contexts()
    talker, stopped, kept = (Node(name, context=context) for name in ("talker", "stopped", "kept"))
    heard: dict[str, list[bytes]] = {"stopped": [], "kept": []}
    for node in (stopped, kept):
        node.create_subscription(Clock, TOPIC, heard[node.get_name()].append, BENCH_QOS, raw=True)
    publisher = talker.create_publisher(Clock, TOPIC, BENCH_QOS)
    matched(publisher, 2)
    spinner = Spinner([talker, stopped, kept], intra_process=True)
    spinner.spin_once()
    publisher.publish(encode_clock(1))  # pending for both when the one is removed
    spinner.remove(stopped)  # how an interrupted composed run stops its nodes (LocalNodes.close)
    spinner.drain()
    assert heard == {"stopped": [], "kept": [encode_clock(1)]}
    publisher.publish(encode_clock(2))  # now through DDS: the removed reader is still matched
    deadline = time.monotonic() + 5.0
    while len(heard["kept"]) < 2 and time.monotonic() < deadline:
        spinner.spin_once()
    spinner.drain_idle(quiet_s=0.2)
    assert heard == {"stopped": [], "kept": [encode_clock(1), encode_clock(2)]}
    spinner.shutdown()


def test_a_recorder_destroyed_before_it_finished_leaves_a_whole_bag(
    contexts: Callable[[], Context], tmp_path: Path
) -> None:
    from surge_sil.nodes.recorder_node import RecorderNode

    parameters = [
        Parameter("bag_path", value=str(tmp_path / "bag")),
        Parameter("topics", value=["/clock"]),
        Parameter("compression", value="none"),
    ]
    recorder = RecorderNode(context=contexts(), parameter_overrides=parameters)
    recorder.writer.write(recorder.writer.add_topic("/extra", "rosgraph_msgs/msg/Clock"), 5, encode_clock(5))
    recorder.destroy_node()  # what a composed run's cleanup does after a second Ctrl-C cut its stop short
    assert (tmp_path / "bag" / "metadata.yaml").is_file()
    with Reader(tmp_path / "bag") as reader:
        assert [(c.topic, t) for c, t, _ in reader.messages()] == [("/extra", 5)]


def test_a_composed_recorder_reads_clock_once_and_logs_unstamped_messages_at_it(
    contexts: Callable[[], Context], tmp_path: Path
) -> None:
    from std_msgs.msg import Float64

    from surge_sil.nodes.recorder_node import RecorderNode

    context = contexts()
    parameters = [
        Parameter("use_sim_time", value=True),
        Parameter("bag_path", value=str(tmp_path / "bag")),
        Parameter("topics", value=["/clock", TOPIC]),
        Parameter("topic_types", value=["rosgraph_msgs/msg/Clock", "std_msgs/msg/Float64"]),
        Parameter("compression", value="none"),
    ]
    recorder = RecorderNode(context=context, parameter_overrides=parameters)
    source = Node("source", context=context)
    clock = source.create_publisher(Clock, "/clock", BENCH_QOS)
    values = source.create_publisher(Float64, TOPIC, BENCH_QOS)
    matched(clock, 1)
    matched(values, 1)
    # its TimeSource's reader is gone: one /clock reader, the raw one it records with
    assert [i.node_name for i in source.get_subscriptions_info_by_topic("/clock")] == ["recorder_node"]
    spinner = Spinner([recorder, source], intra_process=True)
    spinner.spin_once()
    clock.publish(encode_clock(7_000_000_000))
    assert spinner.routes.pending  # /clock in memory: the recorder is its only reader
    spinner.drain()
    values.publish(Float64(data=1.5))
    spinner.drain()
    spinner.shutdown()
    recorder.finish()
    with Reader(tmp_path / "bag") as reader:
        logged = {c.topic: t for c, t, _ in reader.messages()}
    assert logged == {"/clock": 7_000_000_000, TOPIC: 7_000_000_000}  # at the sim time /clock gave it
    recorder.destroy_node()
