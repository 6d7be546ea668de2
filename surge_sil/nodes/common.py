"""Machinery the bench nodes share: topics and QoS, CDR codecs, config parameters, a fast spin loop, signals.

The nodes publish and take *serialized* messages: a TwistStamped/WrenchStamped is a Header followed by
six float64, so encoding and decoding it with ``struct`` costs ~1 µs instead of the ~20 µs of rclpy's
Python message conversion. Alignment padding is written as zeros (rclpy leaves it uninitialised), so a
seed fixes every payload byte; ``rclpy.serialization.deserialize_message`` reads them back as ordinary
messages (checked by a unit test).
"""

from __future__ import annotations

import atexit
import math
import os
import signal
import struct
import sys
import time
from collections.abc import Callable, Iterable, Sequence
from types import FrameType
from typing import Any, NoReturn

import rclpy
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, SetParametersResult
from rclpy.clock_type import ClockType
from rclpy.duration import Duration
from rclpy.exceptions import ParameterException
from rclpy.executors import SingleThreadedExecutor, TimeoutException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from rclpy.time import Time
from rosgraph_msgs.msg import Clock

from surge_sil.core.config import SilConfig, config_from_mapping
from surge_sil.core.errors import SurgeSilError
from surge_sil.core.laws import law_parameters
from surge_sil.errors import ExitCode

TOPIC_REFERENCE = "/surge/reference"
TOPIC_TRUE_SPEED = "/surge/true_speed"
TOPIC_MEASURED_SPEED = "/surge/measured_speed"
TOPIC_THRUST_CMD = "/surge/thrust_cmd"
TOPIC_DISTURBANCE = "/surge/disturbance"
TOPIC_CLOCK = "/clock"

#: Frame of every stamped bench message (the vehicle body).
FRAME_ID = "base_link"

#: Lockstep needs every message: reliable, keep-all, volatile (nodes wait for matching instead of latching).
BENCH_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_ALL,
    depth=1,  # ignored with KEEP_ALL; QoSProfile requires it
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)

NS_PER_S = 1_000_000_000
#: Period of the slow path (parameter services, QoS events) and the longest single wait [ns].
SLOW_POLL_NS = 50_000_000
#: How often a node re-checks whether its outputs have matched their readers [ns].
MATCH_POLL_NS = 2_000_000
#: On shutdown, how long each publisher may wait for its readers to acknowledge everything [s].
ACK_TIMEOUT_S = 2.0
#: A source with lookahead sleeps this long after each drain so /clock ticks arrive in batches [s].
SOURCE_BATCH_S = 0.010


class NodeFailure(SurgeSilError):  # noqa: N818 - name used by the nodes and controller_safety
    """A node cannot go on (a participant is missing, a parameter is invalid): a graph failure."""

    exit_code = ExitCode.GRAPH_FAILED


# --- CDR codecs --------------------------------------------------------------------------------------

_CDR_LE = b"\x00\x01\x00\x00"  # CDR little-endian encapsulation header, options 0
_STAMP_LE = struct.Struct("<iI")
_STAMP_BE = struct.Struct(">iI")
_UINT_LE = struct.Struct("<I")
_UINT_BE = struct.Struct(">I")
_DOUBLE_LE = struct.Struct("<d")
_DOUBLE_BE = struct.Struct(">d")
_SIX_DOUBLES = struct.Struct("<6d")
_HEADER_STRING_OFFSET = 12  # encapsulation (4) + sec (4) + nanosec (4): the frame_id length


