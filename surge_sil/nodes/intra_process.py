"""Intra-process delivery for a composed run: a raw message goes from publisher to subscription in memory.

Every node of ``surge-sil run --compose`` lives in one process on one Spinner, yet each message still made
the round trip through DDS (write, shared-memory hand-over, listener thread, wait set, take). As rclcpp's
intra-process manager does for components, a publisher whose every matched reader is a raw subscription
of this process hands the serialized bytes to those subscriptions' callbacks (through one queue, in
publish order) instead. While DDS counts a reader more (``ros2 topic echo``, ``ros2 bag record``, a
subscription that is not raw), every message of that publisher goes through DDS to all its readers, the
process's own included: the count is read before every message that would go in memory (so a reader
DDS has just matched gets that message on), and every SLOW_POLL_NS by the Spinner (so a reader that
has gone gives the memory way back). Each message travels one way only, so none is lost or delivered
twice; the nodes join samples by stamp, so a switch of way between two samples changes nothing they
compute. The payload bytes are the publisher's own: a bag records exactly the same messages.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Iterable
from typing import Any

from rclpy.publisher import Publisher
from rclpy.serialization import serialize_message

from surge_sil.nodes._rclpy_compat import route_publish, unroute_publish

__all__ = ["LocalRoutes"]


class LocalRoutes:
    """The in-process routes between the publishers and raw subscriptions of the nodes of one Spinner.

    ``pending`` holds (subscription id, callback, payload) in publish order; the Spinner runs them.
    """

    def __init__(self) -> None:
        self.pending: deque[tuple[int, Callable[[bytes], None], bytes]] = deque()
        self._routes: list[_Route] = []

    def route(self, publishers: Iterable[Any], subscriptions: Iterable[Any]) -> None:
        """Route every plain publisher to this process's raw subscriptions of the same topic and type.

        Deliveries still pending for a subscription that is gone are dropped, as DDS drops its queue.
        """
        self.clear()
        subscriptions = [s for s in subscriptions if s.raw]
        live = {id(s) for s in subscriptions}
        if any(key not in live for key, _, _ in self.pending):
            kept = [item for item in self.pending if item[0] in live]
            self.pending.clear()
            self.pending.extend(kept)
        for publisher in publishers:
            if type(publisher) is not Publisher:  # e.g. a LifecyclePublisher, which gates its own publish
                continue
            readers = [
                (id(s), s.callback)
                for s in subscriptions
                if s.topic_name == publisher.topic_name and s.msg_type is publisher.msg_type
            ]
            if readers:
                self._routes.append(_Route(publisher, readers, self.pending))

    def recount(self) -> None:
        """Look again whether each routed publisher has a reader outside this process (DDS's match count)."""
        for route in self._routes:
            route.recount()

    def clear(self) -> None:
        """Give every routed publisher its DDS-only publish back."""
        for route in self._routes:
            unroute_publish(route.publisher)
        self._routes = []


class _Route:
    """One publisher's in-process readers; its ``publish`` hands them each message unless DDS has more."""

    def __init__(
        self,
        publisher: Publisher,
        readers: list[tuple[int, Callable[[bytes], None]]],
        pending: deque[tuple[int, Callable[[bytes], None], bytes]],
    ) -> None:
        self.publisher = publisher
        self.readers = readers
        self.pending = pending
        self.dds_publish = publisher.publish
        self.recount()
        route_publish(publisher, self.publish)

    def recount(self) -> None:
        """Whether DDS matches a reader that is not one of ours (then every message goes through DDS)."""
        self.through_dds = self.publisher.get_subscription_count() > len(self.readers)

    def publish(self, msg: Any) -> None:
        """``publisher.publish``: serialized bytes to the in-process readers, or everything through DDS.

        Before a message goes in memory the match count is read again (~1 µs): a reader outside the
        process that DDS has just matched gets this message and every later one.
        """
        if self.through_dds or self.publisher.get_subscription_count() > len(self.readers):
            self.through_dds = True
            self.dds_publish(msg)
            return
        if isinstance(msg, bytes):
            data = msg
        elif isinstance(msg, self.publisher.msg_type):
            data = serialize_message(msg)
        else:
            raise TypeError(f"Expected {self.publisher.msg_type}, got {type(msg)}")
        append = self.pending.append
        for key, callback in self.readers:
            append((key, callback, data))
