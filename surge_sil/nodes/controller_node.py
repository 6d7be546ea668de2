"""controller_node: any controller preset (or explicit law + gains) as a discrete law at the loop rate.

For each sample k it waits for both r_k (/surge/reference) and y_m,k (/surge/measured_speed) with the
same stamp (buffered by stamp), computes u_k = C_d(e_k), e_k = r_k − y_m,k, with zero computational
delay, and publishes /surge/thrust_cmd stamped t_k. A non-finite error or output is never published:
the last finite command is held and the law's state is left untouched.

Run-time swaps: setting ``controller`` (a preset name, or ``custom`` for ``law`` + ``gains.*``), or
``discretization``, designs the new law first (refusing unknown names with the valid ones, and
unstable designs with the core's reason) and then switches bumplessly: the new law's state is chosen
so that it continues from the last command (DiscreteController.bumpless_from).

Safety (surge_sil/nodes/controller_io.py over surge_sil/core/safety.py): limits and anti-windup,
validated inputs (NaN/inf, out of range, wrong frame_id: dropped and counted), a watchdog, arming via
``~/enable`` and ``~/status``. In real time (never in lockstep, where y_{k+1} cannot precede u_k) a
measurement that never came is skipped when a later one arrives, and a reference for a later sample
than the one waiting for its measurement runs the watchdog, which commands 0 N once it trips.

Managed node (rclpy.lifecycle, ``ros2 lifecycle get/set``): configure checks every parameter and designs
the law (a refusal logs its reason and stays unconfigured), activate arms it per ``start_armed`` and
starts stepping, deactivate publishes 0 N once and goes silent, cleanup releases inputs, output and law,
shutdown (from any state) publishes 0 N once if active, releases everything and ends the process with 0.
A stop by SIGINT/SIGTERM while active publishes 0 N once too in sync 'latest' (on the wall clock, a
vehicle); in sync 'stamp' every command answers a measurement's stamp, so a stop adds none.
``autostart`` (default true) configures and activates at start, so runs and launch need no manager.
"""

from __future__ import annotations

import functools
import sys
from collections.abc import Callable, Sequence
from typing import Any

from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.lifecycle import LifecycleNodeMixin, LifecycleState, TransitionCallbackReturn
from rclpy.parameter import Parameter

from surge_sil.core.config import ControllerSpec
from surge_sil.core.controllers import (
    METHODS,
    DiscreteController,
    available_laws,
    design,
    discretize,
    law_parameters,
)
from surge_sil.core.errors import SurgeSilError, UnknownNameError
from surge_sil.core.lti import prepare_sampling, sampled_store
from surge_sil.core.plant import sampled_plant
from surge_sil.core.safety import Command
from surge_sil.interface import TOPIC_CLOCK, TOPIC_MEASURED_SPEED, TOPIC_REFERENCE, TOPIC_THRUST_CMD
from surge_sil.nodes._rclpy_compat import destroy_lifecycle_state_machine
from surge_sil.nodes.base import STOP_ACK_TIMEOUT_S, BenchNode, SampleGrid, StampJoin, run_node
from surge_sil.nodes.controller_io import ControllerIO
from surge_sil.nodes.parameters import (
    StartupParameterError,
    accept,
    check_finite,
    declare,
    declare_config,
    guarded_check,
    refuse,
    refuse_unknown_command_line_parameters,
)
from surge_sil.nodes.wire import BENCH_QOS, REALTIME_QOS

CUSTOM = "custom"
GAINS_PREFIX = "gains."
SUCCESS = TransitionCallbackReturn.SUCCESS
FAILURE = TransitionCallbackReturn.FAILURE


