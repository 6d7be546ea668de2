"""The controller node's I/O: typed inputs and command, the safety supervisor's parameters, arming, status.

The pure logic (limits, anti-windup, validation, watchdog, arming) is surge_sil.core.safety; this module
connects it to ROS: its parameters with descriptors, the ``~/enable`` service (std_srvs/SetBool), the
``~/status`` diagnostic (diagnostic_msgs/DiagnosticStatus), measurement/reference/command message types,
frame_id checks and the publish-point guard (a non-finite command is never published). The node owns
the parameter callbacks and calls ``check`` and ``apply`` from them.

Time base of the watchdog: with ``sync: stamp`` (the SIL protocol) it is the header stamp t_k, so it is
deterministic in lockstep and trips in real time when references keep arriving but measurements do
not; with ``sync: latest`` (a real stack) it is the monotonic wall clock, checked on a timer.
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
from rclpy.node import Node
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
from surge_sil.interface import FRAME_ID, NS_PER_S, StampedCodec, cdr_frame_id
from surge_sil.nodes.parameters import NodeFailure, float_range
from surge_sil.nodes.wire import BENCH_QOS

MEASUREMENT_TYPES = ("twist", "odometry", "float64")
REFERENCE_TYPES = ("twist", "float64")
COMMAND_TYPES = ("wrench", "float64")
SYNC_MODES = ("stamp", "latest")
RELIABILITIES = ("reliable", "best_effort")
_LEVELS = {LEVEL_OK: DiagnosticStatus.OK, LEVEL_WARN: DiagnosticStatus.WARN,
           LEVEL_ERROR: DiagnosticStatus.ERROR}


class ControllerIO:
    """controller_node's inputs, command output, safety supervisor, arming and status (by composition)."""

    OPTIONS = ("measurement_type", "reference_type", "command_type", "sync", "input_reliability", "frame_id",
               "start_armed", "status_rate", "command_sign", "command_scale")

    def __init__(self, node: Node, law: DiscreteController, dt: float, dt_ns: int) -> None:
        self.node = node
        self.dt_ns = dt_ns
        values = {name: self._declare_safety(name, default, text)
                  for name, (default, text) in SAFETY_PARAMETERS.items()}
        self.measurement_type = self._declare_choice("measurement_type", "twist", MEASUREMENT_TYPES,
                                                     "measured speed message (twist.linear.x)")
        self.reference_type = self._declare_choice("reference_type", "twist", REFERENCE_TYPES,
                                                   "reference message (linear.x or data) [m/s]")
        self.command_type = self._declare_choice("command_type", "wrench", COMMAND_TYPES,
                                                 "command message (force.x or data) [N]")
        self.sync = self._declare_choice("sync", "stamp", SYNC_MODES,
                                         "stamp: pair r_k with y_m,k by header stamp (SIL); latest: each "
                                         "measurement uses the latest reference (real stacks)")
        reliability = self._declare_choice("input_reliability", "reliable", RELIABILITIES,
                                           "input QoS; best_effort also matches sensor-data publishers")
        self.frame_id = self._declare_read_only("frame_id", FRAME_ID,
                                                "frame of stamped inputs (others dropped, counted) and "
                                                "of the command; '' = not checked")
        armed = self._declare_read_only("start_armed", True, "armed at start (SIL); false on a real robot")
        self.status_period_ns = self._status_period(self._declare_number("status_rate", 2.0,
                                                                        "~/status rate [Hz]", (0.01, 100.0)))
        self.command_sign = self._declare_number("command_sign", 1.0, "command sign: +1 or -1", (-1.0, 1.0))
        self.command_scale = self._declare_number("command_scale", 1.0, "newtons -> command units (> 0)",
                                                  (1e-9, 1e9))
        if self.sync == "stamp" and "float64" in (self.measurement_type, self.reference_type):
            raise NodeFailure("sync 'stamp' needs stamped inputs; a float64 measurement or reference needs "
                              "sync 'latest'")
        if self.command_sign not in (-1.0, 1.0):
            raise NodeFailure(f"parameter 'command_sign': must be +1 or -1, got {self.command_sign:g}")
        try:
            settings = SafetySettings.from_parameters(values)
            self.supervisor = SafetySupervisor.from_settings(law, dt, settings, armed=bool(armed))
        except ConfigError as error:
            raise NodeFailure(f"safety parameters: {error}") from None
        self.input_qos = BENCH_QOS if reliability == "reliable" else QoSProfile(
            depth=100, reliability=ReliabilityPolicy.BEST_EFFORT)
        self.codec = StampedCodec(self.frame_id or FRAME_ID)
        self.published = 0
        self.next_status_ns = time.monotonic_ns()
        self.next_step_ns: int | None = time.monotonic_ns() if self.sync == "latest" else None
        self.status_publisher = node.create_publisher(DiagnosticStatus, "~/status", 10)
        self.enable_service = node.create_service(SetBool, "~/enable", self._on_enable)

    # --- parameters ------------------------------------------------------------------------------
    def _declare_safety(self, name: str, default: float | str, text: str) -> Any:
        descriptor = ParameterDescriptor(name=name, description=text)
        return self.node.declare_parameter(name, default, descriptor).value

    def _declare_choice(self, name: str, default: str, choices: tuple[str, ...], text: str) -> str:
        value = self._declare_read_only(name, default, f"{text} (one of: {', '.join(choices)})")
        if value not in choices:
            raise NodeFailure(f"parameter '{name}': unknown value '{value}'; valid: {', '.join(choices)}")
        return value

    def _declare_read_only(self, name: str, default: Any, text: str) -> Any:
        descriptor = ParameterDescriptor(name=name, description=text, read_only=True)
        return self.node.declare_parameter(name, default, descriptor).value

    def _declare_number(self, name: str, default: float, text: str, bounds: tuple[float, float]) -> float:
        descriptor = ParameterDescriptor(name=name, description=text,
                                         floating_point_range=[float_range(*bounds)])
        return float(self.node.declare_parameter(name, default, descriptor).value)

    def _status_period(self, rate: float) -> int:
        return int(NS_PER_S / rate)

    def check(self, parameters: list[Parameter], law: DiscreteController | None) -> str | None:
        """Why this change cannot be applied with ``law`` (the new one, or None): None when it can.

        Nothing changes here; a refusal is kept as the status's last error.
        """
        reason = self._reason(parameters, law)
        if reason is not None:
            self.supervisor.last_error = reason
        return reason

    def _reason(self, parameters: list[Parameter], law: DiscreteController | None) -> str | None:
        try:
            self.supervisor.controller.check_limits(self._settings(parameters).limits, law)
        except ConfigError as error:
            return f"refused, old values kept: {error}"
        for parameter in parameters:
            if parameter.name == "command_sign" and parameter.value not in (-1.0, 1.0):
                return f"command_sign: must be +1 or -1, got {parameter.value!r}"
            value = parameter.value
            if parameter.name in ("command_scale", "status_rate") and not (
                    isinstance(value, float) and math.isfinite(value) and value > 0):
                return f"{parameter.name}: must be a finite number > 0, got {parameter.value!r}"
        return None

    def replace_law(self, law: DiscreteController) -> None:
        """Hand a new law to the supervisor; it takes over at the next step, bumplessly."""
        self.supervisor.controller.replace(law)

    def apply(self, parameters: list[Parameter], law: DiscreteController | None) -> None:
        """Apply an accepted change: limits and ranges at the next step; a new law bumplessly."""
        self.supervisor.apply(self._settings(parameters), law)
        for parameter in parameters:
            if parameter.name == "command_sign":
                self.command_sign = float(parameter.value)
            elif parameter.name == "command_scale":
                self.command_scale = float(parameter.value)
            elif parameter.name == "status_rate":
                self.status_period_ns = self._status_period(float(parameter.value))

    def _settings(self, parameters: list[Parameter]) -> SafetySettings:
        values = {name: self.node.get_parameter(name).value for name in SAFETY_PARAMETERS}
        values.update({p.name: p.value for p in parameters if p.name in SAFETY_PARAMETERS})
        return SafetySettings.from_parameters(values)

    # --- inputs ----------------------------------------------------------------------------------
    def subscribe(self, reference_topic: str, on_reference: Callable[[int, float], None],
                  measurement_topic: str, on_measurement: Callable[[int, float], None]) -> None:
        """Create the input subscriptions for the configured message types; callbacks get (stamp ns, value).

        Topics are remapped the ROS way (``--ros-args -r /surge/measured_speed:=/dvl/odom``).
        """
        self._subscribe(self.reference_type, reference_topic, self.supervisor.reference, on_reference)
        self._subscribe(self.measurement_type, measurement_topic, self.supervisor.measurement, on_measurement)

    def _subscribe(self, kind: str, topic: str, check: Any, deliver: Callable[[int, float], None]) -> None:
        node = self.node
        if kind == "twist":
            def on_twist(payload: bytes) -> None:
                frame = cdr_frame_id(payload)
                if self.frame_id and frame != self.frame_id:
                    check.drop("frame_id")
                    self.supervisor.last_error = f"{topic}: frame_id '{frame}' != '{self.frame_id}'"
                    return
                deliver(*StampedCodec.decode(payload))
            node.create_subscription(TwistStamped, topic, on_twist, self.input_qos, raw=True)
        elif kind == "odometry":
            def on_odometry(message: Odometry) -> None:
                if self.frame_id and message.child_frame_id != self.frame_id:
                    check.drop("frame_id")
                    self.supervisor.last_error = (f"{topic}: child_frame_id '{message.child_frame_id}' != "
                                                  f"'{self.frame_id}'")
                    return
                stamp = message.header.stamp
                deliver(stamp.sec * NS_PER_S + stamp.nanosec, message.twist.twist.linear.x)
            node.create_subscription(Odometry, topic, on_odometry, self.input_qos)
        else:
            def on_float(message: Float64) -> None:
                deliver(self.node.get_clock().now().nanoseconds, message.data)
            node.create_subscription(Float64, topic, on_float, self.input_qos)

    # --- commands --------------------------------------------------------------------------------
    def update(self, stamp_ns: int, reference: float | None, measurement: float) -> Command:
        """One control instant: validated inputs in, the (finite) command out."""
        return self.supervisor.update(stamp_ns, measurement, reference)

    def publish(self, publisher: Any, stamp_ns: int, command: Command) -> None:
        """Publish ``command`` stamped ``stamp_ns`` as the configured type; the last non-finite guard."""
        value = finite_command(self.command_sign * self.command_scale * finite_command(command.u))
        if self.command_type == "wrench":
            publisher.publish(self.codec.encode(stamp_ns, value))
        else:
            publisher.publish(Float64(data=value))
        self.published += 1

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
        """Keep the newest valid measurement and feed the wall-clock watchdog (sync 'latest')."""
        del stamp_ns
        self.supervisor.set_measurement(time.monotonic_ns(), value)

    # --- enable, status --------------------------------------------------------------------------
    def _on_enable(self, request: SetBool.Request, response: SetBool.Response) -> SetBool.Response:
        response.message = self.supervisor.set_armed(bool(request.data))
        response.success = True
        self.node.get_logger().info(f"~/enable: {response.message}")
        self.publish_status()
        return response

    def publish_status(self, law: str = "") -> None:
        """Publish ~/status now: armed, active law, saturation, watchdog, drop counters, last error."""
        level, message, values = self.supervisor.status()
        law = law or self._law_name()
        values = {"law": law, **values, "published_commands": str(self.published)}
        self.status_publisher.publish(DiagnosticStatus(
            level=_LEVELS[level], name=f"{self.node.get_fully_qualified_name()}: safety", message=message,
            hardware_id="", values=[KeyValue(key=k, value=v) for k, v in values.items()]))

    def _law_name(self) -> str:
        law = self.supervisor.controller.controller
        return f"{law.name or 'custom'} ({law.law}, {law.method})"

    def deadline_ns(self) -> int:
        """Next status publication or, in sync 'latest', the next loop period (monotonic ns)."""
        if self.next_step_ns is not None:
            return min(self.next_status_ns, self.next_step_ns)
        return self.next_status_ns

    def on_deadline(self, now_ns: int, publisher: Any) -> None:
        """Publish the status when due; in sync 'latest', step the law once per period (watchdog included)."""
        if self.next_step_ns is not None and now_ns >= self.next_step_ns:
            self.next_step_ns += self.dt_ns * max(1, (now_ns - self.next_step_ns) // self.dt_ns + 1)
            self.publish(publisher, self.node.get_clock().now().nanoseconds, self.supervisor.step(now_ns))
        if now_ns >= self.next_status_ns:
            self.next_status_ns = now_ns + self.status_period_ns
            self.publish_status()