class StampedCodec:
    """Encode/decode a Header + six-float64 message (TwistStamped, WrenchStamped); x is the first float."""

    def __init__(self, frame_id: str = FRAME_ID) -> None:
        text = frame_id.encode() + b"\x00"
        end = _HEADER_STRING_OFFSET + 4 + len(text)
        padding = (-(end - 4)) % 8  # float64 aligned to 8 relative to the end of the encapsulation header
        self._after_stamp = _UINT_LE.pack(len(text)) + text + b"\x00" * padding
        self.frame_id = frame_id

    def encode(self, stamp_ns: int, x: float) -> bytes:
        """Serialized message stamped ``stamp_ns`` with linear.x / force.x = ``x`` (other fields 0)."""
        sec, nanosec = divmod(stamp_ns, NS_PER_S)
        return (
            _CDR_LE + _STAMP_LE.pack(sec, nanosec) + self._after_stamp + _SIX_DOUBLES.pack(x, 0, 0, 0, 0, 0)
        )

    @staticmethod
    def decode(payload: bytes) -> tuple[int, float]:
        """(stamp [ns], first float64) of any serialized TwistStamped/WrenchStamped, either endianness."""
        little = payload[1] & 1
        sec, nanosec = (_STAMP_LE if little else _STAMP_BE).unpack_from(payload, 4)
        length = (_UINT_LE if little else _UINT_BE).unpack_from(payload, _HEADER_STRING_OFFSET)[0]
        end = _HEADER_STRING_OFFSET + 4 + length
        offset = end + (-(end - 4)) % 8
        value = (_DOUBLE_LE if little else _DOUBLE_BE).unpack_from(payload, offset)[0]
        return sec * NS_PER_S + nanosec, value


def encode_clock(stamp_ns: int) -> bytes:
    """Serialized rosgraph_msgs/Clock at ``stamp_ns``."""
    sec, nanosec = divmod(stamp_ns, NS_PER_S)
    return _CDR_LE + _STAMP_LE.pack(sec, nanosec)


def decode_clock(payload: bytes) -> int:
    """Stamp [ns] of a serialized rosgraph_msgs/Clock (or any message starting with a Time)."""
    sec, nanosec = (_STAMP_LE if payload[1] & 1 else _STAMP_BE).unpack_from(payload, 4)
    return sec * NS_PER_S + nanosec


# --- parameters --------------------------------------------------------------------------------------

_CONFIG_DESCRIPTIONS: dict[str, str] = {
    "plant.mass": "vehicle mass m [kg]",
    "plant.thruster_num": "thruster T(s) numerator, highest power first",
    "plant.thruster_den": "thruster T(s) denominator, highest power first",
    "plant.rate_hz": "plant/loop rate [Hz]; dt = 1/rate_hz",
    "plant.nonlinear.enabled": "nonlinear surge balance behind T(s)",
    "plant.nonlinear.added_mass": "added mass X_udot [kg]",
    "plant.nonlinear.linear_drag": "linear drag D1 [N s/m]",
    "plant.nonlinear.quadratic_drag": "quadratic drag D2 [N s^2/m^2]",
    "plant.actuator.saturation_enabled": "thrust saturation on",
    "plant.actuator.max_force": "forward thrust limit [N]",
    "plant.actuator.min_force": "reverse thrust limit [N]",
    "plant.actuator.deadband": "command deadband [N]; 0 = off",
    "plant.actuator.rate_limit": "command rate limit [N/s]; 0 = off",
    "scenario_names": "scenarios defined under scenarios.*",
    "reference.step": "reference step [m/s] at t = 0",
    "noise.std": "speed-sensor noise sigma [m/s]",
    "wave.model": "regular | jonswap",
    "wave.amplitude": "regular wave force amplitude A [N]",
    "wave.frequency": "regular wave frequency f [Hz]",
    "wave.phase": "regular wave phase phi [rad]",
    "wave.jonswap_hs_force": "JONSWAP significant force amplitude [N]",
    "wave.jonswap_peak_frequency": "JONSWAP spectral peak [Hz]",
    "wave.jonswap_gamma": "JONSWAP peak enhancement factor",
    "wave.jonswap_components": "JONSWAP number of harmonic components",
    "controller_names": "controller presets defined under controllers.*",
}
_WAVE_KEYS = tuple(k.removeprefix("wave.") for k in _CONFIG_DESCRIPTIONS if k.startswith("wave."))
_SCENARIO_KEYS = {
    "wave_enabled": "wave force on",
    "noise_enabled": "sensor noise on",
    "duration": "simulated time [s]",
    "window": "evaluation window Tw [s]",
    "reference": "reference step [m/s] (overrides reference.step)",
    "noise_std": "noise sigma [m/s] (overrides noise.std)",
    **{f"wave.{key}": f"{_CONFIG_DESCRIPTIONS['wave.' + key]} (overrides wave.{key})" for key in _WAVE_KEYS},
}
_POSITIVE = {"plant.mass", "plant.rate_hz"}


