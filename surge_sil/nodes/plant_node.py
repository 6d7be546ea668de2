"""plant_node: the plant G(s) = T(s)/(m s) stepped with the exact ZOH; owns simulated time on /clock.

Lockstep (default): publishes /clock and y_k on /surge/true_speed stamped t_k = k·dt, then waits for the
command u_k and the disturbance d_k stamped t_k (buffered by stamp, never by arrival order) before it
steps to t_{k+1}; after ``step_timeout`` s of waiting it names the missing topic(s) and exits non-zero,
unless a node says on TOPIC_WRITER_STALLS that its publish waits for a slow reader (each word restarts
the timeout; that node gives up by itself after READER_STALL_S).
A command stamped anything but the t_k it waits for ends the run at once with a line naming the
contract (LOCKSTEP_COMMAND_RULE). The last sample N-1 still gets its command; the plant does not step
after it. Before k = 0 it waits until its readers and writers are matched (``expected_subscribers``,
``expected_clock_subscribers``, ``expected_tick_subscribers``). With ``tick_period`` P it also publishes
t_k on the sparse TOPIC_LOCKSTEP_TICKS every P samples, for sources that keep a lookahead by it.

Real time: a wall-clock schedule at rate_hz steps the plant with the latest command received, whatever
its stamp (arrival order, as hardware does), and the newest disturbance stamped at or before the current
sample (held); it measures the step-period jitter and, for commands stamped with a sample of the run,
the sensor-to-command latency (time from publishing y_k to receiving u_k), logged and written to
``report_file`` at shutdown. The run ends on schedule: at the command that answers the last sample, or
FINAL_COMMAND_WAIT_S after it was published. Sample k is due at t0 + k·dt (absolute deadlines, no drift);
as its own process the real-time plant takes SCHED_FIFO where permitted (``realtime_scheduling``).

``report_file`` (both modes) says "running" from k = 0 (``surge-sil run`` places the loop's nodes on
CPUs then) and holds the run's summary once the plant is done.
"""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Sequence
from dataclasses import replace
from typing import Any, Protocol

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import TwistStamped, WrenchStamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.parameter import Parameter
from rclpy.qos import ReliabilityPolicy
from rosgraph_msgs.msg import Clock

from surge_sil.core.plant import Plant
from surge_sil.interface import (
    NS_PER_S,
    TOPIC_CLOCK,
    TOPIC_DISTURBANCE,
    TOPIC_LOCKSTEP_TICKS,
    TOPIC_MEASURED_SPEED,
    TOPIC_THRUST_CMD,
    TOPIC_TRUE_SPEED,
    TOPIC_WRITER_STALLS,
    StampedCodec,
    encode_clock,
)
from surge_sil.interface.ranges import (
    DURATION_RANGE_S,
    READER_STALL_S,
    REAL_TIME_FACTOR_RANGE,
    TIMEOUT_RANGE_S,
)
from surge_sil.interface.report import LATENCY_UNMEASURED, PlantReport
from surge_sil.nodes._rclpy_compat import raw_take
from surge_sil.nodes.base import BenchNode, SampleGrid, StampJoin, run_node
from surge_sil.nodes.parameters import accept, check_finite, declare, declare_config, guarded_check, refuse
from surge_sil.nodes.scheduling import (
    FIFO_PRIORITY,
    SCHEDULING_CHOICES,
    policy_name,
    take_realtime_scheduling,
)
from surge_sil.nodes.wire import BENCH_QOS, REALTIME_QOS, STALL_QOS

MODES = ("lockstep", "realtime")
CONNECT_POLL_NS = 2_000_000
#: What an external controller must do in lockstep (README "Your own controller" states the same).
LOCKSTEP_COMMAND_RULE = (
    f"in lockstep each command must carry the header.stamp of the {TOPIC_MEASURED_SPEED} it answers "
    '(see README "Your own controller"); in real time any stamp is accepted'
)
#: Real time: wall seconds the last sample waits for its command (capped by step_timeout) before the run ends.
FINAL_COMMAND_WAIT_S = 0.5