class ControllerNode(LifecycleNodeMixin, BenchNode):
    """u_k = C_d(r_k − y_m,k) for every sample, with bumpless run-time swaps of the law; a managed node."""

    def __init__(self, command_line: Sequence[str] = (), **node_kwargs: Any) -> None:
        """``command_line``: argv, whose ``-p`` names must be this node's (before autostart)."""
        BenchNode.__init__(self, "controller_node", **node_kwargs)
        LifecycleNodeMixin.__init__(self, enable_communication_interface=True)
        self.state_label = "unconfigured"  # our own record of the lifecycle state (set by the callbacks)
        self.config = declare_config(self, presets=True)
        self.grid = SampleGrid(self.config)
        presets = self.config.controllers
        name = declare(
            self, "controller", next(iter(presets), CUSTOM), f"preset name, or '{CUSTOM}' for law + gains.*"
        )
        self.laws = list(available_laws())
        start = presets.get(name)
        default_law = start.law if start else "pid"
        declare(
            self,
            "law",
            default_law,
            f"law used when controller is '{CUSTOM}', refused with a preset (one of: {', '.join(self.laws)})",
        )
        self.gain_defaults = self._declare_gains(start)
        declare(
            self, "discretization", "tustin", f"continuous -> discrete mapping (one of: {', '.join(METHODS)})"
        )
        self.expected_readers = declare(
            self,
            "expected_subscribers",
            1,
            f"matched readers {TOPIC_THRUST_CMD} needs before the controller listens",
            read_only=True,
            integer=(0, 1000),
        )
        self.reference_lookahead = declare(
            self,
            "reference_lookahead",
            0,
            f"samples the reference source publishes ahead of {TOPIC_CLOCK} "
            "(its lookahead); r_k then proves only that t_(k - this) has come",
            read_only=True,
            integer=(0, 100_000),
        )
        self.declare_exit_after_sample()
        autostart = declare(
            self,
            "autostart",
            True,
            "configure and activate at start (no lifecycle manager); false: wait for "
            "`ros2 lifecycle set /controller_node configure`",
            read_only=True,
        )
        self.io = ControllerIO(self, self.grid.dt, self.grid.dt_ns, lambda: self.state_label)
        self.law: DiscreteController | None = None
        self.publisher: Any = None
        self.inputs: list[Any] = []
        self.join = StampJoin([TOPIC_REFERENCE, TOPIC_MEASURED_SPEED])
        self.zeroed_sample = -1  # sample already answered with the watchdog's 0 N (real time)
        self.resync = False  # after a manual activate: the first sample seen starts the join
        self.refusal: SurgeSilError | None = None
        self._guard_change_state()
        self.add_on_set_parameters_callback(self._validate_parameters)
        self.add_post_set_parameters_callback(self._apply_parameters)
        refuse_unknown_command_line_parameters(self, command_line)
        self.command_line_checked = True
        # law and gains.* as given, where they differ from the start preset's (which they start with)
        defaults = {"law": default_law, **{GAINS_PREFIX + k: v for k, v in self.gain_defaults.items()}}
        given = [n for n in self._law_choices() if self.get_parameter(n).value != defaults[n]]
        reason = self._ignored(given, name, self.get_parameter("law").value)
        if reason:
            raise StartupParameterError(f"parameter {reason}; give -p controller:={CUSTOM} or drop it")
        self.autostarting = bool(autostart)
        if self.autostarting:
            if self.trigger_configure() != SUCCESS:
                raise self.refusal or StartupParameterError("configure failed")
            self.trigger_activate()
            self.autostarting = False

    # --- lifecycle -------------------------------------------------------------------------------
    def _guard_change_state(self) -> None:
        """Answer ``~/change_state`` with success false for a transition the state does not have.

        rclpy's handler raises for it (a raw client, not ``ros2 lifecycle set``, can ask), which would end
        the spin loop; guarded, the node logs one line and stays in its state.
        """
        for service in self.services:
            if service.srv_name.endswith("/change_state"):
                handle = service.callback

                def guarded(request: Any, response: Any, handle: Callable[..., Any] = handle) -> Any:
                    try:
                        return handle(request, response)
                    except Exception as error:  # noqa: BLE001 - rclpy raises RCLError (not public) here
                        transition = request.transition.label or request.transition.id
                        self.get_logger().warning(
                            f"transition {transition!r} refused in state {self.state_label}: {error}"
                        )
                        response.success = False
                        return response

                service.callback = guarded

    def _refuse(self, transition: str, error: SurgeSilError) -> TransitionCallbackReturn:
        """Keep the reason; log it in one line (autostart: run_node prints it as the process's error)."""
        self.refusal = error
        if not self.autostarting:
            self.get_logger().error(f"{transition} refused: {error}")
        return FAILURE

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Check every parameter, design the law, create the command output (inputs once it is matched)."""
        try:
            self.law = self._configured_law()
            self.io.configure(self.law)
        except SurgeSilError as error:
            self.law = None
            self.io.release(f"configure refused: {error}")
            return self._refuse("configure", error)
        if not self.reference_lookahead:
            # On wall-clock pacing a live change of law (a new preset or gains) must take milliseconds,
            # not a scipy import: that stalled the loop and tripped the watchdog. Only lockstep sends
            # references ahead, and there a stall pauses the run, which its stamp-based watchdog never sees.
            prepare_sampling()
        self._fill_sampled_cache(self.law.method)
        # sync 'latest' (real time, a vehicle): a slow reader of the command must never stall the loop
        qos = BENCH_QOS if self.io.sync == "stamp" else REALTIME_QOS
        self.publisher = self.create_publisher(self.io.command_message_type(), TOPIC_THRUST_CMD, qos)
        self.join = StampJoin([TOPIC_REFERENCE, TOPIC_MEASURED_SPEED])
        self.open_when_matched([self.publisher], self.expected_readers, self._listen)
        if self.publisher.get_subscription_count() < self.expected_readers:
            inputs = " and ".join(self.resolve_topic_name(t) for t in (TOPIC_MEASURED_SPEED, TOPIC_REFERENCE))
            self.get_logger().info(
                f"waiting for {self.expected_readers} matched reader(s) of {self.publisher.topic_name} "
                f"before subscribing to {inputs} (expected_subscribers; 0 = subscribe at once)"
            )
        self.state_label = "inactive"
        self.get_logger().info(f"controller {self.describe()}")
        return SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Arm per ``start_armed`` and start stepping and publishing."""
        self.io.activate()
        self.zeroed_sample = -1
        self.resync = not self.autostarting
        self.state_label = "active"
        if not self.autostarting:
            self.get_logger().info(f"activated ({'armed' if self.io.supervisor.armed else 'disarmed'})")
        return SUCCESS

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Publish 0 N once, then nothing until activated again."""
        self._publish_zero()
        self.io.deactivate()
        self.state_label = "inactive"
        self.get_logger().info("deactivated: 0 N published once, silent now")
        return SUCCESS

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Release inputs, command output and law: back to unconfigured."""
        self._release()
        self.get_logger().info("cleaned up: inputs, output and law released")
        return SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        """From any state: 0 N once if active, release everything, end the process (exit 0)."""
        if self.state_label == "active":
            self._publish_zero()
            self.wait_for_acks(STOP_ACK_TIMEOUT_S)  # _release destroys the publisher: the 0 N must be out
        self._release()
        self.state_label = "finalized"
        self.get_logger().info(f"shut down from {state.label}")
        self.finished = True  # run_node ends the process
        return SUCCESS

    def end_run(self) -> None:
        """The process ends (a signal, a failure) while active in sync 'latest': 0 N once, as deactivate.

        run_node then lets the readers acknowledge it. In sync 'stamp' (``surge-sil run``, either mode) every
        command answers a measurement's stamp, so nothing more is published.
        """
        if self.state_label == "active" and self.io.sync == "latest":
            self._publish_zero()
            self.get_logger().info("stopping: 0 N published once")

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        """An unexpected error in a transition: release everything and go back to unconfigured."""
        self.get_logger().error(f"error in a transition from {state.label}: released, unconfigured")
        self._release()
        return SUCCESS

    def _release(self) -> None:
        self.cancel_gates()
        for subscription in self.inputs:
            self.destroy_subscription(subscription)
        self.inputs = []
        if self.publisher is not None:
            self.destroy_publisher(self.publisher)
            self.publisher = None
        self.io.release()
        self.law = None
        self.state_label = "unconfigured"

    def destroy_node(self) -> None:
        """Destroy the node and its lifecycle state machine, which holds the node and its DDS participant."""
        super().destroy_node()
        destroy_lifecycle_state_machine(self)

    def _publish_zero(self) -> None:
        """0 N once: stamped for the sample the plant waits for (sync 'stamp'), or now (sync 'latest')."""
        stamp = self.grid.stamp(self.join.next) if self.io.sync == "stamp" else self.io.now_ns()
        self.io.publish(self.publisher, stamp, Command(0.0, 0.0, reason="inactive"))

    def _configured_law(self) -> DiscreteController:
        """The law configure designs, after checking its names and gains; SurgeSilError says what is wrong."""
        name, law, method = (self.get_parameter(n).value for n in ("controller", "law", "discretization"))
        self._check_names({"controller": name, "law": law, "discretization": method})
        gains = self._gains()
        for key, value in gains.items():
            reason = check_finite(Parameter(GAINS_PREFIX + key, value=value))
            if reason:
                raise StartupParameterError(f"parameter {reason}")
        given = {k: v for k, v in gains.items() if v != self.gain_defaults.get(k)}
        reason = self._gain_problem(given, {**gains, **self.gain_defaults})
        if reason:
            raise StartupParameterError(reason)
        return self.build_law(name, law, gains, method)

    # --- law -------------------------------------------------------------------------------------
    def _declare_gains(self, start: ControllerSpec | None) -> dict[str, float]:
        """``gains.<name>`` for every parameter of every law; defaults from the start preset, then others."""
        defaults: dict[str, float] = {}
        for spec in ([start] if start else []) + list(self.config.controllers.values()):
            for key, value in spec.params.items():
                defaults.setdefault(key, value)
        declared: dict[str, float] = {}
        for law in self.laws:
            for key, text in law_parameters(law).items():
                name = GAINS_PREFIX + key
                if key in declared:
                    continue
                declared[key] = float(defaults.get(key, 0.0))
                description = f"{law}: {text} (controller '{CUSTOM}' with a law using it, else refused)"
                descriptor = ParameterDescriptor(name=name, description=description, dynamic_typing=True)
                self.declare_parameter(name, declared[key], descriptor)
        return declared

    def _gains(self, overrides: dict[str, Any] | None = None) -> dict[str, float]:
        names = self.list_parameters([GAINS_PREFIX.rstrip(".")], 1).names
        gains = {name[len(GAINS_PREFIX) :]: self.get_parameter(name).value for name in names}
        for name, value in (overrides or {}).items():
            gains[name[len(GAINS_PREFIX) :]] = value
        return gains

    def _gain_problem(self, changed: dict[str, float], before: dict[str, float]) -> str | None:
        """Why gains ``changed`` (name -> value) break a law they belong to, whatever preset is active.

        Each law using a changed gain is designed with it; it is refused when that design fails and the
        same law designed with the ``before`` gains did not (a law that never designs is not its fault).
        """
        after = {**before, **changed}
        for law in self.laws:
            keys = law_parameters(law)
            if not changed.keys() & keys.keys():
                continue
            reason = self._design_problem(law, {k: after[k] for k in keys if k in after})
            if reason and not self._design_problem(law, {k: before[k] for k in keys if k in before}):
                names = ", ".join(GAINS_PREFIX + k for k in sorted(changed.keys() & keys.keys()))
                return f"{names}: {reason} (gains are checked for every law using them, whatever the preset)"
        return None

    def _design_problem(self, law: str, params: dict[str, float]) -> str | None:
        try:
            design(ControllerSpec(name=CUSTOM, law=law, params=params), self.config.plant)
        except SurgeSilError as error:
            return str(error)
        return None

    def _law_choices(self) -> list[str]:
        """``law`` and every ``gains.*``: the parameters only controller ``custom`` uses."""
        return ["law", *self.list_parameters([GAINS_PREFIX.rstrip(".")], 1).names]

    def _ignored(self, names: list[str], controller: str, law: str) -> str | None:
        """Why setting ``names`` (``law``, ``gains.*``) would change nothing with ``controller`` and ``law``.

        None when each is used (or a name is unknown, refused for itself). Only controller ``custom`` reads
        them, and of the gains only its law's.
        """
        if not names or controller not in (*self.config.controllers, CUSTOM) or law not in self.laws:
            return None
        if controller != CUSTOM:
            return f"{', '.join(names)}: ignored unless controller is '{CUSTOM}' (it is '{controller}')"
        used = {GAINS_PREFIX + key for key in law_parameters(law)}
        unused = [n for n in names if n != "law" and n not in used]
        if unused:
            return f"{', '.join(unused)}: ignored by law '{law}' (its gains: {', '.join(sorted(used))})"
        return None

    def _check_names(self, values: dict[str, Any]) -> None:
        """UnknownNameError for a controller, law or discretization that does not exist."""
        if "controller" in values and values["controller"] not in (*self.config.controllers, CUSTOM):
            raise UnknownNameError("controller", values["controller"], [*self.config.controllers, CUSTOM])
        if "law" in values and values["law"] not in self.laws:
            raise UnknownNameError("controller law", values["law"], self.laws)
        if "discretization" in values and values["discretization"] not in METHODS:
            raise UnknownNameError("discretization method", values["discretization"], METHODS)

    def build_law(self, name: str, law: str, gains: dict[str, float], method: str) -> DiscreteController:
        """Design and discretise preset ``name`` (or ``custom`` = law + gains); SurgeSilError says why not."""
        if name == CUSTOM:
            accepted = law_parameters(law)
            params = {k: float(gains[k]) for k in accepted if k in gains}
            spec = ControllerSpec(name=CUSTOM, law=law, params=params)
        elif name in self.config.controllers:
            spec = self.config.controllers[name]
        else:
            raise UnknownNameError("controller", name, [*self.config.controllers, CUSTOM])
        return self._discretized(spec, method)

    def _discretized(self, spec: ControllerSpec, method: str) -> DiscreteController:
        plant = self.config.plant
        return discretize(design(spec, plant), self.grid.dt, method, plant=sampled_plant(plant))

    def _fill_sampled_cache(self, method: str) -> None:
        """Sample the other presets too (~1 ms each) once scipy is imported anyway (a cache miss).

        The next runs of this machine (``--controller all``, a campaign) then start without scipy.
        """
        if sampled_store() is None or "scipy.linalg" not in sys.modules:
            return
        for name, spec in self.config.controllers.items():
            if name != self.law.name:
                try:
                    self._discretized(spec, method)
                except SurgeSilError:
                    pass  # validate_designs refused it already, or it cannot be sampled: not cached

    def describe(self) -> str:
        """'name (law, method): params' of the running law."""
        law = self.law
        params = ", ".join(f"{k}={v:g}" for k, v in law.params.items())
        return f"{law.name or CUSTOM} ({law.law}, {law.method}): {params}"

    # --- parameters ------------------------------------------------------------------------------
    def _requested_law(self, parameters: list[Parameter]) -> DiscreteController | None:
        """The law a change asks for, designed (None when it leaves the law alone); SurgeSilError: why not.

        A pure function of the node's parameters with ``parameters`` applied: the validate callback calls
        it to refuse a bad design, the apply callback calls it again for the law to swap in. Unconfigured
        there is no law to swap (configure designs it).
        """
        changed = {p.name: p.value for p in parameters}
        if self.law is None or not (
            {"controller", "law", "discretization"} & changed.keys()
            or any(n.startswith(GAINS_PREFIX) for n in changed)
        ):
            return None
        name = changed.get("controller", self.get_parameter("controller").value)
        law = changed.get("law", self.get_parameter("law").value)
        method = changed.get("discretization", self.get_parameter("discretization").value)
        gains = self._gains({n: v for n, v in changed.items() if n.startswith(GAINS_PREFIX)})
        if name != CUSTOM and "controller" not in changed and "discretization" not in changed:
            return None  # law/gains edits only matter to the custom controller
        self._check_names({"law": law, "discretization": method})
        return self.build_law(name, law, gains, method)

    @guarded_check
    def _validate_parameters(self, parameters: list[Parameter]) -> SetParametersResult:
        """The one check of a change: nothing ignored, finite gains good for their laws, fitting limits."""
        changed = {p.name: p.value for p in parameters}
        try:
            self._check_names(changed)
        except SurgeSilError as error:
            return refuse(str(error))
        controller = changed.get("controller", self.get_parameter("controller").value)
        law = changed.get("law", self.get_parameter("law").value)
        edited = [
            n for n in self._law_choices() if n in changed and changed[n] != self.get_parameter(n).value
        ]
        reason = self._ignored(edited, controller, law)
        if reason:
            return refuse(f"{reason}; set controller and law first, or in the same call")
        gains = {}
        for parameter in parameters:
            if parameter.name.startswith(GAINS_PREFIX):
                reason = check_finite(parameter)
                if reason:
                    return refuse(reason)
                gains[parameter.name[len(GAINS_PREFIX) :]] = float(parameter.value)
        reason = self._gain_problem(gains, self._gains()) if gains else None
        if reason:
            return refuse(reason)
        try:
            law = self._requested_law(parameters)
        except SurgeSilError as error:
            return refuse(str(error))
        reason = self.io.check(parameters, law)
        return refuse(reason) if reason else accept()

    def _apply_parameters(self, parameters: list[Parameter]) -> None:
        """The one apply of an accepted change: the new law (bumpless), then limits, ranges and options."""
        law = self._requested_law(parameters)  # the parameters are set now; validated, so it designs
        if law is not None:
            self.swap_law(law)
        self.io.apply(parameters)

    def swap_law(self, law: DiscreteController) -> None:
        """Switch to ``law`` without a bump: at the next step it continues from the last command."""
        self.io.replace_law(law)
        self.law = law
        self.get_logger().info(f"switched at sample {self.join.next} to {self.describe()}")

    # --- samples ---------------------------------------------------------------------------------
    def _listen(self) -> None:
        if self.io.sync == "latest":
            self.inputs = self.io.subscribe(
                TOPIC_REFERENCE,
                self._while_active(self.io.on_latest_reference),
                TOPIC_MEASURED_SPEED,
                self._while_active(self.io.on_latest_measurement),
            )
        else:
            self.inputs = self.io.subscribe(
                TOPIC_REFERENCE, self._on_reference, TOPIC_MEASURED_SPEED, self._on_measurement
            )

    def _while_active(self, deliver: Callable[[int, float], None]) -> Callable[[int, float], None]:
        def gated(stamp: int, value: float) -> None:
            if self.state_label == "active":
                deliver(stamp, value)

        return gated

    def _store(self, stamp: int, value: float, topic: str) -> None:
        if self.state_label != "active":
            return  # inputs of an inactive controller are not stepped
        join = self.join
        k = self.grid.index(stamp)
        if self.resync and k is not None:
            self.resync = False
            join.skip_to(max(k, join.next))
        if k is None or not join.put(topic, k, value):
            if k is not None and topic == TOPIC_MEASURED_SPEED:
                self.io.late_measurement(stamp, value)
                return
            self.get_logger().warning(
                f"ignoring {topic} stamped {stamp} ns (off the grid or repeated)", throttle_duration_sec=1.0
            )
            return
        if k > join.next:
            self._catch_up(k, topic == TOPIC_MEASURED_SPEED)
        while join.ready():
            k, (reference, measurement) = join.take()
            stamp = self.grid.stamp(k)
            self.follow_time(stamp)
            command = self.io.update(stamp, reference, measurement)
            if k != self.zeroed_sample:
                self.io.publish(self.publisher, stamp, command)
            self.sent_sample(k)

    def _catch_up(self, k: int, measured: bool) -> None:
        """Real time only: sample k arrived while an earlier one still waits for its measurement.

        A later measurement means the earlier ones were lost: skip them (counted as dropped "missing").
        A later reference (beyond ``reference_lookahead``: r_k published L samples early proves only that
        t_(k-L) has come) runs the watchdog at that time: once it trips, 0 N is commanded for that sample,
        which still takes its measurement if it comes (feeding the watchdog) but publishes nothing more.
        """
        join = self.join
        if measured:
            first = join.next
            while join.next < k and not join.has(TOPIC_MEASURED_SPEED, join.next):
                self.io.supervisor.measurement.drop("missing")
                join.next += 1
            if join.next > first:
                join.skip_to(join.next)  # drop the skipped samples' references
            return
        k -= self.reference_lookahead
        if k <= join.next:
            return
        zero = self.io.watchdog_tick(self.grid.stamp(k))
        if zero is not None:
            self.io.publish(self.publisher, self.grid.stamp(k), zero)
            join.skip_to(k)
            self.zeroed_sample = k

    def _on_reference(self, stamp: int, value: float) -> None:
        self._store(stamp, value, TOPIC_REFERENCE)

    def _on_measurement(self, stamp: int, value: float) -> None:
        self._store(stamp, value, TOPIC_MEASURED_SPEED)

    # --- time-driven work ------------------------------------------------------------------------
    def deadline_ns(self) -> int | None:
        """Output-gate polling, ~/status, and in sync 'latest' the loop period."""
        due = [t for t in (super().deadline_ns(), self.io.deadline_ns()) if t is not None]
        return min(due) if due else None

    def on_deadline(self, now_ns: int) -> None:
        """Poll the output gate; publish ~/status; step the law in sync 'latest'."""
        super().on_deadline(now_ns)
        self.io.on_deadline(now_ns, self.publisher)


def main(args: list[str] | None = None) -> int:
    """Entry point of ``controller_node``."""
    return run_node(functools.partial(ControllerNode, sys.argv if args is None else args), args)


if __name__ == "__main__":
    sys.exit(main())