def float_range(low: float, high: float) -> FloatingPointRange:
    """A closed floating-point range for a parameter descriptor."""
    return FloatingPointRange(from_value=float(low), to_value=float(high), step=0.0)


def int_range(low: int, high: int) -> IntegerRange:
    """A closed integer range for a parameter descriptor."""
    return IntegerRange(from_value=int(low), to_value=int(high), step=0)


def _config_keys(node: Node, with_presets: bool) -> list[tuple[str, str]]:
    """Every config parameter name (and description) the node may have been given, lists first."""
    keys = [(k, v) for k, v in _CONFIG_DESCRIPTIONS.items() if with_presets or k != "controller_names"]
    for scenario in _probe_list(node, "scenario_names"):
        keys += [
            (f"scenarios.{scenario}.{key}", f"scenario {scenario}: {text}")
            for key, text in _SCENARIO_KEYS.items()
        ]
    presets = _probe_list(node, "controller_names") if with_presets else []
    if presets:
        for preset in presets:
            law = _probe(node, f"controllers.{preset}.law", f"preset {preset}: control law name")
            keys.append((f"controllers.{preset}.law", f"preset {preset}: control law name"))
            try:
                names = law_parameters(law) if isinstance(law, str) else {}
            except SurgeSilError:
                names = {}  # unknown law: the config check below names it
            keys += [
                (f"controllers.{preset}.{name}", f"preset {preset}: {text}") for name, text in names.items()
            ]
    return keys


def _descriptor(name: str, description: str, *, read_only: bool = False) -> ParameterDescriptor:
    descriptor = ParameterDescriptor(
        name=name, description=description, read_only=read_only, dynamic_typing=True
    )
    if name in _POSITIVE:
        descriptor.floating_point_range = [float_range(1e-9, 1e9)]
    return descriptor


def _probe(node: Node, name: str, description: str) -> Any:
    """Declare ``name`` if it was given (parameter file or -p); None and left undeclared otherwise."""
    if node.has_parameter(name):
        return node.get_parameter(name).value
    value = node.declare_parameter(name, None, _descriptor(name, description)).value
    if value is None:
        node.undeclare_parameter(name)
        return None
    node.set_descriptor(name, _descriptor(name, description, read_only=True))
    return value


def _probe_list(node: Node, name: str) -> list[str]:
    value = _probe(node, name, _CONFIG_DESCRIPTIONS[name])
    return [v for v in value if isinstance(v, str)] if isinstance(value, (list, tuple)) else []


def declare_config(node: Node, *, presets: bool = False) -> SilConfig:
    """Declare the config parameters the node was given (read-only) and build the core config from them.

    The values come from the same parameter files the offline tools read (``--params-file``); the core
    validates them, so a bad value stops the node with the core's message naming the key. Only a node
    that runs controllers declares (and validates) the presets; the others get none.
    """
    values: dict[str, Any] = {} if presets else {"controller_names": []}
    for name, description in _config_keys(node, presets):
        value = _probe(node, name, description)
        if value is not None:
            values[name] = list(value) if isinstance(value, (list, tuple)) else value
    config = config_from_mapping(values, f"{node.get_name()} parameters")
    if presets:
        from surge_sil.core.controllers import validate_designs

        validate_designs(config)
    return config


