"""replay_node: publishes a bag's messages on their topics with the recorded timing, payloads unchanged.

Like ``ros2 bag play``: parameters ``bag`` (path), ``rate``, ``loop``, ``start_offset`` [s], ``topics``
(empty: all), ``clock`` (publish /clock from bag time), ``delay``: wait up to this many seconds for every
played topic to have a subscriber before the first message (DDS discovery takes a moment). Topics are
renamed with ordinary ROS remapping (``--ros-args -r old:=new``).
Serialized CDR bytes are handed to ``Publisher.publish`` directly (rclpy publishes bytes raw).
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable

import rclpy
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.duration import Duration
from rclpy.exceptions import ParameterException
from rclpy.node import Node
from rclpy.parameter import Parameter

from surge_sil.bags.errors import CorruptBagError
from surge_sil.bags.reader import Bag, open_bag
from surge_sil.core.errors import SurgeSilError
from surge_sil.interface import CLOCK, TOPIC_CLOCK, encode_clock
from surge_sil.nodes._rclpy_compat import rcl_error, rcl_message
from surge_sil.nodes.parameters import refuse_unknown_command_line_parameters
from surge_sil.nodes.playback import DEFAULT_DELAY_S, PlaybackOptions, ReplayError, playback
from surge_sil.nodes.spinning import exit_process, init_ros, tear_down
from surge_sil.nodes.wire import REPLAY_QOS, message_class

ACK_TIMEOUT_S = 5.0
#: After a stop (SIGINT), how long in all the readers may take to acknowledge what was sent [s].
STOP_ACK_TIMEOUT_S = 0.5
_POLL_S = 0.05


class ReplayNode(Node):
    """Holds one raw publisher per bag topic (plus /clock) and publishes a playback plan in real time."""

    def __init__(
        self,
        bag: Bag | None = None,
        options: PlaybackOptions | None = None,
        delay: float | None = None,
        **node_kwargs: object,
    ) -> None:
        super().__init__("replay_node", **node_kwargs)
        describe = ParameterDescriptor
        bag_path = self.declare_parameter("bag", "", describe(description="bag to play")).value
        rate = self.declare_parameter("rate", 1.0, describe(description="playback speed factor")).value
        loop = self.declare_parameter("loop", False, describe(description="play again from the start")).value
        start = self.declare_parameter(
            "start_offset", 0.0, describe(description="start this far in [s]")
        ).value
        topics = self.declare_parameter(
            "topics", Parameter.Type.STRING_ARRAY, describe(description="topics to play; unset: all")
        ).value
        clock = self.declare_parameter(
            "clock", False, describe(description=f"publish {TOPIC_CLOCK} from bag time")
        ).value
        wait = self.declare_parameter(
            "delay", DEFAULT_DELAY_S, describe(description="wait up to this long for subscribers [s]")
        ).value
        if bag is None:
            if not bag_path:
                raise SurgeSilError(
                    "replay_node needs the parameter 'bag' (a rosbag2 directory or .mcap file)"
                )
            bag = open_bag(bag_path)
        if options is None:
            options = PlaybackOptions(float(rate), bool(loop), float(start), list(topics or []), bool(clock))
        self.bag = bag
        self.options = options
        self.delay = float(wait) if delay is None else delay
        topics_to_play = options.validate(bag)
        played = {topic: bag.topics[topic].msgtype for topic in topics_to_play}
        if options.clock:
            played[TOPIC_CLOCK] = CLOCK
        self._refuse_type_clashes(played)
        self.publishers_by_topic = {
            topic: self.create_publisher(message_class(bag.topics[topic].msgtype), topic, REPLAY_QOS)
            for topic in topics_to_play
        }
        self.clock_publisher = (
            self.create_publisher(message_class(CLOCK), TOPIC_CLOCK, REPLAY_QOS) if options.clock else None
        )

    def _refuse_type_clashes(self, played: dict[str, str]) -> None:
        """Refuse two played topics of different types that remapping sends to one name (ROS allows one)."""
        seen: dict[str, tuple[str, str]] = {}
        for topic, msgtype in played.items():
            name = self.resolve_topic_name(topic)
            other = seen.setdefault(name, (topic, msgtype))
            if other[1] != msgtype:
                raise ReplayError(
                    f"{other[0]} ({other[1]}) and {topic} ({msgtype}) would both be published on {name}; "
                    "a ROS topic has one type: remap one of them elsewhere, or leave it out with --topics"
                )

    def play(self, stopped: Callable[[], bool] = lambda: False) -> int:
        """Publish the plan with the recorded timing until it ends or ``stopped()``; the messages sent.

        The loop checks ``stopped`` before every publish and while it sleeps, and the caller shuts the
        context down only after it returns: a stop never races a publish.
        """
        self.wait_for_subscribers(self.delay, stopped)
        start = time.monotonic()
        sent = 0
        last_clock: int | None = None
        for item in playback(self.bag, self.options):
            if not self._sleep_until(start + item.wall_offset_s, stopped):
                break
            if self.clock_publisher is not None and item.bag_time_ns != last_clock:
                self.clock_publisher.publish(encode_clock(item.bag_time_ns))
                last_clock = item.bag_time_ns
            try:
                self.publishers_by_topic[item.topic].publish(item.payload)
            except rcl_error() as error:  # a payload the middleware refuses to send as the topic's type
                msgtype = self.bag.topics[item.topic].msgtype
                raise CorruptBagError(
                    f"{self.bag.path}: {item.topic}: the message at bag time {item.bag_time_ns} ns "
                    f"({len(item.payload)} bytes) cannot be published as {msgtype} ({rcl_message(error)}); "
                    f"its payload does not fit the type (leave the topic out with --topics)"
                ) from None
            sent += 1
        self.wait_for_delivery(STOP_ACK_TIMEOUT_S if stopped() else ACK_TIMEOUT_S)
        return sent

    @staticmethod
    def _sleep_until(deadline: float, stopped: Callable[[], bool]) -> bool:
        """Sleep until ``deadline`` (monotonic) in short slices; False as soon as ``stopped()``."""
        while not stopped():
            wait = deadline - time.monotonic()
            if wait <= 0:
                return True
            time.sleep(min(wait, _POLL_S))
        return False

    def all_publishers(self) -> list:
        """The topic publishers and, with ``clock``, the /clock publisher."""
        clock = [self.clock_publisher] if self.clock_publisher is not None else []
        return [*self.publishers_by_topic.values(), *clock]

    def wait_for_subscribers(self, timeout_s: float, stopped: Callable[[], bool] = lambda: False) -> None:
        """Wait until every publisher has matched a subscriber, ``timeout_s`` has passed, or ``stopped()``."""
        publishers = self.all_publishers()
        deadline = time.monotonic() + timeout_s
        while (
            time.monotonic() < deadline
            and not stopped()
            and any(p.get_subscription_count() == 0 for p in publishers)
        ):
            time.sleep(_POLL_S)

    def wait_for_delivery(self, timeout_s: float = ACK_TIMEOUT_S) -> None:
        """Block until reliable subscribers acknowledged everything (at most ``timeout_s`` in all)."""
        deadline = time.monotonic() + timeout_s
        for publisher in self.all_publishers():
            left = max(0.0, deadline - time.monotonic())
            publisher.wait_for_all_acked(Duration(nanoseconds=int(left * 1e9)))


def main(args: list[str] | None = None) -> int:
    """Entry point of ``replay_node``: play the bag (once, or with loop forever); a signal stops it: 0."""
    node: ReplayNode | None = None
    try:
        stops = init_ros(args)  # rclpy's own handler off: the node owns the shutdown, after the last publish
        with stops.interrupting():
            node = ReplayNode()
        refuse_unknown_command_line_parameters(node, sys.argv if args is None else args)
        sent = node.play(lambda: stops.count > 0)
        verb = "stopped by a signal after" if stops.count else "replayed"
        node.get_logger().info(f"{verb} {sent} messages from {node.bag.path}")
    except KeyboardInterrupt:  # a signal while it was being built
        return 0
    except (SurgeSilError, ParameterException) as error:  # rclpy's: a start-up value of the wrong type
        print(f"replay_node: error: {error}", file=sys.stderr)
        return getattr(error, "exit_code", SurgeSilError.exit_code)
    finally:
        if node is not None:
            tear_down(node)
        rclpy.try_shutdown()
    exit_process(0)  # delivered (or given up on after a stop) and shut down: skip the interpreter's teardown


if __name__ == "__main__":
    sys.exit(main())
