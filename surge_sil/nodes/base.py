"""The bench node: config parameters, output gating, sim time from stamps, a run result, and its joins.

``BenchNode`` is what every node of the loop derives from and what a supervisor relies on (``RunNode``);
``SampleGrid`` maps stamps to sample indices exactly as the offline core does; ``StampJoin`` is the one
"buffer by stamp, step while the next sample is in" join of the sensor, controller and plant;
``ClockDrivenSource`` answers clock ticks (wave, reference); ``run_node`` is an executable's body.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Sequence
from typing import Any, Protocol, runtime_checkable

import rclpy
from rclpy.duration import Duration
from rclpy.exceptions import ParameterException
from rclpy.node import Node
from rosgraph_msgs.msg import Clock

from surge_sil.core.config import SilConfig
from surge_sil.core.errors import SurgeSilError
from surge_sil.core.lti import use_sampled_cache
from surge_sil.core.sampled_cache import SampledCache
from surge_sil.errors import ExitCode
from surge_sil.interface import (
    NS_PER_S,
    TOPIC_CLOCK,
    TOPIC_LOCKSTEP_TICKS,
    TOPIC_WRITER_STALLS,
    StampedCodec,
    decode_clock,
)
from surge_sil.interface.ranges import DURATION_RANGE_S, LAST_SAMPLE_RANGE, READER_STALL_S
from surge_sil.nodes._rclpy_compat import rcl_error, rcl_message
from surge_sil.nodes.parameters import (
    NodeFailure,
    StartupParameterError,
    declare,
    refuse_unknown_command_line_parameters,
)
from surge_sil.nodes.sim_time import set_stamp, stamp_clock
from surge_sil.nodes.spinning import (
    STOP_WATCHDOG_S,
    Spinner,
    arm_stop_watchdog,
    exit_process,
    init_ros,
    tear_down,
)
from surge_sil.nodes.wire import BENCH_QOS, STALL_QOS

__all__ = [
    "ACK_TIMEOUT_S",
    "STOP_ACK_TIMEOUT_S",
    "BenchNode",
    "ClockDrivenSource",
    "RunNode",
    "SampleGrid",
    "StampJoin",
    "run_node",
]

#: How often a node re-checks whether its outputs have matched their readers [ns].
MATCH_POLL_NS = 2_000_000
#: On shutdown after a failure, how long the readers may take to acknowledge everything the node published,
#: in all [s]; after a complete run, how long before the node says it is waiting for a slow reader.
ACK_TIMEOUT_S = 2.0
#: The same after a SIGINT/SIGTERM: the process must be gone within 2 s of the signal [s].
STOP_ACK_TIMEOUT_S = 0.5
#: A source with lookahead sleeps this long after each drain so its ticks arrive in batches [s].
SOURCE_BATCH_S = 0.010
#: How long one wait for a writer's acknowledgements lasts before the stop request is looked at again [s].
ACK_POLL_S = 0.1


@runtime_checkable
class RunNode(Protocol):
    """What a supervisor needs of a node in a run (BenchNode and the recorder implement it)."""

    finished: bool  # the node is done: its part of the run is complete, or it failed
    exit_code: int  # 0, or the process exit code of its failure
    failure: str | None  # why it failed (None while it has not)

    def get_name(self) -> str:
        """The node's name."""
        ...

    def complete_pending(self) -> None:
        """On a stop: publish what is already computed but not yet sent."""
        ...

    def end_run(self) -> None:
        """The run is over: write what the node leaves behind (report, bag)."""
        ...

    def wait_for_acks(self, timeout_s: float = ACK_TIMEOUT_S) -> None:
        """Let readers acknowledge what the node published."""
        ...

    def wait_for_readers(self, limit_s: float = READER_STALL_S) -> None:
        """The run is complete: let every reader take what the node published, a slow one too."""
        ...