def declare(
    node: Node,
    name: str,
    default: Any,
    description: str,
    *,
    read_only: bool = False,
    choices: Sequence[str] = (),
    floating: tuple[float, float] | None = None,
    integer: tuple[int, int] | None = None,
) -> Any:
    """Declare one node parameter with a descriptor (description, range, valid names) and return its value."""
    text = f"{description} (one of: {', '.join(choices)})" if choices else description
    descriptor = ParameterDescriptor(name=name, description=text, read_only=read_only)
    if floating is not None:
        descriptor.floating_point_range = [float_range(*floating)]
    if integer is not None:
        descriptor.integer_range = [int_range(*integer)]
    value = node.declare_parameter(name, default, descriptor).value
    if choices and value not in choices:
        raise NodeFailure(f"parameter '{name}': unknown value '{value}'; valid: {', '.join(choices)}")
    return value


def refuse(reason: str) -> SetParametersResult:
    """A refused parameter change, with the reason ``ros2 param set`` prints."""
    return SetParametersResult(successful=False, reason=reason)


def accept() -> SetParametersResult:
    """An accepted parameter change."""
    return SetParametersResult(successful=True)


def check_choice(parameter: Parameter, choices: Iterable[str]) -> str | None:
    """Why ``parameter`` is not one of ``choices`` (None when it is)."""
    valid = list(choices)
    if parameter.value not in valid:
        return f"{parameter.name}: unknown value '{parameter.value}'; valid: {', '.join(valid)}"
    return None


def check_finite(parameter: Parameter, *, minimum: float | None = None) -> str | None:
    """Why ``parameter`` is not a finite number >= ``minimum`` (None when it is)."""
    value = parameter.value
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        return f"{parameter.name}: expected a finite number, got {value!r}"
    if minimum is not None and value < minimum:
        return f"{parameter.name}: must be >= {minimum:g}, got {value:g}"
    return None


# --- stamps ------------------------------------------------------------------------------------------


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


# --- spinning ----------------------------------------------------------------------------------------


class StopRequests:
    """Counts SIGINT/SIGTERM so spin loops end cleanly instead of dying inside DDS calls."""

    def __init__(self) -> None:
        self.count = 0

    def __call__(self, signum: int, frame: FrameType | None) -> None:
        """Signal handler: count the request; the spin loop acts on it within SLOW_POLL_NS."""
        self.count += 1

    def install(self) -> StopRequests:
        """Handle SIGINT and SIGTERM in Python (rclpy's own handlers are disabled by ``init_ros``)."""
        signal.signal(signal.SIGINT, self)
        signal.signal(signal.SIGTERM, self)
        return self


