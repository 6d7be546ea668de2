"""recorder_node: records every /surge/* topic and /clock, bytes unchanged, into a rosbag2 MCAP bag.

Subscriptions are raw (the CDR bytes rclpy receives are written through, never deserialized), reliable
and keep-all, and all exist from start-up, so a plant that waits for its subscribers to match loses none.
With ``wait_for_publishers`` the /clock subscription comes last, once every other recorded topic has a
matched publisher: a lockstep plant waits for its /clock readers, so t = 0 then also waits until the
recorder hears writers it cannot otherwise vouch for (a user's own controller, which waits for no reader).

Log time: a message whose first field is a Header or a Time (every bench topic, and /clock) is logged at
that stamp, i.e. at its simulated sample time t_k; other types at the node clock's receive time. Bags
then have identical log times run to run, free of receive-time jitter and sim-time lag.

Stopping: SIGINT/SIGTERM end recording; the node keeps taking messages until none has arrived for
``drain_quiet`` seconds and the latest stamps of the stamped topics that still have a publisher lie within
one ``dt`` (equal without ``dt``), at most ``drain_timeout`` seconds. (DDS repairs a dropped sample only
at the writer's next heartbeat, seconds later, so a quiet moment alone does not prove a topic's tail has
arrived.) Then it finalises the bag (MCAP summary + footer, metadata.yaml) and logs the per-topic counts;
a second signal skips the drain.
With ``expected_samples`` > 0 the node stops by itself once every stamped topic has delivered sample N-1
(stamp (N-1)*dt): reliable DDS delivers each writer's samples in order, so nothing earlier is missing.
After SIGKILL there is no metadata.yaml and no MCAP footer, but a streaming MCAP reader reads the .mcap up
to its last chunk; lost are at most ``chunk_messages`` - 1 taken messages, all taken within the last
``chunk_period`` (the chunk is flushed by age after every spin pass), plus what DDS had not yet delivered.
"""

from __future__ import annotations

import json
import sys
import time
from collections.abc import Callable, Sequence

import rclpy
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.exceptions import ParameterException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.subscription import Subscription

import surge_sil
from surge_sil._interrupts import interrupts_deferred
from surge_sil.bags.errors import BagError
from surge_sil.bags.schemas import is_stamped
from surge_sil.bags.writer import DEFAULT_CHUNK_MESSAGES, DEFAULT_CHUNK_PERIOD_S, BagWriter
from surge_sil.core.errors import SurgeSilError
from surge_sil.interface import METADATA_PREFIX, TOPIC_CLOCK, TOPIC_TYPES, RunMetadata, cdr_stamp_ns
from surge_sil.nodes.parameters import refuse_unknown_command_line_parameters
from surge_sil.nodes.sim_time import set_stamp, stamp_clock
from surge_sil.nodes.spinning import Spinner, StopRequests, exit_process, init_ros, tear_down
from surge_sil.nodes.wire import RECORDER_QOS, message_class

#: Seconds the recorder lets messages accumulate between wake-ups.
RECORD_BATCH_S = 0.02
#: How often the recorder looks for the publishers /clock waits for, and after how long it says which are
#: missing (then again whenever that list changes) [ns].
PUBLISHER_POLL_NS = 5_000_000
PUBLISHER_WAIT_LOG_NS = 2_000_000_000
#: The bag directory (in the working directory) when no bag_path is given, as `ros2 bag record` names it.
DEFAULT_BAG_NAME = "rosbag2_%Y_%m_%d-%H_%M_%S"


class RecorderParameterError(BagError):
    """A recorder parameter is missing or invalid."""