class StampJoin:
    """Inputs buffered by sample index (never by arrival order); sample ``next`` is ready once all hold it.

    The one join of the loop: the sensor joins y_k, the controller r_k and y_m,k, the lockstep plant u_k
    and d_k. ``put`` refuses a sample older than ``next`` (already used); ``take`` pops the ready sample.
    """

    def __init__(self, inputs: Sequence[str]) -> None:
        self.buffers: dict[str, dict[int, float]] = {name: {} for name in inputs}
        self.next = 0

    def put(self, name: str, k: int, value: float) -> bool:
        """Buffer sample k of input ``name``; False (nothing kept) when k is before ``next``."""
        if k < self.next:
            return False
        self.buffers[name][k] = value
        return True

    def ready(self) -> bool:
        """Whether every input holds sample ``next``."""
        k = self.next
        return all(k in buffer for buffer in self.buffers.values())

    def take(self) -> tuple[int, tuple[float, ...]]:
        """(k, the inputs' values) of the ready sample ``next``, removed; ``next`` moves on."""
        k = self.next
        self.next = k + 1
        return k, tuple(buffer.pop(k) for buffer in self.buffers.values())

    def missing(self) -> list[str]:
        """Inputs that do not hold sample ``next`` yet."""
        return [name for name, buffer in self.buffers.items() if self.next not in buffer]

    def has(self, name: str, k: int) -> bool:
        """Whether input ``name`` holds sample k."""
        return k in self.buffers[name]

    def skip_to(self, k: int) -> None:
        """Give up the samples before k (dropping what is buffered of them); ``next`` becomes k."""
        for buffer in self.buffers.values():
            for j in [j for j in buffer if j < k]:
                del buffer[j]
        self.next = k


class SampleGrid:
    """The stamp grid t_k = k·dt_ns [ns]; maps stamps to sample indices and times like the offline core."""

    def __init__(self, config: SilConfig) -> None:
        self.dt = config.plant.dt
        self.dt_ns = config.plant.dt_ns

    def index(self, stamp_ns: int) -> int | None:
        """Sample index of a stamp on the grid, None for an off-grid stamp."""
        k, rest = divmod(stamp_ns, self.dt_ns)
        return k if rest == 0 and k >= 0 else None

    def stamp(self, k: int) -> int:
        """Stamp [ns] of sample k."""
        return k * self.dt_ns

    def time(self, k: int) -> float:
        """t_k [s] computed as the core's time grid does (k · dt)."""
        return k * self.dt