class Spinner:
    """Runs the nodes' subscription callbacks straight from one rcl wait set (no executor per message).

    Subscriptions are drained in a loop (take until nothing is left, on every node) before each wait, so
    a message published by one callback is handled in the same pass in a composed process. Services and
    waitables (parameter services, QoS events) go through a SingleThreadedExecutor on the same nodes
    every SLOW_POLL_NS (a parameter request is answered within 50 ms); keeping them out of the wait set
    makes each wake-up cheaper. Nodes that define ``deadline_ns() -> int | None`` (monotonic) get
    ``on_deadline(now_ns)`` when it is due; that is how timeouts, pacing and the real-time plant clock
    work without rclpy timers. The list of subscriptions is re-read after deadlines and slow polls (where
    nodes create them), not on every message.
    """

    def __init__(
        self, nodes: Sequence[Node], stops: StopRequests | None = None, *, batch_s: float = 0.0
    ) -> None:
        self.nodes = list(nodes)
        self.stops = stops
        # > 0: sleep this long after each drain so messages arrive in batches (one wake-up per batch, not per
        # message); for a consumer off the critical path such as the recorder, never for the loop's nodes.
        self.batch_ns = int(batch_s * NS_PER_S)
        self.context = self.nodes[0].context
        self.executor = SingleThreadedExecutor(context=self.context)
        for node in self.nodes:
            self.executor.add_node(node)
        self._subscriptions: list[tuple[Any, type, bool, Callable[[Any], None]]] = []
        self._signature: tuple[int, ...] | None = None
        self._wait_set: Any = None
        self._stale = True
        self._next_slow = 0

    def _refresh(self) -> None:
        self._stale = False
        subscriptions = [s for node in self.nodes for s in node.subscriptions]
        signature = tuple(id(s) for s in subscriptions)
        if signature == self._signature:
            return
        self._signature = signature
        self._subscriptions = [(s.handle, s.msg_type, s.raw, s.callback) for s in subscriptions]
        from rclpy.impl.implementation_singleton import rclpy_implementation

        count = len(self._subscriptions)
        self._wait_set = rclpy_implementation.WaitSet(count, 0, 0, 0, 0, 0, self.context.handle)

    def drain(self) -> int:
        """Take and handle every message waiting on any subscription until none is left; returns the count."""
        taken = 0
        progress = True
        while progress:
            progress = False
            for handle, msg_type, raw, callback in self._subscriptions:
                info = handle.take_message(msg_type, raw)
                while info is not None:
                    callback(info[0])
                    taken += 1
                    progress = True
                    info = handle.take_message(msg_type, raw)
        return taken

    def _slow_path(self, rounds: int) -> None:
        for _ in range(rounds):
            try:
                handler, _, _ = self.executor.wait_for_ready_callbacks(timeout_sec=0.0)
            except TimeoutException:
                return
            handler()
            if handler.exception() is not None:
                raise handler.exception()

    def _deadlines(self, now: int) -> int:
        """Fire due node deadlines; return the earliest pending one."""
        earliest = now + SLOW_POLL_NS
        for node in self.nodes:
            deadline_of = getattr(node, "deadline_ns", None)
            if deadline_of is None:
                continue
            deadline = deadline_of()
            if deadline is not None and deadline <= now:
                node.on_deadline(now)
                self._stale = True
                deadline = deadline_of()
            if deadline is not None:
                earliest = min(earliest, deadline)
        return earliest

    def spin_once(self) -> None:
        """One pass: drain messages, fire deadlines, poll services, then wait for the next message."""
        if self._stale:
            self._refresh()
        self.drain()
        now = time.monotonic_ns()
        earliest = self._deadlines(now)
        if now >= self._next_slow:
            self._slow_path(rounds=8)
            self._next_slow = now + SLOW_POLL_NS
            self._stale = True
        if self._stale:
            self._refresh()
            self.drain()
        if self.batch_ns:
            time.sleep(self.batch_ns / NS_PER_S)
            self.drain()
        timeout = min(earliest, self._next_slow) - time.monotonic_ns()
        if timeout <= 0:
            return
        if not self._subscriptions:  # rcl refuses to wait on an empty wait set
            time.sleep(timeout / NS_PER_S)
            return
        wait_set = self._wait_set
        wait_set.clear_entities()
        for handle, _, _, _ in self._subscriptions:
            wait_set.add_subscription(handle)
        wait_set.wait(timeout)

    def spin_until(self, done: Callable[[], bool]) -> bool:
        """Spin until ``done()`` or a stop request; True when ``done()`` ended it."""
        while not done():
            if self.stops is not None and self.stops.count:
                return False
            self.spin_once()
        return True

    def drain_idle(self, quiet_s: float = 0.05, limit_s: float = 2.0) -> None:
        """Keep handling messages until none has arrived for ``quiet_s`` (at most ``limit_s``)."""
        end = time.monotonic() + limit_s
        last = time.monotonic()
        while time.monotonic() < end and time.monotonic() - last < quiet_s:
            if self._stale:
                self._refresh()
            if self.drain():
                last = time.monotonic()
                continue
            if not self._subscriptions:
                return
            wait_set = self._wait_set
            wait_set.clear_entities()
            for handle, _, _, _ in self._subscriptions:
                wait_set.add_subscription(handle)
            wait_set.wait(int(quiet_s * NS_PER_S / 4))

    def shutdown(self) -> None:
        """Release the executor (the nodes stay alive for their owner to destroy)."""
        self.executor.shutdown(timeout_sec=0.0)


