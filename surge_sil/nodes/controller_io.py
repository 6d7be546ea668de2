"""The controller node's I/O: typed inputs and command, the safety supervisor's parameters, arming, status.

The pure logic (limits, anti-windup, validation, watchdog, arming) is surge_sil.core.safety; this module
connects it to ROS: its parameters with descriptors, the ``~/enable`` service (std_srvs/SetBool), the
``~/status`` diagnostic (diagnostic_msgs/DiagnosticStatus), measurement/reference/command message types,
frame_id checks and the publish-point guard (a non-finite command is never published). The node owns
the parameter callbacks and calls ``check`` and ``apply`` from them.

Time base of the watchdog: with ``sync: stamp`` (the SIL protocol) it is the header stamp t_k, so it is
deterministic in lockstep and trips in real time when references keep arriving but measurements do
not; with ``sync: latest`` (a real stack) it is the steady clock the loop runs on, checked every loop
period, so neither ``use_sim_time`` nor a step of the system clock can stop it (commands are stamped
with ROS time). Its trips and recoveries are logged once each.
Lifecycle: parameters, ``~/enable`` and ``~/status`` exist from the start, and unconfigured the status says
so (not armed, no command, why configure was refused); ``configure`` checks the parameters and builds the
supervisor, ``activate`` arms per ``start_armed``; ``~/enable`` refuses outside active.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any

from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from geometry_msgs.msg import TwistStamped, WrenchStamped
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64
from std_srvs.srv import SetBool

from surge_sil.core.controllers import DiscreteController
from surge_sil.core.errors import ConfigError
from surge_sil.core.safety import (
    LEVEL_ERROR,
    LEVEL_OK,
    LEVEL_WARN,
    SAFETY_PARAMETERS,
    Command,
    SafetySettings,
    SafetySupervisor,
    finite_command,
)
from surge_sil.interface import FRAME_ID, NS_PER_S, TOPIC_MEASURED_SPEED, StampedCodec, cdr_frame_id
from surge_sil.nodes.base import BenchNode
from surge_sil.nodes.parameters import StartupParameterError, float_range
from surge_sil.nodes.wire import BENCH_QOS

MEASUREMENT_TYPES = ("twist", "odometry", "float64")
REFERENCE_TYPES = ("twist", "float64")
COMMAND_TYPES = ("wrench", "float64")
SYNC_MODES = ("stamp", "latest")
RELIABILITIES = ("reliable", "best_effort")
_LEVELS = {
    LEVEL_OK: DiagnosticStatus.OK,
    LEVEL_WARN: DiagnosticStatus.WARN,
    LEVEL_ERROR: DiagnosticStatus.ERROR,
}


class ControllerIO:
    """controller_node's inputs, command output, safety supervisor, arming and status (by composition)."""

    OPTIONS = (
        "measurement_type",
        "reference_type",
        "command_type",
        "sync",
        "input_reliability",
        "frame_id",
        "start_armed",
        "status_rate",
        "command_sign",
        "command_scale",
    )

    def __init__(self, node: BenchNode, dt: float, dt_ns: int, lifecycle_state: Callable[[], str]) -> None:
        """Declare the parameters and create ``~/enable`` and ``~/status``; ``configure`` checks and arms."""
        self.node = node
        self.dt = dt
        self.dt_ns = dt_ns
        self.lifecycle_state = lifecycle_state
        for name, (default, text) in SAFETY_PARAMETERS.items():
            node.declare_parameter(name, default, ParameterDescriptor(name=name, description=text))
        self._declare_choice(
            "measurement_type", "twist", MEASUREMENT_TYPES, "measured speed message (twist.linear.x)"
        )
        self._declare_choice(
            "reference_type", "twist", REFERENCE_TYPES, "reference message (linear.x or data) [m/s]"
        )
        self._declare_choice("command_type", "wrench", COMMAND_TYPES, "command message (force.x or data) [N]")
        self._declare_choice(
            "sync",
            "stamp",
            SYNC_MODES,
            "stamp: pair r_k with y_m,k by header stamp (SIL); latest: each "
            "measurement uses the latest reference (real stacks)",
        )
        self._declare_choice(
            "input_reliability",
            "reliable",
            RELIABILITIES,
            "input QoS; best_effort also matches sensor-data publishers",
        )
        self._declare_read_only(
            "frame_id",
            FRAME_ID,
            "frame of stamped inputs (others dropped, counted) and of the command; '' = not checked",
        )
        self._declare_read_only("start_armed", True, "armed on activate (SIL); false on a real robot")
        self._declare_number("status_rate", 2.0, "~/status rate [Hz]", (0.01, 100.0))
        # wiring, like the message types: a live flip or rescale would jump the thruster past the limits
        self._declare_number(
            "command_sign", 1.0, "command sign: +1 or -1 (wiring)", (-1.0, 1.0), read_only=True
        )
        self._declare_number(
            "command_scale", 1.0, "newtons -> command units (> 0; wiring)", (1e-9, 1e9), read_only=True
        )
        self.supervisor: SafetySupervisor | None = None
        self.refusal = ""  # why the last configure was refused (the unconfigured status says it)
        self.watchdog_tripped = False  # as last logged
        self.published = 0
        self.status_period_ns = self._status_period(float(self._value("status_rate")))
        self.next_status_ns = time.monotonic_ns()  # unconfigured too: an operator sees the node is there
        self.next_step_ns: int | None = None
        self.status_publisher = node.create_publisher(DiagnosticStatus, "~/status", 10)
        self.enable_service = node.create_service(SetBool, "~/enable", self._on_enable)

    def configure(self, law: DiscreteController) -> None:
        """Check every option and safety parameter, then build the supervisor; the error says why not."""
        value = self._value
        for name, choices in (
            ("measurement_type", MEASUREMENT_TYPES),
            ("reference_type", REFERENCE_TYPES),
            ("command_type", COMMAND_TYPES),
            ("sync", SYNC_MODES),
            ("input_reliability", RELIABILITIES),
        ):
            if value(name) not in choices:
                raise StartupParameterError(
                    f"parameter '{name}': unknown value '{value(name)}'; valid: {', '.join(choices)}"
                )
        self.measurement_type, self.reference_type = value("measurement_type"), value("reference_type")
        self.command_type, self.sync, self.frame_id = value("command_type"), value("sync"), value("frame_id")
        if self.sync == "stamp" and "float64" in (self.measurement_type, self.reference_type):
            raise StartupParameterError(
                "sync 'stamp' needs stamped inputs; a float64 measurement or reference needs sync 'latest'"
            )
        try:  # before the options, whose check would say "old values kept" of a refused safety value
            settings = SafetySettings.from_parameters({name: value(name) for name in SAFETY_PARAMETERS})
            armed = bool(value("start_armed"))  # as built: a fresh law needs no reset on the first activate
            supervisor = SafetySupervisor.from_settings(law, self.dt, settings, armed=armed)
        except ConfigError as error:
            raise StartupParameterError(f"safety parameters: {error}") from None
        options = [self.node.get_parameter(n) for n in ("command_sign", "command_scale", "status_rate")]
        reason = self._reason(options, None, check_limits=False)
        if reason:
            raise StartupParameterError(f"parameter {reason}")
        self.supervisor = supervisor
        self.command_sign, self.command_scale = float(value("command_sign")), float(value("command_scale"))
        self.refusal = ""
        self.input_qos = (
            BENCH_QOS
            if value("input_reliability") == "reliable"
            else QoSProfile(depth=100, reliability=ReliabilityPolicy.BEST_EFFORT)
        )
        self.codec = StampedCodec(self.frame_id or FRAME_ID)
        self.watchdog_tripped = False
        self.next_status_ns = time.monotonic_ns()

    def activate(self) -> None:
        """Arm per ``start_armed`` (re-arming restarts the law from zero state); sync 'latest': step."""
        if self.supervisor.armed != bool(self._value("start_armed")):
            self.supervisor.set_armed(not self.supervisor.armed)
        self.next_step_ns = time.monotonic_ns() if self.sync == "latest" else None

    def deactivate(self) -> None:
        """Stop stepping and disarm (a later activate re-arms per ``start_armed``)."""
        self.next_step_ns = None
        self.supervisor.set_armed(False)

    def release(self, refusal: str = "") -> None:
        """Drop the supervisor and law: back to unconfigured (``refusal``: why configure was refused)."""
        self.supervisor = None
        self.refusal = refusal
        self.next_step_ns = None
        self.next_status_ns = time.monotonic_ns()  # the unconfigured status at once

    def _value(self, name: str) -> Any:
        return self.node.get_parameter(name).value

    # --- parameters ------------------------------------------------------------------------------
    def _declare_choice(self, name: str, default: str, choices: tuple[str, ...], text: str) -> None:
        self._declare_read_only(name, default, f"{text} (one of: {', '.join(choices)})")

    def _declare_read_only(self, name: str, default: Any, text: str) -> Any:
        descriptor = ParameterDescriptor(name=name, description=text, read_only=True)
        return self.node.declare_parameter(name, default, descriptor).value

    def _declare_number(
        self, name: str, default: float, text: str, bounds: tuple[float, float], *, read_only: bool = False
    ) -> None:
        descriptor = ParameterDescriptor(
            name=name, description=text, floating_point_range=[float_range(*bounds)], read_only=read_only
        )
        self.node.declare_parameter(name, default, descriptor)

    def _status_period(self, rate: float) -> int:
        return int(NS_PER_S / rate)

    def check(self, parameters: list[Parameter], law: DiscreteController | None) -> str | None:
        """Why this change cannot be applied with ``law`` (the new one, or None): None when it can.

        Nothing changes here; a refusal is kept as the status's last error. Unconfigured, the limits are
        checked on their own now and against the law at configure.
        """
        reason = self._reason(parameters, law, check_limits=self.supervisor is not None)
        if reason is not None and self.supervisor is not None:
            self.supervisor.last_error = reason
        return reason

    def _reason(
        self, parameters: list[Parameter], law: DiscreteController | None, *, check_limits: bool
    ) -> str | None:
        try:  # unconfigured too: a value configure would refuse is refused now, with its reason
            settings = self._settings(parameters)
            if check_limits:
                self.supervisor.controller.check_limits(settings.limits, law)
        except ConfigError as error:
            return f"refused, old values kept: {error}"
        for parameter in parameters:
            if parameter.name == "command_sign" and parameter.value not in (-1.0, 1.0):
                return f"command_sign: must be +1 or -1, got {parameter.value!r}"
            value = parameter.value
            if parameter.name in ("command_scale", "status_rate") and not (
                isinstance(value, float) and math.isfinite(value) and value > 0
            ):
                return f"{parameter.name}: must be a finite number > 0, got {parameter.value!r}"
        return None

    def replace_law(self, law: DiscreteController) -> None:
        """Hand a new law to the supervisor; it takes over at the next step, bumplessly."""
        self.supervisor.controller.replace(law)

    def apply(self, parameters: list[Parameter]) -> None:
        """Apply an accepted change: the status rate; configured, limits and ranges (configure reads all)."""
        for parameter in parameters:
            if parameter.name == "status_rate":
                self.status_period_ns = self._status_period(float(parameter.value))
        if self.supervisor is not None:
            self.supervisor.apply(self._settings(parameters), None)

    def _settings(self, parameters: list[Parameter]) -> SafetySettings:
        values = {name: self.node.get_parameter(name).value for name in SAFETY_PARAMETERS}
        values.update({p.name: p.value for p in parameters if p.name in SAFETY_PARAMETERS})
        return SafetySettings.from_parameters(values)

    # --- inputs ----------------------------------------------------------------------------------
    def subscribe(
        self,
        reference_topic: str,
        on_reference: Callable[[int, float], None],
        measurement_topic: str,
        on_measurement: Callable[[int, float], None],
    ) -> list[Any]:
        """Create the input subscriptions for the configured message types; callbacks get (stamp ns, value).

        Topics are remapped the ROS way (``--ros-args -r /surge/measured_speed:=/dvl/odom``).
        """
        supervisor = self.supervisor
        reference = self._subscribe(self.reference_type, reference_topic, supervisor.reference, on_reference)
        measurement = self._subscribe(
            self.measurement_type, measurement_topic, supervisor.measurement, on_measurement
        )
        return [reference, measurement]

    def _subscribe(self, kind: str, topic: str, check: Any, deliver: Callable[[int, float], None]) -> Any:
        node = self.node
        shown = node.resolve_topic_name(topic)  # as remapped: the name the user gave it
        if kind == "twist":

            def on_twist(payload: bytes) -> None:
                frame = cdr_frame_id(payload)
                if self.frame_id and frame != self.frame_id:
                    check.drop("frame_id")
                    self.supervisor.last_error = f"{shown}: frame_id '{frame}' != '{self.frame_id}'"
                    return
                deliver(*StampedCodec.decode(payload))

            return node.create_subscription(TwistStamped, topic, on_twist, self.input_qos, raw=True)
        if kind == "odometry":

            def on_odometry(message: Odometry) -> None:
                if self.frame_id and message.child_frame_id != self.frame_id:
                    check.drop("frame_id")
                    self.supervisor.last_error = (
                        f"{shown}: child_frame_id '{message.child_frame_id}' != '{self.frame_id}'"
                    )
                    return
                stamp = message.header.stamp
                deliver(stamp.sec * NS_PER_S + stamp.nanosec, message.twist.twist.linear.x)

            return node.create_subscription(Odometry, topic, on_odometry, self.input_qos)

        def on_float(message: Float64) -> None:
            deliver(self.node.get_clock().now().nanoseconds, message.data)

        return node.create_subscription(Float64, topic, on_float, self.input_qos)

    # --- commands --------------------------------------------------------------------------------
    def update(self, stamp_ns: int, reference: float | None, measurement: float) -> Command:
        """One control instant: validated inputs in, the (finite) command out."""
        return self.supervisor.update(stamp_ns, measurement, reference)

    def publish(self, publisher: Any, stamp_ns: int, command: Command) -> None:
        """Publish ``command`` stamped ``stamp_ns`` as the configured type; the last non-finite guard."""
        value = finite_command(self.command_sign * self.command_scale * finite_command(command.u))
        if self.command_type == "wrench":
            self.node.send(publisher, self.codec.encode(stamp_ns, value))
        else:
            self.node.send(publisher, Float64(data=value))
        self.published += 1
        self._log_watchdog()

    def _log_watchdog(self) -> None:
        """Log a trip (warning) or a recovery (info) of the watchdog once, at the command that shows it."""
        watchdog = self.supervisor.watchdog
        if watchdog.tripped == self.watchdog_tripped:
            return
        self.watchdog_tripped = watchdog.tripped
        topic = self.node.resolve_topic_name(TOPIC_MEASURED_SPEED)
        if watchdog.tripped:
            self.node.get_logger().warning(
                f"watchdog tripped: no valid measurement on {topic} for {watchdog.timeout_ns / NS_PER_S:g} s "
                "(measurement_timeout); commanding 0 N until one arrives"
            )
        else:
            self.node.get_logger().info(
                f"watchdog recovered: a valid measurement on {topic}; the law restarts from zero state"
            )

    def command_message_type(self) -> type:
        """The ROS message class the command publisher must have."""
        return WrenchStamped if self.command_type == "wrench" else Float64

    def late_measurement(self, stamp_ns: int, value: float) -> None:
        """A measurement for a sample already answered (real time): validate it and feed the watchdog."""
        self.supervisor.set_measurement(stamp_ns, value)

    def watchdog_tick(self, t_ns: int) -> Command | None:
        """The zero command if the watchdog trips at ``t_ns`` (None while it is fine)."""
        return self.supervisor.tick(t_ns)

    def on_latest_reference(self, stamp_ns: int, value: float) -> None:
        """Keep the newest valid reference (sync 'latest')."""
        del stamp_ns
        self.supervisor.set_reference(value)

    def on_latest_measurement(self, stamp_ns: int, value: float) -> None:
        """Keep the newest valid measurement; feed the watchdog on the loop's steady clock (sync 'latest')."""
        del stamp_ns
        self.supervisor.set_measurement(time.monotonic_ns(), value)

    def now_ns(self) -> int:
        """ROS time of the node clock [ns]: the stamp of a command in sync 'latest'."""
        return self.node.get_clock().now().nanoseconds

    # --- enable, status --------------------------------------------------------------------------
    def _on_enable(self, request: SetBool.Request, response: SetBool.Response) -> SetBool.Response:
        state = self.lifecycle_state()
        if state != "active":
            response.success = False
            response.message = f"not active (state {state}): activate first"
        else:
            response.message = self.supervisor.set_armed(bool(request.data))
            response.success = True
            self.publish_status()
        self.node.get_logger().info(f"~/enable: {response.message}")
        return response

    def publish_status(self) -> None:
        """Publish ~/status: lifecycle state, armed, law, saturation, watchdog, drops (unconfigured: why)."""
        state = self.lifecycle_state()
        if self.supervisor is None:
            level, message = LEVEL_WARN, f"{state}: not armed, no command published"
            values = {"armed": "false", "last_error": self.refusal}
        else:
            level, message, values = self.supervisor.status()
            values = {"law": self._law_name(), **values}
        values = {"lifecycle_state": state, **values, "published_commands": str(self.published)}
        self.status_publisher.publish(
            DiagnosticStatus(
                level=_LEVELS[level],
                name=f"{self.node.get_fully_qualified_name()}: safety",
                message=message,
                hardware_id="",
                values=[KeyValue(key=k, value=v) for k, v in values.items()],
            )
        )

    def _law_name(self) -> str:
        law = self.supervisor.controller.controller
        return f"{law.name or 'custom'} ({law.law}, {law.method})"

    def deadline_ns(self) -> int:
        """Next status publication or, in sync 'latest' while active, the next loop period (monotonic ns)."""
        step = self.next_step_ns
        return self.next_status_ns if step is None else min(self.next_status_ns, step)

    def on_deadline(self, now_ns: int, publisher: Any) -> None:
        """Publish the status when due; in sync 'latest', step the law once per period (watchdog included)."""
        if self.next_step_ns is not None and now_ns >= self.next_step_ns:
            self.next_step_ns += self.dt_ns * max(1, (now_ns - self.next_step_ns) // self.dt_ns + 1)
            self.publish(publisher, self.now_ns(), self.supervisor.step(now_ns))  # watchdog: the loop's clock
        if now_ns >= self.next_status_ns:
            self.next_status_ns = now_ns + self.status_period_ns
            self.publish_status()