class BenchNode(Node):
    """Base of the bench nodes: config parameters, output gating, acknowledged shutdown, a result.

    Simulated time: with ``use_sim_time`` the node clock is ROS time, set by ``follow_time`` from the
    stamp of each sample the node handles (nodes.sim_time: no /clock reader of its own).
    """

    def __init__(self, name: str, **node_kwargs: Any) -> None:
        super().__init__(name, **node_kwargs)
        self.finished = False
        self.exit_code = 0
        self.failure: str | None = None
        self._gates: list[tuple[Callable[[], bool], Callable[[], None]]] = []
        self._next_match_poll: int | None = None
        #: > 0: run_node spins this node in batches (Spinner batch_s); only for nodes off the critical path.
        self.spin_batch_s = 0.0
        #: Whether the node checked its ``-p`` names itself while it was built (before acting on them).
        self.command_line_checked = False
        #: Whether a stop was requested (run_node's signals): a publish waiting for a reader gives up then.
        self.stop_requested: Callable[[], bool] = lambda: False
        #: The run's last sample (``exit_after_sample``): once it is out the node is finished; -1: never.
        self.exit_after_sample = -1
        self._sim_clock = stamp_clock(self)
        self._stalled_topics: set[str] = set()
        self._stall_publisher: Any = None  # created by the first wait for room (no endpoint until then)
        #: Subscriptions the Spinner leaves to its slow path (rare words; the node may take them itself).
        self.slow_subscriptions: tuple[Any, ...] = ()

    def declare_exit_after_sample(self) -> None:
        """Declare ``exit_after_sample``: a lockstep node ends by itself; no signal cuts its readers short."""
        self.exit_after_sample = declare(
            self,
            "exit_after_sample",
            -1,
            "the run's last sample: once the node has published it, it exits as soon as every reader has "
            f"taken what it published (a slow one gets up to {READER_STALL_S:g} s); -1 = run until stopped "
            "(surge-sil run's lockstep sets it)",
            read_only=True,
            integer=LAST_SAMPLE_RANGE,
        )

    def sent_sample(self, k: int) -> None:
        """Sample k is out; after the run's last one (``exit_after_sample``) the node is finished."""
        if 0 <= self.exit_after_sample <= k:
            self.finished = True

    def send(self, publisher: Any, message: Any) -> None:
        """Publish ``message``; while a reader's queue is full, wait for room instead of dying.

        A keep-all writer holds every sample until each reader has acknowledged it; once its history is
        full (a reader more than 14,000 samples behind, here) rmw_fastrtps fails the write after 100 ms
        with "cannot publish data", which killed the node. Retrying paces the run to the slowest reader.
        """
        try:
            publisher.publish(message)
        except rcl_error() as error:
            self._wait_for_room(publisher, message, error)

    def _wait_for_room(self, publisher: Any, message: Any, error: Exception) -> None:
        topic = publisher.topic_name
        if topic not in self._stalled_topics:
            self._stalled_topics.add(topic)
            self.get_logger().warning(
                f"{topic}: a reader is too slow to keep up, its queue is full; the run now goes at its pace"
            )
        deadline = time.monotonic() + READER_STALL_S
        while not self.stop_requested():
            self._say_stalled(topic)
            if time.monotonic() > deadline:
                raise NodeFailure(
                    f"{topic}: a reader acknowledged nothing for {READER_STALL_S:g} s with the writer's "
                    f"queue full (stuck, or far too slow): the run cannot go on without dropping samples "
                    f"({rcl_message(error)})"
                )
            try:
                publisher.publish(message)  # blocks up to 100 ms for room, then raises again
                return
            except rcl_error() as again:
                error = again

    def _say_stalled(self, topic: str) -> None:
        """Say on TOPIC_WRITER_STALLS that ``topic`` waits for a reader: the plant's step timeout waits."""
        from diagnostic_msgs.msg import DiagnosticStatus, KeyValue  # only a waiting node needs them

        if self._stall_publisher is None:
            self._stall_publisher = self.create_publisher(DiagnosticStatus, TOPIC_WRITER_STALLS, STALL_QOS)
        self._stall_publisher.publish(
            DiagnosticStatus(
                level=DiagnosticStatus.WARN,
                name=self.get_fully_qualified_name(),
                message=f"waiting for a slow reader of {topic}",
                values=[KeyValue(key="topic", value=topic)],
            )
        )

    def follow_time(self, stamp_ns: int) -> None:
        """Advance this node's sim-time clock to the stamp of the sample being handled."""
        if self._sim_clock is not None:
            set_stamp(self._sim_clock, stamp_ns)

    def open_when_matched(self, publishers: list[Any], expected: int, start: Callable[[], None]) -> None:
        """Call ``start`` (it creates the input subscriptions) once each publisher has ``expected`` readers.

        Creating inputs only after the outputs are matched makes readiness transitive: when the plant
        sees its readers, every node downstream of it can already deliver what it will publish.
        """
        self._open_when(lambda: all(p.get_subscription_count() >= expected for p in publishers), start)

    def open_when_acked(self, publisher: Any, start: Callable[[], None]) -> None:
        """Call ``start`` once every reader of ``publisher`` has acknowledged what it published so far.

        A reader whose participant has not yet matched the writer drops what it is sent (the writer's next
        heartbeat, 50 ms later, repairs it): a source's first samples are only sure to be there once acked.
        """
        self._open_when(lambda: publisher.wait_for_all_acked(Duration(nanoseconds=0)), start)

    def _open_when(self, ready: Callable[[], bool], start: Callable[[], None]) -> None:
        self._gates.append((ready, start))
        self._next_match_poll = time.monotonic_ns()

    def cancel_gates(self) -> None:
        """Forget every pending gate (its publishers are about to be destroyed)."""
        self._gates = []
        self._next_match_poll = None

    def _poll_gates(self) -> None:
        gates, self._gates = self._gates, []
        for ready, start in gates:
            if ready():
                start()  # which may open a gate of its own
            else:
                self._gates.append((ready, start))
        self._next_match_poll = time.monotonic_ns() + MATCH_POLL_NS if self._gates else None

    def deadline_ns(self) -> int | None:
        """Next time this node needs ``on_deadline`` (monotonic ns), None when only messages matter."""
        return self._next_match_poll

    def on_deadline(self, now_ns: int) -> None:
        """Time-driven work; the base class polls the output gates."""
        if self._next_match_poll is not None and now_ns >= self._next_match_poll:
            self._poll_gates()

    def fail(self, reason: str, exit_code: int = NodeFailure.exit_code) -> None:
        """End the node with an error that names what went wrong."""
        self.get_logger().error(reason)
        self.failure = reason
        self.exit_code = exit_code
        self.finished = True

    def complete_pending(self) -> None:
        """On a stop request: publish what is already computed but not yet sent (no-op by default)."""

    def end_run(self) -> None:
        """The run is over: write what the node leaves behind (the plant's report); no-op by default."""

    def wait_for_acks(self, timeout_s: float = ACK_TIMEOUT_S) -> None:
        """Before exiting: let every reader acknowledge what this node published, ``timeout_s`` in all."""
        deadline = time.monotonic_ns() + int(timeout_s * NS_PER_S)
        for publisher in self.publishers:
            publisher.wait_for_all_acked(Duration(nanoseconds=max(0, deadline - time.monotonic_ns())))

    def wait_for_readers(self, limit_s: float = READER_STALL_S) -> None:
        """The run is complete: wait until every reader has acknowledged what this node published.

        A reader slower than the run (a plot, ``ros2 topic echo``) is still taking the tail when the run
        ends; it is named after ACK_TIMEOUT_S. The wait ends after ``limit_s`` or on a stop request.
        """
        start = time.monotonic()
        behind, told = list(self.publishers), False
        while behind and not self.stop_requested() and (left := start + limit_s - time.monotonic()) > 0:
            wait = Duration(nanoseconds=int(min(left, ACK_POLL_S) * NS_PER_S))
            behind = [publisher for publisher in behind if not publisher.wait_for_all_acked(wait)]
            if behind and not told and time.monotonic() - start >= ACK_TIMEOUT_S:
                told = True
                self.get_logger().info(
                    f"the run is complete; waiting up to {limit_s:g} s for a slow reader of "
                    f"{_topics(behind)} to take its last samples (Ctrl-C ends the wait)"
                )
        if behind:
            why = "the wait was stopped" if self.stop_requested() else f"after {limit_s:g} s"
            self.get_logger().warning(
                f"{_topics(behind)}: a reader had not taken the run's last samples ({why}); it misses them"
            )