class RecorderNode(Node):
    """Subscribes to the bench topics and writes each message, unchanged, to a rosbag2 MCAP bag.

    A RunNode (surge_sil.nodes.base): ``finished`` once the final sample is in on every stamped topic.
    """

    exit_code = 0
    failure: str | None = None

    def __init__(self, command_line: Sequence[str] = (), **node_kwargs: object) -> None:
        """``command_line``: argv, whose ``-p`` names must be this node's (checked before the bag)."""
        super().__init__("recorder_node", **node_kwargs)
        declare = self._declare
        topics = declare("topics", list(TOPIC_TYPES), "topics to record (before remapping)")
        topic_types = declare(
            "topic_types",
            Parameter.Type.STRING_ARRAY,
            "type per topic, parallel to `topics`; unset: bench types",
        )
        bag_path = declare(
            "bag_path", "", "bag directory to create (must not exist); empty: rosbag2_<date-time> here"
        )
        compression = declare("compression", "zstd", "MCAP chunk compression: zstd | none")
        chunk_messages = declare("chunk_messages", DEFAULT_CHUNK_MESSAGES, "messages per MCAP chunk, at most")
        chunk_period = declare("chunk_period", DEFAULT_CHUNK_PERIOD_S, "seconds before a chunk is flushed")
        self.drain_quiet = declare("drain_quiet", 0.25, "on stop, drain until no message for this many s")
        self.drain_timeout = declare("drain_timeout", 4.0, "on stop, drain for at most this many s")
        expected_samples = declare(
            "expected_samples", 0, "stop after sample N-1 on all stamped topics; 0: off"
        )
        wait_for_publishers = declare(
            "wait_for_publishers",
            False,
            f"subscribe {TOPIC_CLOCK} only once every other recorded topic has a matched publisher",
        )
        metadata = {
            name: declare(name, "", f"run metadata {METADATA_PREFIX}{name}", dynamic_typing=True)
            for name in RunMetadata.names()
        }
        if not bag_path:  # what `ros2 bag record` does without -o
            bag_path = time.strftime(DEFAULT_BAG_NAME)
        types = self._topic_types(list(topics), list(topic_types or []))
        custom_data = self._custom_data(metadata)
        self.final_stamp_ns = self._final_stamp_ns(int(expected_samples), metadata["dt"])
        self.level_tolerance_ns = self._sample_period_ns(metadata["dt"]) or 0
        classes = {topic: message_class(msgtype) for topic, msgtype in types.items()}
        stamped = {topic: is_stamped(msgtype) for topic, msgtype in types.items()}  # unknown types fail here
        refuse_unknown_command_line_parameters(self, command_line)

        self.writer = BagWriter(
            bag_path,
            custom_data=custom_data,
            compression=compression,
            chunk_messages=int(chunk_messages),
            chunk_period=float(chunk_period),
        ).open()
        self.latest_stamp_ns: dict[str, int] = {}  # per stamped topic, once it has a message
        self.stamped_topics: set[str] = set()
        self.subscriptions_by_topic: dict[str, Subscription] = {}
        # (topic, message class, callback) of the /clock subscription while it waits for the other publishers
        self._deferred: tuple[str, type, Callable[[bytes], None]] | None = None
        self._next_publisher_check_ns = 0
        self._waiting_since_ns = time.monotonic_ns()
        self._waiting_logged: list[str] = []  # the topics the last 'waiting for a publisher' line named
        self._sim_clock = stamp_clock(self) if TOPIC_CLOCK in types else None  # from the /clock it records
        for topic, msgtype in types.items():  # channels in `topics` order, whenever each subscription comes
            callback = self._channel(topic, msgtype, stamped[topic])
            if wait_for_publishers and topic == TOPIC_CLOCK and len(types) > 1:
                self._deferred = (topic, classes[topic], callback)
            else:
                self._subscribe(topic, classes[topic], callback)
        self.get_logger().info(f"recording {len(types)} topics to {bag_path}")

    def _declare(
        self, name: str, default: object, description: str, *, dynamic_typing: bool = False
    ) -> object:
        descriptor = ParameterDescriptor(description=description, dynamic_typing=dynamic_typing)
        return self.declare_parameter(name, default, descriptor).value

    @staticmethod
    def _topic_types(topics: list[str], topic_types: list[str]) -> dict[str, str]:
        if topic_types and len(topic_types) != len(topics):
            raise RecorderParameterError(
                f"'topic_types' has {len(topic_types)} entries for {len(topics)} 'topics'; give one per topic"
            )
        if topic_types:
            return dict(zip(topics, topic_types, strict=True))
        unknown = [topic for topic in topics if topic not in TOPIC_TYPES]
        if unknown:
            raise RecorderParameterError(
                f"no known message type for {', '.join(unknown)}; set 'topic_types' (one type per topic)"
            )
        return {topic: TOPIC_TYPES[topic] for topic in topics}

    @staticmethod
    def _custom_data(metadata: dict[str, object]) -> dict[str, str]:
        run = RunMetadata.of(**{**metadata, "version": metadata["version"] or surge_sil.__version__})
        if run.controller_params is not None:
            try:
                json.loads(run.controller_params)
            except json.JSONDecodeError as error:
                raise RecorderParameterError(f"'controller_params' must be JSON text: {error}") from None
        return run.to_custom_data()

    @staticmethod
    def _sample_period_ns(dt: object) -> int | None:
        """The ``dt`` parameter in integer ns, or None when it is not a positive number."""
        if not isinstance(dt, float | int) or isinstance(dt, bool) or dt <= 0:
            return None
        return round(dt * 1e9)

    def _final_stamp_ns(self, expected_samples: int, dt: object) -> int | None:
        if expected_samples <= 0:
            return None
        dt_ns = self._sample_period_ns(dt)
        if dt_ns is None:
            raise RecorderParameterError("'expected_samples' needs the sample period 'dt' (seconds, > 0)")
        return (expected_samples - 1) * dt_ns

    def _channel(self, topic: str, msgtype: str, stamped: bool) -> Callable[[bytes], None]:
        """Add ``topic``'s channel to the bag; the callback that writes one of its raw messages."""
        resolved = self.resolve_topic_name(topic)  # after remapping: the name the bag records
        connection = self.writer.add_topic(resolved, msgtype)
        write = self.writer.write
        callback: Callable[[bytes], None]
        if stamped:
            self.stamped_topics.add(resolved)
            latest_stamp_ns = self.latest_stamp_ns
            sim_clock = self._sim_clock if topic == TOPIC_CLOCK else None

            def callback(payload: bytes) -> None:
                stamp_ns = cdr_stamp_ns(payload)
                write(connection, stamp_ns, payload)
                latest_stamp_ns[resolved] = stamp_ns
                if sim_clock is not None:
                    set_stamp(sim_clock, stamp_ns)
        else:
            clock = self.get_clock()

            def callback(payload: bytes) -> None:
                write(connection, clock.now().nanoseconds, payload)

        return callback

    def _subscribe(self, topic: str, message_class: type, callback: Callable[[bytes], None]) -> None:
        self.subscriptions_by_topic[self.resolve_topic_name(topic)] = self.create_subscription(
            message_class, topic, callback, RECORDER_QOS, raw=True
        )

    def deadline_ns(self) -> int | None:
        """Spinner: while /clock waits for the other topics' publishers, when to look again."""
        return self._next_publisher_check_ns if self._deferred is not None else None

    def on_deadline(self, now_ns: int) -> None:
        """Spinner: subscribe /clock once every other recorded topic has a publisher; say what is missing."""
        missing = [t for t, s in self.subscriptions_by_topic.items() if s.get_publisher_count() < 1]
        if not missing:
            topic, message_class, callback = self._deferred
            self._deferred = None
            self._subscribe(topic, message_class, callback)
            self.get_logger().info(f"every recorded topic has a publisher; subscribed {topic}")
            return
        if missing != self._waiting_logged and now_ns - self._waiting_since_ns >= PUBLISHER_WAIT_LOG_NS:
            self._waiting_logged = missing  # said again whenever the list changes (DDS matches one by one)
            self.get_logger().info(
                f"waiting for a publisher on {', '.join(missing)} before subscribing {TOPIC_CLOCK} "
                "(a lockstep plant starts once the recorder reads every topic)"
            )
        self._next_publisher_check_ns = now_ns + PUBLISHER_POLL_NS

    def _topics_at(self, stamp_ns: int) -> set[str]:
        return {topic for topic, latest in self.latest_stamp_ns.items() if latest >= stamp_ns}

    @property
    def complete(self) -> bool:
        """Whether every stamped topic has delivered the final sample (only with ``expected_samples``)."""
        return self.final_stamp_ns is not None and self._topics_at(self.final_stamp_ns) >= self.stamped_topics

    @property
    def level(self) -> bool:
        """Whether the latest stamps of the stamped topics that still have a publisher are within one ``dt``.

        A topic whose writer is gone (a stopped graph or player) sends nothing more, so it holds nothing.
        A stamped topic that has a publisher must have delivered a message (a recorder started on its own
        stops at once).
        """
        stamps = self.latest_stamp_ns
        subscriptions = self.subscriptions_by_topic
        publishing = {
            topic
            for topic in self.stamped_topics
            if topic in subscriptions and subscriptions[topic].get_publisher_count()
        }
        if not publishing <= stamps.keys():
            return False
        live = [stamps[topic] for topic in publishing]  # a topic whose writer is gone sends no more
        return max(live, default=0) - min(live, default=0) <= self.level_tolerance_ns

    @property
    def finished(self) -> bool:
        """RunNode: the recorder's part of a run is done once it is complete."""
        return self.complete

    def complete_pending(self) -> None:
        """RunNode: the recorder publishes nothing."""

    def end_run(self) -> None:
        """RunNode: finalise the bag."""
        self.finish()

    def wait_for_acks(self, timeout_s: float = 0.0) -> None:
        """RunNode: the recorder publishes nothing to be acknowledged."""

    def wait_for_readers(self, limit_s: float = 0.0) -> None:
        """RunNode: the recorder publishes nothing to be acknowledged."""

    def destroy_node(self) -> None:
        """Finalise the bag if nothing has yet, then destroy the node.

        So a composed run whose stop a second Ctrl-C cut short still leaves a whole bag, as the recorder's
        own process does.
        """
        if self.writer.is_open:
            self.finish()
        super().destroy_node()

    def message_total(self) -> int:
        """Messages recorded so far, all topics."""
        return sum(self.writer.counts.values())

    def finish(self) -> dict[str, int]:
        """Finalise the bag and log what was recorded per topic; returns the counts.

        A Ctrl-C meanwhile (a composed run's second one) is raised once the bag is whole.
        """
        with interrupts_deferred():
            self.writer.close()
        counts = self.writer.counts
        logger = self.get_logger()
        for topic, count in counts.items():
            logger.info(f"recorded {count} messages on {topic}")
        logger.info(f"bag {self.writer.path} complete: {sum(counts.values())} messages")
        if self.final_stamp_ns is not None and not self.complete:
            missing = sorted(self.stamped_topics - self._topics_at(self.final_stamp_ns))
            logger.warning(
                f"final sample (stamp {self.final_stamp_ns} ns) not received on {', '.join(missing)}"
            )
        return counts