class BenchNode(Node):
    """Base of the bench nodes: config parameters, output gating, acknowledged shutdown, a result.

    Simulated time: with ``use_sim_time`` the node clock is ROS time, set by ``follow_time`` from the
    stamp of each sample the node handles (every stamp is a /clock tick t_k). rclpy's TimeSource would
    add a second /clock reader per node, i.e. one more DDS delivery and process wake-up per sample and
    node for a value the node already has; its reader is removed, the rest of the TimeSource stays.
    """

    def __init__(self, name: str, **node_kwargs: Any) -> None:
        super().__init__(name, **node_kwargs)
        self.finished = False
        self.exit_code = 0
        self.failure: str | None = None
        self._gates: list[tuple[list[Any], int, Callable[[], None]]] = []
        self._next_match_poll: int | None = None
        #: > 0: run_node spins this node in batches (Spinner batch_s); only for nodes off the critical path.
        self.spin_batch_s = 0.0
        self._sim_clock = self.get_clock() if self.get_parameter("use_sim_time").value else None
        time_source = self._time_source  # rclpy keeps the node's TimeSource private
        if self._sim_clock is not None and time_source._clock_sub is not None:
            self.destroy_subscription(time_source._clock_sub)
            time_source._clock_sub = None

    def follow_time(self, stamp_ns: int) -> None:
        """Advance this node's sim-time clock to the stamp of the sample being handled."""
        if self._sim_clock is not None:
            self._sim_clock.set_ros_time_override(Time(nanoseconds=stamp_ns, clock_type=ClockType.ROS_TIME))

    def open_when_matched(self, publishers: list[Any], expected: int, start: Callable[[], None]) -> None:
        """Call ``start`` (it creates the input subscriptions) once each publisher has ``expected`` readers.

        Creating inputs only after the outputs are matched makes readiness transitive: when the plant
        sees its readers, every node downstream of it can already deliver what it will publish.
        """
        self._gates.append((publishers, expected, start))
        self._next_match_poll = time.monotonic_ns()

    def _poll_gates(self) -> None:
        pending = []
        for publishers, expected, start in self._gates:
            if all(p.get_subscription_count() >= expected for p in publishers):
                start()
            else:
                pending.append((publishers, expected, start))
        self._gates = pending
        self._next_match_poll = time.monotonic_ns() + MATCH_POLL_NS if pending else None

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

    def wait_for_acks(self, timeout_s: float = ACK_TIMEOUT_S) -> None:
        """Before exiting: let every reader acknowledge what this node published (nothing is lost)."""
        for publisher in self.publishers:
            publisher.wait_for_all_acked(Duration(nanoseconds=int(timeout_s * NS_PER_S)))