def _topics(publishers: Sequence[Any]) -> str:
    return ", ".join(sorted({publisher.topic_name for publisher in publishers}))


class ClockDrivenSource(BenchNode):
    """A node that answers clock ticks on the sample grid with stamped values (wave, reference).

    With ``lookahead`` = 0 it publishes sample k when tick t_k arrives. With ``lookahead`` = L > 0 (a
    lockstep run; ``surge-sil run`` sets it) it keeps L samples ahead of the latest tick, up to the run's
    last sample, and handles ticks in batches of SOURCE_BATCH_S: its consumer finds d_k or r_k already
    buffered by stamp, so the source is off the loop's critical path. The ticks come from ``tick_topic``:
    /clock by default, in ``surge-sil run``'s lockstep the plant's sparse TOPIC_LOCKSTEP_TICKS (one tick
    every ``tick_period`` samples), so the source publishes in bursts and neither it nor the plant pays a
    delivery per step. The values and stamps are the same either way.
    Subclasses call ``start_source`` at the end of ``__init__`` and implement ``value_at(k)``; ticks off
    the grid or already answered (e.g. from a bag player) are ignored.
    """

    def start_source(
        self, config: SilConfig, duration: float, message_type: type, topic: str, expected_readers: int
    ) -> None:
        """Declare the source's parameters; create the output and, once it is matched, listen to the ticks."""
        self.lookahead = declare(
            self,
            "lookahead",
            0,
            "samples published ahead of the latest tick (lockstep only; 0 = answer each tick)",
            read_only=True,
            integer=(0, 100_000),
        )
        self.tick_topic = declare(
            self,
            "tick_topic",
            TOPIC_CLOCK,
            f"the clock ticks it answers: {TOPIC_CLOCK}, or with lookahead the plant's sparse "
            f"{TOPIC_LOCKSTEP_TICKS} (surge-sil run's lockstep)",
            read_only=True,
        )
        run_s = declare(
            self,
            "duration",
            0.0,
            "simulated time [s] of the run, where lookahead stops; 0 = the scenario's",
            read_only=True,
            floating=DURATION_RANGE_S,
        )
        self.declare_exit_after_sample()
        self.start_when_acked = declare(
            self,
            "start_when_acked",
            False,
            "with lookahead: open the tick reader (t = 0 waits for it) only once every reader has "
            "acknowledged the first samples; for a reader that takes the latest value, not its stamp's",
            read_only=True,
        )
        if self.tick_topic == TOPIC_LOCKSTEP_TICKS and not self.lookahead:
            raise StartupParameterError(
                f"tick_topic {TOPIC_LOCKSTEP_TICKS} has a tick every tick_period samples only; "
                f"it needs lookahead >= tick_period (or tick_topic {TOPIC_CLOCK})"
            )
        self.grid = SampleGrid(config)
        self.last_of_run = round((run_s or duration) / self.grid.dt)
        self.codec = StampedCodec()
        self.last_sample = -1  # newest sample published
        self.last_tick = -1  # newest tick seen
        if self.lookahead:
            self.spin_batch_s = SOURCE_BATCH_S
        self.publisher = self.create_publisher(message_type, topic, BENCH_QOS)
        self.open_when_matched([self.publisher], expected_readers, self._listen)

    def value_at(self, k: int) -> float:
        """The value published for sample k."""
        raise NotImplementedError

    def _listen(self) -> None:
        if not self.lookahead:
            self._subscribe_ticks()
            return
        self._publish_through(min(self.lookahead, self.last_of_run))
        if self.start_when_acked:  # t = 0 waits for the tick reader: by then every reader has sample 0
            self.open_when_acked(self.publisher, self._subscribe_ticks)
        else:
            self._subscribe_ticks()

    def _subscribe_ticks(self) -> None:
        self.create_subscription(Clock, self.tick_topic, self._on_tick, BENCH_QOS, raw=True)

    def _publish(self, k: int) -> None:
        self.send(self.publisher, self.codec.encode(self.grid.stamp(k), self.value_at(k)))
        self.last_sample = k

    def _publish_through(self, k: int) -> None:
        for j in range(self.last_sample + 1, k + 1):
            self._publish(j)

    def _on_tick(self, payload: bytes) -> None:
        stamp = decode_clock(payload)
        k = self.grid.index(stamp)
        if k is None or k <= self.last_tick:
            return
        self.last_tick = k
        self.follow_time(stamp)
        if self.lookahead:
            self._publish_through(min(k + self.lookahead, self.last_of_run))
        else:
            self._publish(k)  # the tick's own sample only, as a bag player's sparse /clock expects
        self.sent_sample(self.last_sample)  # on a tick: the run has started (a short one is all out at once)


