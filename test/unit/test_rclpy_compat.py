"""Pins every rclpy behaviour surge_sil.nodes._rclpy_compat relies on (the only reach past rclpy's API)."""

from __future__ import annotations

import os
import time

import pytest

rclpy = pytest.importorskip("rclpy")

from geometry_msgs.msg import TwistStamped  # noqa: E402
from rclpy.context import Context  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402

from surge_sil.interface import StampedCodec  # noqa: E402
from surge_sil.nodes._rclpy_compat import (  # noqa: E402
    new_wait_set,
    raw_take,
    remove_time_source_clock_reader,
    route_publish,
    unroute_publish,
)
from surge_sil.nodes.wire import BENCH_QOS  # noqa: E402


@pytest.fixture()
def context():
    """An rclpy context of its own (intra-process: no other participant needed)."""
    context = Context()
    rclpy.init(args=[], context=context, domain_id=int(os.environ.get("ROS_DOMAIN_ID", "0")))
    yield context
    context.try_shutdown()


def test_raw_take_returns_payload_and_info_then_none(context) -> None:
    node = rclpy.create_node("compat_take", context=context)
    try:
        topic = "/surge_sil_compat_take"
        publisher = node.create_publisher(TwistStamped, topic, BENCH_QOS)
        subscription = node.create_subscription(TwistStamped, topic, lambda _: None, BENCH_QOS, raw=True)
        take = raw_take(subscription)
        assert take() is None  # nothing published yet: None, not an exception
        payload = StampedCodec().encode(5_000_000, 1.25)
        deadline = time.monotonic() + 10
        while publisher.get_subscription_count() < 1 and time.monotonic() < deadline:
            time.sleep(0.01)
        publisher.publish(payload)
        wait_set = new_wait_set(1, context)
        taken = None
        while taken is None and time.monotonic() < deadline:
            wait_set.clear_entities()
            wait_set.add_subscription(subscription.handle)
            wait_set.wait(100_000_000)  # ns
            taken = take()
        assert taken is not None
        message, info = taken
        assert isinstance(message, bytes) and message == payload  # raw: the serialized bytes unchanged
        assert isinstance(info, dict) and "source_timestamp" in info
        assert take() is None
    finally:
        node.destroy_node()


def test_wait_set_returns_on_timeout_without_messages(context) -> None:
    node = rclpy.create_node("compat_wait", context=context)
    try:
        subscription = node.create_subscription(
            TwistStamped, "/surge_sil_compat_wait", lambda _: None, BENCH_QOS, raw=True
        )
        wait_set = new_wait_set(1, context)
        wait_set.clear_entities()
        wait_set.add_subscription(subscription.handle)
        started = time.monotonic()
        wait_set.wait(20_000_000)
        assert 0.01 <= time.monotonic() - started < 5.0
    finally:
        node.destroy_node()


def test_a_service_wait_set_lists_a_service_with_a_request_waiting(context) -> None:
    """What Spinner's look for service requests relies on: add_service, wait(0), get_ready_entities."""
    from std_srvs.srv import SetBool

    node = rclpy.create_node("compat_service", context=context)
    try:
        service = node.create_service(SetBool, "/surge_sil_compat_service", lambda _, response: response)
        client = node.create_client(SetBool, "/surge_sil_compat_service")
        wait_set = new_wait_set(0, context, services=1)

        def ready() -> list[int]:
            wait_set.clear_entities()
            wait_set.add_service(service.handle)
            wait_set.wait(0)
            return wait_set.get_ready_entities("service")

        assert ready() == []
        assert client.wait_for_service(timeout_sec=10)
        client.call_async(SetBool.Request(data=True))
        deadline = time.monotonic() + 10
        while not ready() and time.monotonic() < deadline:
            time.sleep(0.005)
        assert ready() == [service.handle.pointer]
    finally:
        node.destroy_node()


def test_time_source_clock_reader_is_removed_and_the_clock_stays_ros_time(context) -> None:
    node = rclpy.create_node(
        "compat_clock", context=context, parameter_overrides=[Parameter("use_sim_time", value=True)]
    )
    try:
        clock_readers = [s for s in node.subscriptions if s.topic_name == "/clock"]
        assert len(clock_readers) == 1 and node._time_source._clock_sub is clock_readers[0]
        assert remove_time_source_clock_reader(node) is True
        assert not [s for s in node.subscriptions if s.topic_name == "/clock"]
        assert node._time_source._clock_sub is None
        assert node.get_clock().ros_time_is_active
        assert remove_time_source_clock_reader(node) is False
    finally:
        node.destroy_node()


def test_rcl_error_is_what_rclpy_init_raises_for_an_unreadable_params_file(tmp_path) -> None:
    import rclpy

    from surge_sil.nodes._rclpy_compat import rcl_error, rcl_message

    context = rclpy.Context()
    with pytest.raises(rcl_error(), match="params file") as raised:
        rclpy.init(args=["--ros-args", "--params-file", str(tmp_path / "missing.yaml")], context=context)
    assert ", at " in str(raised.value) and ", at " not in rcl_message(raised.value)  # rcl's file:line trail
    assert "params file" in rcl_message(raised.value)


@pytest.mark.skipif(not os.path.isdir("/dev/shm"), reason="Fast DDS shared memory lives in /dev/shm")
def test_a_lifecycle_node_keeps_its_participant_until_its_state_machine_is_destroyed(
    context, shm_segments
) -> None:
    from rclpy.lifecycle import LifecycleNode

    from surge_sil.nodes._rclpy_compat import destroy_lifecycle_state_machine

    before = shm_segments()
    node = LifecycleNode("compat_lifecycle", context=context)  # the context's only node: its participant
    created = shm_segments() - before
    assert created, "the participant should have made a shared-memory segment"
    node.destroy_node()
    assert created <= shm_segments()  # rclpy 7.1: the state machine still holds the node and its participant
    destroy_lifecycle_state_machine(node)
    assert not created & shm_segments()  # now the participant, and its segment, are gone


def test_a_routed_publish_replaces_the_publishers_own_until_unrouted(context) -> None:
    node = rclpy.create_node("compat_route", context=context)
    try:
        publisher = node.create_publisher(TwistStamped, "/surge_sil_compat_route", BENCH_QOS)
        sent: list[object] = []
        route_publish(publisher, sent.append)
        publisher.publish(b"payload")  # what the nodes call: the instance attribute wins over the class's
        assert sent == [b"payload"]
        unroute_publish(publisher)
        publisher.publish(TwistStamped())  # rclpy's own again
        with pytest.raises(TypeError):
            publisher.publish(1.0)
        assert sent == [b"payload"]
        unroute_publish(publisher)  # a second undo is harmless
    finally:
        node.destroy_node()
