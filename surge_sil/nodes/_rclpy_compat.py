"""Every use of rclpy internals in one place, each pinned by test/unit/test_rclpy_compat.py.

The bench's spin loop takes raw messages straight from an rcl wait set (no executor per message), a
sim-time node drops the /clock reader of its TimeSource, the lifecycle controller frees its state
machine when it is destroyed, and a composed run routes a publisher's ``publish`` in memory. rclpy
offers no public API for these; these helpers are the only code that reaches past it, so an rclpy
upgrade breaks here and in that test first.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import partial
from typing import Any

from rclpy.context import Context
from rclpy.node import Node
from rclpy.publisher import Publisher
from rclpy.subscription import Subscription

__all__ = [
    "RawTake",
    "destroy_lifecycle_state_machine",
    "new_wait_set",
    "raw_take",
    "rcl_error",
    "rcl_message",
    "remove_time_source_clock_reader",
    "route_publish",
    "unroute_publish",
]

#: What ``raw_take`` returns: (message or serialized bytes, message info dict), None when nothing is waiting.
RawTake = tuple[Any, dict[str, Any]] | None


def new_wait_set(subscriptions: int, context: Context, services: int = 0) -> Any:
    """A wait set for n subscriptions and m services (``add_subscription``, ``add_service``, ``wait``).

    ``clear_entities`` and add every entity again before each ``wait`` (rcl clears those not ready, and
    waiting on a cleared set crashes); ``get_ready_entities("service")`` lists the ready services.
    """
    from rclpy.impl.implementation_singleton import rclpy_implementation

    return rclpy_implementation.WaitSet(subscriptions, 0, 0, 0, services, 0, context.handle)


def rcl_error() -> type[Exception]:
    """The exception rcl's C layer raises (e.g. ``rclpy.init`` with an unreadable ``--params-file``)."""
    from rclpy.impl.implementation_singleton import rclpy_implementation

    return rclpy_implementation.RCLError


def rcl_message(error: Exception) -> str:
    """An rcl error's message without the ``, at file.c:line`` trail rcl appends for each layer."""
    return str(error).split(", at ")[0]


def raw_take(subscription: Subscription) -> Callable[[], RawTake]:
    """``take()`` of ``subscription``: (payload, info) or None; bytes when raw (a C partial: no overhead)."""
    return partial(subscription.handle.take_message, subscription.msg_type, subscription.raw)


def remove_time_source_clock_reader(node: Node) -> bool:
    """Destroy the /clock reader of the node's TimeSource (its clock stays ROS time); True if it had one."""
    time_source = node._time_source
    subscription = time_source._clock_sub
    if subscription is None:
        return False
    node.destroy_subscription(subscription)
    time_source._clock_sub = None
    return True


def destroy_lifecycle_state_machine(node: Node) -> None:
    """Free a lifecycle node's rcl state machine, which holds the node's handle and so its DDS participant.

    rclpy 7.1's ``destroy_node`` leaves it to the garbage collector: a process that ends without the
    interpreter's teardown (nodes.spinning.exit_process) kept its participant, whose /dev/shm segment
    (~0.5 MB of RAM) then outlived it, one per controller_node run.
    """
    node._state_machine.destroy_when_not_in_use()


def route_publish(publisher: Publisher, publish: Callable[[Any], None]) -> None:
    """Make ``publisher.publish(msg)`` call ``publish`` (the nodes publish through the attribute)."""
    publisher.publish = publish  # type: ignore[method-assign]


def unroute_publish(publisher: Publisher) -> None:
    """Undo ``route_publish``: ``publisher.publish`` is rclpy's again."""
    publisher.__dict__.pop("publish", None)