def record(node: RecorderNode, spin_once: Callable[[], None], stops: StopRequests) -> None:
    """Spin until a stop signal or completion, then drain until quiet and level (or the drain timeout).

    ``spin_once`` handles what is waiting and then waits a bounded time (<= 50 ms) for more.
    """
    writer = node.writer
    while not stops.count and not node.complete:
        spin_once()
        writer.flush_if_due()
    drain_until = time.monotonic() + node.drain_timeout
    last_total, last_change = node.message_total(), time.monotonic()
    while stops.count < 2 and not node.complete:
        now = time.monotonic()
        if (now - last_change >= node.drain_quiet and node.level) or now >= drain_until:
            break
        spin_once()
        writer.flush_if_due()
        total = node.message_total()
        if total != last_total:
            last_total, last_change = total, time.monotonic()


def main(args: list[str] | None = None) -> int:
    """Entry point of ``recorder_node``: record until SIGINT/SIGTERM (or completion), then finalise."""
    try:
        stops = init_ros(args)
        with stops.interrupting():
            node = RecorderNode(sys.argv if args is None else args)
    except KeyboardInterrupt:  # a signal while it was being built: no bag was created yet
        rclpy.try_shutdown()
        return 0
    except (SurgeSilError, ParameterException) as error:  # rclpy's: a start-up value of the wrong type
        print(f"recorder_node: error: {error}", file=sys.stderr)  # as every node and command says it
        rclpy.try_shutdown()
        return getattr(error, "exit_code", RecorderParameterError.exit_code)
    # Raw messages straight from an rcl wait set, woken once per 20 ms batch: the recorder is off the
    # loop's critical path, so batching halves its CPU without slowing the graph.
    spinner = Spinner([node], stops, batch_s=RECORD_BATCH_S)
    try:
        record(node, spinner.spin_once, stops)
    finally:
        node.finish()
        spinner.shutdown()
        tear_down(node)
    exit_process(0)  # the bag is closed: skip the interpreter's teardown


if __name__ == "__main__":
    sys.exit(main())