def run_node(factory: Callable[[], BenchNode], args: Sequence[str] | None = None) -> int:
    """Entry point body of a bench node: build it, spin until finished or signalled, shut down cleanly.

    Returns the exit code when the node cannot start; after a run the process ends in ``exit_process``.
    """
    try:
        stops = init_ros(args)
        use_sampled_cache(SampledCache.from_environment())  # a node's systems without importing scipy
        with stops.interrupting():
            node = factory()
        try:
            if not node.command_line_checked:
                refuse_unknown_command_line_parameters(node, sys.argv if args is None else args)
        except StartupParameterError:
            node.destroy_node()
            raise
    except KeyboardInterrupt:  # a signal while it was being built: nothing ran, nothing to finalise
        rclpy.try_shutdown()
        return 0
    except (SurgeSilError, ParameterException) as error:  # rclpy's: a start-up value outside its descriptor
        program = sys.argv[0].rsplit("/", 1)[-1] if sys.argv else "node"
        print(f"{program}: error: {error}", file=sys.stderr)
        rclpy.try_shutdown()
        return error.exit_code if isinstance(error, SurgeSilError) else ExitCode.USAGE
    node.stop_requested = lambda: stops.count > 0
    spinner = Spinner([node], stops, batch_s=node.spin_batch_s)
    try:
        stalled = False
        try:
            spinner.spin_until(lambda: node.finished)
        except NodeFailure as failure:  # a reader stuck for READER_STALL_S: its reason, no traceback
            node.fail(str(failure))
            stalled = True
        arm_stop_watchdog()
        if not node.finished:  # stopped by a signal: handle what already arrived, then send what is computed
            spinner.drain()
        if not stalled:  # sending more would only wait for the stuck reader again
            node.complete_pending()
        node.end_run()  # e.g. the plant's report: the run is over, whatever the readers still acknowledge
        if node.finished and node.exit_code == 0:  # a slow reader still gets the tail (not on a stop)
            arm_stop_watchdog(READER_STALL_S + STOP_WATCHDOG_S)
            node.wait_for_readers()
            arm_stop_watchdog()
        else:
            node.wait_for_acks(STOP_ACK_TIMEOUT_S if stalled or not node.finished else ACK_TIMEOUT_S)
    finally:
        spinner.shutdown()
        tear_down(node)
    exit_process(node.exit_code)