def percentiles_us(values_ns: Sequence[float] | np.ndarray) -> dict[str, float]:
    """p50/p99/max of a sample of durations, in microseconds (NaN when empty)."""
    data = np.asarray(values_ns, dtype=float) / 1e3
    if data.size == 0:
        return {"p50": float("nan"), "p99": float("nan"), "max": float("nan")}
    return {
        "p50": float(np.percentile(data, 50)),
        "p99": float(np.percentile(data, 99)),
        "max": float(data.max()),
    }


class PlantNode(BenchNode):
    """Steps the core Plant on the sample grid in lockstep with the other nodes, or against the wall clock."""

    def __init__(self, **node_kwargs: Any) -> None:
        super().__init__("plant_node", **node_kwargs)
        self.config = declare_config(self)
        scenario_name = declare(
            self, "scenario", "noise_wave", "scenario whose duration the run has", read_only=True
        )
        scenario = self.config.scenario(scenario_name)
        self.mode = declare(
            self,
            "mode",
            "lockstep",
            "lockstep (deterministic, as fast as possible) or realtime",
            read_only=True,
            choices=MODES,
        )
        duration = declare(
            self,
            "duration",
            0.0,
            "simulated time [s]; 0 = the scenario's",
            read_only=True,
            floating=DURATION_RANGE_S,
        )
        self.step_timeout = declare(
            self,
            "step_timeout",
            5.0,
            "wall seconds to wait for u_k and d_k before giving up; restarted by each word on "
            f"{TOPIC_WRITER_STALLS} (a node whose publish waits for a slow reader)",
            floating=TIMEOUT_RANGE_S,
        )
        self.connect_timeout = declare(
            self,
            "connect_timeout",
            30.0,
            "wall seconds to wait for the graph to connect before k = 0",
            floating=TIMEOUT_RANGE_S,
        )
        self.real_time_factor = declare(
            self,
            "real_time_factor",
            0.0,
            "lockstep pacing: simulated s per wall s; 0 = as fast as possible",
            floating=REAL_TIME_FACTOR_RANGE,
        )
        self.expected_subscribers = declare(
            self,
            "expected_subscribers",
            1,
            f"matched readers {TOPIC_TRUE_SPEED} needs before k = 0 (sensor, recorder)",
            read_only=True,
            integer=(0, 1000),
        )
        self.expected_clock_subscribers = declare(
            self,
            "expected_clock_subscribers",
            2,
            f"reliable {TOPIC_CLOCK} readers needed before k = 0 "
            "(wave, reference, recorder; sim-time clocks aside)",
            read_only=True,
            integer=(0, 1000),
        )
        self.tick_period = declare(
            self,
            "tick_period",
            0,
            f"lockstep: publish t_k on {TOPIC_LOCKSTEP_TICKS} every this many samples, the ticks sources "
            "with lookahead keep ahead of (tick_topic); 0 = no such topic",
            read_only=True,
            integer=(0, 100_000),
        )
        self.expected_tick_subscribers = declare(
            self,
            "expected_tick_subscribers",
            0,
            f"matched {TOPIC_LOCKSTEP_TICKS} readers needed before k = 0 (the sources that read it)",
            read_only=True,
            integer=(0, 1000),
        )
        self.realtime_scheduling = declare(
            self,
            "realtime_scheduling",
            "auto",
            f"real time only, in plant_node's own process: auto = SCHED_FIFO priority {FIFO_PRIORITY} for "
            "its threads and locked memory where the OS permits (root or CAP_SYS_NICE), else the OS's "
            "scheduling, said in one log line; os = always the OS's",
            read_only=True,
            choices=SCHEDULING_CHOICES,
        )
        self.scheduling: str | None = None  # what real time runs with, once the process has taken it
        self.report_file = declare(
            self,
            "report_file",
            "",
            "write the run summary (JSON) here: status running at t = 0, the summary at shutdown",
            read_only=True,
        )
        self.grid = SampleGrid(self.config)
        self.samples = round((duration or scenario.duration) / self.grid.dt) + 1
        self.plant = Plant(self.config.plant)
        self.codec = StampedCodec()
        output_qos = BENCH_QOS if self.mode == "lockstep" else REALTIME_QOS  # real time waits for no reader
        self.clock_publisher = self.create_publisher(Clock, TOPIC_CLOCK, output_qos)
        self.tick_publisher = (
            self.create_publisher(Clock, TOPIC_LOCKSTEP_TICKS, BENCH_QOS)
            if self.mode == "lockstep" and self.tick_period > 0
            else None
        )
        self.speed_publisher = self.create_publisher(TwistStamped, TOPIC_TRUE_SPEED, output_qos)
        self.command_subscription = self.create_subscription(
            WrenchStamped, TOPIC_THRUST_CMD, self._on_command, BENCH_QOS, raw=True
        )
        self.disturbance_subscription = self.create_subscription(
            WrenchStamped, TOPIC_DISTURBANCE, self._on_disturbance, BENCH_QOS, raw=True
        )
        self.stall_subscription = None
        if self.mode == "lockstep":  # heard on the slow path and looked at when the step times out
            self.stall_subscription = self.create_subscription(
                DiagnosticStatus, TOPIC_WRITER_STALLS, self._on_writer_stall, STALL_QOS
            )
            self.slow_subscriptions = (self.stall_subscription,)
        self._stalls_logged: set[tuple[str, str]] = set()
        self.add_on_set_parameters_callback(self._on_set_parameters)

        self.k = -1  # last sample published; -1 while connecting
        self.stepper: Stepper = (LockstepStepper if self.mode == "lockstep" else RealTimeStepper)(self)
        self.connect_deadline = time.monotonic_ns() + int(self.connect_timeout * NS_PER_S)
        self.next_event: int | None = time.monotonic_ns()  # connect poll, paced publish or real-time tick
        self.start_ns = 0
        self.end_ns = 0
        self.waiting_since = 0
        # Per-sample wall times and latencies, allocated and touched up front (np.full, not lazily
        # zeroed pages): 16 bytes a sample for the whole run, so resident memory stays flat while it runs.
        self.publish_ns = np.full(self.samples, 0, dtype=np.int64)  # wall time each y_k left
        self.command_latency_ns = np.full(self.samples, -1, dtype=np.int64)  # -1: no command seen yet
        self.stale_messages = 0
        self.get_logger().info(
            f"{self.mode}: scenario {scenario_name}, {self.samples} samples at "
            f"{self.config.plant.rate_hz:g} Hz"
        )

    # --- parameters ------------------------------------------------------------------------------
    @guarded_check
    def _on_set_parameters(self, parameters: list[Parameter]) -> SetParametersResult:
        for parameter in parameters:
            if parameter.name == "step_timeout":
                reason = check_finite(parameter, minimum=TIMEOUT_RANGE_S[0])
            elif parameter.name == "real_time_factor":
                reason = check_finite(parameter, minimum=REAL_TIME_FACTOR_RANGE[0])
            else:
                continue
            if reason:
                return refuse(reason)
        for parameter in parameters:
            if parameter.name in ("step_timeout", "real_time_factor"):
                setattr(self, parameter.name, float(parameter.value))
        return accept()

    # --- inputs ----------------------------------------------------------------------------------
    def _sample_of(self, payload: bytes, topic: str) -> tuple[int, float] | None:
        stamp, value = self.codec.decode(payload)
        k = self.grid.index(stamp)
        if k is None or not self.stepper.accepts(k):
            self.stale_messages += 1
            self.get_logger().warning(
                f"ignoring {topic} stamped {stamp} ns (off the grid or already used)",
                throttle_duration_sec=1.0,
            )
            return None
        return k, value

    def _on_command(self, payload: bytes) -> None:
        if not self.finished:
            self.stepper.on_command(*self.codec.decode(payload))

    def _on_disturbance(self, payload: bytes) -> None:
        sample = self._sample_of(payload, TOPIC_DISTURBANCE)
        if sample is not None:
            self.stepper.on_disturbance(*sample)  # by stamp: a source with lookahead publishes ahead

    def _on_writer_stall(self, status: DiagnosticStatus) -> None:
        """A node waits for room to publish what this step waits for: restart the step timeout."""
        if self.k < 0 or self.finished:
            return
        self.waiting_since = time.monotonic_ns()
        topic = next((value.value for value in status.values if value.key == "topic"), "its output")
        if (status.name, topic) not in self._stalls_logged:
            self._stalls_logged.add((status.name, topic))
            self.get_logger().warning(
                f"{status.name} waits for a slow reader of {topic}: the step timeout waits with it "
                f"(that node gives up after {READER_STALL_S:g} s without room)"
            )

    # --- publishing ------------------------------------------------------------------------------
    def publish_sample(self, k: int) -> None:
        """Publish y_k, then /clock, both stamped t_k; the step timeout counts from now."""
        stamp = self.grid.stamp(k)
        self.follow_time(stamp)
        # y_k first: the sensor -> controller chain is the critical path; /clock feeds the parallel ones.
        self.send(self.speed_publisher, self.codec.encode(stamp, self.plant.output()))
        clock = encode_clock(stamp)
        self.send(self.clock_publisher, clock)
        if self.tick_publisher is not None and k % self.tick_period == 0:
            self.send(self.tick_publisher, clock)
        self.k = k
        now = time.monotonic_ns()
        self.publish_ns[k] = now
        self.waiting_since = now

    def complete_pending(self) -> None:
        """On a stop: publish what the stepper already computed (see LockstepStepper.complete_pending)."""
        if self.k >= 0 and not self.finished:
            self.stepper.complete_pending()

    # --- time-driven work ------------------------------------------------------------------------
    def deadline_ns(self) -> int | None:
        """Connection polling, pacing, the real-time schedule, or the step timeout."""
        gate = super().deadline_ns()
        if self.finished:
            return gate
        own = self.next_event
        if own is None and self.k >= 0:
            own = self.waiting_since + int(self.step_timeout * NS_PER_S)
        return own if gate is None else min(gate, own if own is not None else gate)

    def on_deadline(self, now_ns: int) -> None:
        """Act on whichever deadline is due."""
        super().on_deadline(now_ns)
        if self.finished:
            return
        if self.k < 0:
            if now_ns >= (self.next_event or 0):
                self._try_start(now_ns)
            return
        if self.next_event is not None and now_ns >= self.next_event:
            self.stepper.on_event(now_ns)
            return
        if self.next_event is None and now_ns - self.waiting_since >= int(self.step_timeout * NS_PER_S):
            self._time_out()

    def connection_gaps(self) -> list[str]:
        """What is not connected yet (empty once k = 0 may be published)."""
        gaps = []
        readers = self.speed_publisher.get_subscription_count()
        if readers < self.expected_subscribers:
            gaps.append(
                f"{self.speed_publisher.topic_name}: {readers} of {self.expected_subscribers} readers"
            )
        clock_topic = self.clock_publisher.topic_name
        endpoints = self.get_subscriptions_info_by_topic(clock_topic)
        reliable = sum(1 for e in endpoints if e.qos_profile.reliability == ReliabilityPolicy.RELIABLE)
        matched = self.clock_publisher.get_subscription_count()
        if reliable < self.expected_clock_subscribers or matched < len(endpoints):
            gaps.append(
                f"{clock_topic}: {reliable} of {self.expected_clock_subscribers} reliable readers "
                f"({matched} of {len(endpoints)} matched)"
            )
        if self.tick_publisher is not None:
            ticks = self.tick_publisher.get_subscription_count()
            if ticks < self.expected_tick_subscribers:
                gaps.append(f"{TOPIC_LOCKSTEP_TICKS}: {ticks} of {self.expected_tick_subscribers} readers")
        for subscription in (self.command_subscription, self.disturbance_subscription):
            if subscription.get_publisher_count() < 1:
                gaps.append(f"{subscription.topic_name}: no publisher")
        return gaps

    def _try_start(self, now_ns: int) -> None:
        gaps = self.connection_gaps()
        if not gaps:
            self.start_ns = time.monotonic_ns()
            self.get_logger().info("graph connected; starting at t = 0")
            self._write_report(PlantReport.running(self.mode, self.samples, self.start_ns / NS_PER_S))
            self.stepper.start(self.start_ns)
        elif now_ns >= self.connect_deadline:
            self.fail(f"graph not connected after {self.connect_timeout:g} s: {'; '.join(gaps)}")
        else:
            self.next_event = now_ns + CONNECT_POLL_NS

    def _stall_word_waiting(self) -> bool:
        """Whether a stall word is queued (the slow path takes them each second); each restarts the wait."""
        if self.stall_subscription is None:
            return False
        take, heard = raw_take(self.stall_subscription), False
        while (word := take()) is not None:
            self._on_writer_stall(word[0])
            heard = True
        return heard

    def _time_out(self) -> None:
        if self._stall_word_waiting():
            return
        k = self.k
        topics = {
            TOPIC_THRUST_CMD: self.command_subscription.topic_name,  # as remapped
            TOPIC_DISTURBANCE: self.disturbance_subscription.topic_name,
        }
        missing = [topics[name] for name in self.stepper.missing()]
        self.fail(
            f"step timeout: waited {self.step_timeout:g} s for {' and '.join(missing)} stamped "
            f"t = {self.grid.time(k):.3f} s (sample {k} of {self.samples}); is its node running, or "
            f"waiting for a stuck reader of what it publishes without saying so on {TOPIC_WRITER_STALLS}?"
        )

    # --- end -------------------------------------------------------------------------------------
    def finish(self) -> None:
        """The last sample has its command: the run is complete."""
        self.end_ns = time.monotonic_ns()
        self.finished = True
        self.get_logger().info(
            f"run complete: {self.samples} samples in {(self.end_ns - self.start_ns) / 1e9:.3f} s"
        )

    def report(self) -> PlantReport:
        """Run summary: status, samples, wall time, and in real time the jitter and latency statistics."""
        steps_done = self.k + 1
        wall = (self.end_ns or time.monotonic_ns()) - self.start_ns if self.start_ns else 0
        summary = PlantReport(
            status="ok" if self.exit_code == 0 and self.finished else "failed",
            reason=self.failure or ("" if self.finished else "stopped before the end of the run"),
            mode=self.mode,
            samples=self.samples,
            published=steps_done,
            wall_s=wall / 1e9,
            steps_per_s=steps_done / (wall / 1e9) if wall else 0.0,
            stale_messages=self.stale_messages,
            cpus=sorted(os.sched_getaffinity(0)),  # where this node's main thread may run, and with what
            scheduling=policy_name() if self.mode == "lockstep" else None,
            t0_monotonic_s=self.start_ns / NS_PER_S if self.start_ns else None,
        )
        return self.stepper.add_statistics(summary, steps_done)

    def end_run(self) -> None:
        """Log the summary and write it to ``report_file``."""
        summary = self.report()
        if summary.jitter_us is not None:
            jitter, latency = summary.jitter_us, summary.latency_us
            self.get_logger().info(
                f"step-period jitter p50 {jitter['p50']:.1f} us, p99 {jitter['p99']:.1f} us; "
                + (
                    f"sensor-to-command latency p50 {latency['p50']:.1f} us, p99 {latency['p99']:.1f} us; "
                    if latency is not None
                    else f"sensor-to-command latency not measured ({LATENCY_UNMEASURED}); "
                )
                + f"{summary.late_steps} steps held an older command"
                + (
                    f"; {summary.off_grid_commands} commands stamped off the sample grid (applied by arrival)"
                    if summary.off_grid_commands
                    else ""
                )
            )
        self._write_report(summary)

    def _write_report(self, summary: PlantReport) -> None:
        if self.report_file:
            summary.write(self.report_file)