class ClockDrivenSource(BenchNode):
    """A node that answers /clock ticks on the sample grid with stamped values (wave, reference).

    With ``lookahead`` = 0 it publishes sample k when tick t_k arrives. With ``lookahead`` = L > 0 (a
    lockstep run; ``surge-sil run`` sets it) it keeps L samples ahead of the latest tick, up to the run's
    last sample, and handles ticks in batches of SOURCE_BATCH_S: its consumer finds d_k or r_k already
    buffered by stamp, so the source is off the loop's critical path and wakes once a batch instead of
    once a tick (the graph runs ~20 % faster). The values and stamps are the same either way.
    Subclasses call ``start_source`` at the end of ``__init__`` and implement ``value_at(k)``; ticks off
    the grid or already answered (e.g. from a bag player) are ignored.
    """

    def start_source(
        self, config: SilConfig, duration: float, message_type: type, topic: str, expected_readers: int
    ) -> None:
        """Declare ``lookahead`` and ``duration``; create the output and, once matched, listen to /clock."""
        self.lookahead = declare(
            self,
            "lookahead",
            0,
            "samples published ahead of /clock (lockstep only; 0 = answer each tick)",
            read_only=True,
            integer=(0, 100_000),
        )
        run_s = declare(
            self,
            "duration",
            0.0,
            "simulated time [s] of the run, where lookahead stops; 0 = the scenario's",
            read_only=True,
            floating=(0.0, 1e7),
        )
        self.grid = SampleGrid(config)
        self.last_of_run = round((run_s or duration) / self.grid.dt)
        self.codec = StampedCodec()
        self.last_sample = -1  # newest sample published
        self.last_tick = -1  # newest /clock tick seen
        if self.lookahead:
            self.spin_batch_s = SOURCE_BATCH_S
        self.publisher = self.create_publisher(message_type, topic, BENCH_QOS)
        self.open_when_matched([self.publisher], expected_readers, self._listen)

    def value_at(self, k: int) -> float:
        """The value published for sample k."""
        raise NotImplementedError

    def _listen(self) -> None:
        self.create_subscription(Clock, TOPIC_CLOCK, self._on_clock, BENCH_QOS, raw=True)
        if self.lookahead:
            self._publish_through(min(self.lookahead, self.last_of_run))

    def _publish(self, k: int) -> None:
        self.publisher.publish(self.codec.encode(self.grid.stamp(k), self.value_at(k)))
        self.last_sample = k

    def _publish_through(self, k: int) -> None:
        for j in range(self.last_sample + 1, k + 1):
            self._publish(j)

    def _on_clock(self, payload: bytes) -> None:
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


def init_ros(args: Sequence[str] | None = None) -> StopRequests:
    """rclpy.init with our own SIGINT/SIGTERM handling (the spin loop stops; the node shuts down cleanly)."""
    stops = StopRequests().install()
    rclpy.init(args=list(args) if args is not None else None, signal_handler_options=SignalHandlerOptions.NO)
    return stops


def exit_process(code: int) -> NoReturn:
    """End a node's process after its clean shutdown: atexit handlers, a flush, no interpreter teardown.

    By then the node and its DDS participant are destroyed (its /dev/shm segments are gone) and ROS
    logging is finalised, so nothing is left to release; Python's teardown of numpy, scipy and rclpy would
    still cost ~0.15 s of CPU per node, and a run's nodes all exit at its end on a 2-core machine.
    """
    atexit._run_exitfuncs()  # what a normal exit runs first (e.g. coverage's data file, logging.shutdown)
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)


def run_node(factory: Callable[[], BenchNode], args: Sequence[str] | None = None) -> int:
    """Entry point body of a bench node: build it, spin until finished or signalled, shut down cleanly.

    Returns the exit code when the node cannot start; after a run the process ends in ``exit_process``.
    """
    stops = init_ros(args)
    try:
        node = factory()
    except (SurgeSilError, ParameterException) as error:  # rclpy's: a start-up value outside its descriptor
        program = sys.argv[0].rsplit("/", 1)[-1] if sys.argv else "node"
        print(f"{program}: error: {error}", file=sys.stderr)
        rclpy.try_shutdown()
        return error.exit_code if isinstance(error, SurgeSilError) else NodeFailure.exit_code
    spinner = Spinner([node], stops, batch_s=node.spin_batch_s)
    try:
        spinner.spin_until(lambda: node.finished)
        if not node.finished:  # stopped by a signal: handle what already arrived, then send what is computed
            spinner.drain()
        node.complete_pending()
        close = getattr(node, "close", None)
        if close is not None:  # the plant's report: the run is over, whatever the readers still acknowledge
            close()
        node.wait_for_acks()
    finally:
        spinner.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
    exit_process(node.exit_code)