class Stepper(Protocol):
    """How the plant advances: lockstep (on its inputs) or real time (on the wall clock)."""

    def accepts(self, k: int) -> bool:
        """Whether an input stamped sample k is still of use."""
        ...

    def on_command(self, stamp_ns: int, value: float) -> None:
        """A command stamped ``stamp_ns`` arrived."""
        ...

    def on_disturbance(self, k: int, value: float) -> None:
        """d_k arrived."""
        ...

    def start(self, now_ns: int) -> None:
        """The graph is connected: publish sample 0 and go."""
        ...

    def on_event(self, now_ns: int) -> None:
        """The plant's ``next_event`` is due."""
        ...

    def missing(self) -> list[str]:
        """Input topics the current sample still waits for (for the step-timeout message)."""
        ...

    def complete_pending(self) -> None:
        """On a stop: publish what is already computed."""
        ...

    def add_statistics(self, summary: PlantReport, steps_done: int) -> PlantReport:
        """The summary with this mode's statistics added."""
        ...


class LockstepStepper:
    """Steps when u_k and d_k stamped t_k are both in (StampJoin), optionally paced by real_time_factor."""

    def __init__(self, node: PlantNode) -> None:
        self.node = node
        self.join = StampJoin([TOPIC_THRUST_CMD, TOPIC_DISTURBANCE])  # ``next``: the sample being waited for
        self.k_pending = 0  # sample a paced run publishes at next_event

    def accepts(self, k: int) -> bool:
        """Inputs of samples already stepped are stale."""
        return k >= self.join.next

    def on_command(self, stamp_ns: int, value: float) -> None:
        """Take u_k stamped t_k of the sample waited for and step; any other stamp fails the run at once."""
        node = self.node
        if node.k < 0:  # before t = 0 a command answers no measurement
            node.stale_messages += 1
            return
        k = self.join.next
        if node.grid.index(stamp_ns) != k:
            node.fail(
                f"{node.command_subscription.topic_name} stamped {stamp_ns / NS_PER_S:.3f} s while waiting "
                f"for sample {k} (t = {node.grid.time(k):.3f} s): {LOCKSTEP_COMMAND_RULE}"
            )
            return
        self.join.put(TOPIC_THRUST_CMD, k, value)
        self._advance()

    def on_disturbance(self, k: int, value: float) -> None:
        """Buffer d_k by stamp and step as far as the inputs go."""
        self.join.put(TOPIC_DISTURBANCE, k, value)
        self._advance()

    def start(self, now_ns: int) -> None:
        """Publish sample 0 and step through whatever is already in."""
        self.node.next_event = None
        self._publish(0)
        self._advance()

    def on_event(self, now_ns: int) -> None:
        """A paced sample is due: publish it and go on."""
        self.node.next_event = None
        self._publish(self.k_pending)
        self._advance()

    def missing(self) -> list[str]:
        """Inputs without sample ``next``."""
        return self.join.missing()

    def complete_pending(self) -> None:
        """A stop during a paced wait: the plant already stepped with u_k, so publish y_{k+1}.

        The record then always ends with the speed that follows the last command applied.
        """
        if self.node.next_event is not None:
            self.node.next_event = None
            self._publish(self.k_pending)

    def add_statistics(self, summary: PlantReport, steps_done: int) -> PlantReport:
        """Lockstep adds none."""
        return summary

    def _publish(self, k: int) -> None:
        self.node.publish_sample(k)
        self.join.next = k

    def _paced_due(self, k: int) -> int:
        """Wall time sample k is due under real_time_factor pacing (0 = now)."""
        node = self.node
        if node.real_time_factor <= 0:
            return 0
        return node.start_ns + int(node.grid.time(k) / node.real_time_factor * NS_PER_S)

    def _advance(self) -> None:
        """Step while the command and disturbance of the current sample are both in."""
        node = self.node
        while node.k >= 0 and not node.finished and node.next_event is None and self.join.ready():
            k, (command, disturbance) = self.join.take()
            if k == node.samples - 1:
                node.finish()
                return
            node.plant.step(command, disturbance)
            due = self._paced_due(k + 1)
            if due and time.monotonic_ns() < due:
                node.next_event = due  # publish k+1 from on_event
                self.k_pending = k + 1
                return
            self._publish(k + 1)


class RealTimeStepper:
    """A wall-clock schedule at rate_hz: steps with the last command and the newest due disturbance (held)."""

    def __init__(self, node: PlantNode) -> None:
        self.node = node
        self.last_command = 0.0  # the latest command received: what real time holds
        self.answered = -1  # newest sample a command answered (its stamp, else the sample out at arrival)
        self.last_disturbance = (-1, 0.0)
        self.disturbances: dict[int, float] = {}
        self.late_steps = 0
        self.off_grid_commands = 0

    def accepts(self, k: int) -> bool:
        """Every on-grid input counts in real time (a late one is still the newest, or ignored by age)."""
        return True

    def on_command(self, stamp_ns: int, value: float) -> None:
        """Hold the latest command whatever its stamp (arrival order); the last sample's answer ends the run.

        A sample's stamp gives the latency; a stamp that is no sample of the run (wall clock, nothing
        useful) answers the measurement that was out when it arrived.
        """
        node = self.node
        self.last_command = value
        k = node.grid.index(stamp_ns)
        if k is not None and k < node.samples:
            if node.publish_ns[k] and node.command_latency_ns[k] < 0:
                node.command_latency_ns[k] = time.monotonic_ns() - int(node.publish_ns[k])
        else:
            self.off_grid_commands += 1
            k = node.k
        self.answered = max(self.answered, k)
        if node.k >= node.samples - 1 and self.answered >= node.samples - 1:
            node.finish()

    def on_disturbance(self, k: int, value: float) -> None:
        """Buffer d_k until its sample comes."""
        self.disturbances[k] = value

    def start(self, now_ns: int) -> None:
        """Tick now, then every dt."""
        self.node.next_event = now_ns
        self.on_event(now_ns)

    def missing(self) -> list[str]:
        """The command, when none came for the current sample."""
        return [TOPIC_THRUST_CMD] if self.answered < self.node.k else []

    def complete_pending(self) -> None:
        """Nothing is computed ahead in real time."""

    def on_event(self, now_ns: int) -> None:
        """One wall-clock period: step with the held command and disturbance, publish the next sample."""
        node = self.node
        if node.k >= node.samples - 1:
            wait_s = min(node.step_timeout, FINAL_COMMAND_WAIT_S)
            if now_ns - int(node.publish_ns[node.k]) >= int(wait_s * NS_PER_S):
                node.get_logger().warning("no command for the final sample; ending without it")
                node.finish()
            else:
                node.next_event = now_ns + CONNECT_POLL_NS
            return
        if node.k >= 0:
            if self.answered < node.k:
                self.late_steps += 1
            self._hold_due_disturbance(node.k)
            node.plant.step(self.last_command, self.last_disturbance[1])
        node.publish_sample(node.k + 1)
        node.next_event = node.start_ns + (node.k + 1) * node.grid.dt_ns

    def _hold_due_disturbance(self, k: int) -> None:
        """Hold the newest disturbance stamped at or before t_k (later ones wait for their own sample)."""
        due = [j for j in self.disturbances if j <= k]
        if due:
            newest = max(due)
            self.last_disturbance = (newest, self.disturbances[newest])
            for j in due:
                del self.disturbances[j]

    def add_statistics(self, summary: PlantReport, steps_done: int) -> PlantReport:
        """Step-period jitter, sensor-to-command latency, late steps, commands stamped off the grid."""
        node = self.node
        if steps_done <= 1:
            return summary
        periods = np.diff(node.publish_ns[:steps_done]).astype(float)
        latencies = node.command_latency_ns[node.command_latency_ns >= 0]
        return replace(
            summary,
            period_us=percentiles_us(periods),
            jitter_us=percentiles_us(np.abs(periods - node.grid.dt_ns)),
            latency_us=percentiles_us(latencies) if latencies.size else None,
            late_steps=self.late_steps,
            off_grid_commands=self.off_grid_commands,
            scheduling=node.scheduling,
        )


def standalone_plant() -> PlantNode:
    """The plant as its own process: in real time it takes the process's scheduling (realtime_scheduling)."""
    node = PlantNode()
    if node.mode == "realtime":
        node.scheduling = take_realtime_scheduling(node.realtime_scheduling)
        node.get_logger().info(f"real time: {node.scheduling}")
    return node


def main(args: list[str] | None = None) -> int:
    """Entry point of ``plant_node``."""
    return run_node(standalone_plant, args)


if __name__ == "__main__":
    sys.exit(main())
