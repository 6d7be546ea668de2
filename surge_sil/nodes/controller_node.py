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
"""

from __future__ import annotations

import sys
from typing import Any

from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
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
from surge_sil.interface import TOPIC_CLOCK, TOPIC_MEASURED_SPEED, TOPIC_REFERENCE, TOPIC_THRUST_CMD
from surge_sil.nodes.base import BenchNode, SampleGrid, StampJoin, run_node
from surge_sil.nodes.controller_io import ControllerIO
from surge_sil.nodes.parameters import accept, check_finite, declare, declare_config, refuse
from surge_sil.nodes.wire import BENCH_QOS

CUSTOM = "custom"
GAINS_PREFIX = "gains."


class ControllerNode(BenchNode):
    """u_k = C_d(r_k − y_m,k) for every sample, with bumpless run-time swaps of the law."""

    def __init__(self, **node_kwargs: Any) -> None:
        super().__init__("controller_node", **node_kwargs)
        self.config = declare_config(self, presets=True)
        self.grid = SampleGrid(self.config)
        presets = self.config.controllers
        first = next(iter(presets), CUSTOM)
        name = declare(self, "controller", first, f"preset name, or '{CUSTOM}' for law + gains.*")
        start = presets.get(name)
        self.laws = list(available_laws())
        law = declare(self, "law", start.law if start else "pid",
                      f"law used when controller is '{CUSTOM}'", choices=self.laws)
        self._declare_gains(start)
        method = declare(self, "discretization", "tustin", "continuous -> discrete mapping", choices=METHODS)
        expected = declare(self, "expected_subscribers", 1,
                           f"matched readers {TOPIC_THRUST_CMD} needs before the controller listens",
                           read_only=True, integer=(0, 1000))
        self.reference_lookahead = declare(self, "reference_lookahead", 0,
                                           f"samples the reference source publishes ahead of {TOPIC_CLOCK} "
                                           "(its lookahead); r_k then proves only that t_(k - this) has come",
                                           read_only=True, integer=(0, 100_000))
        self.law = self.build_law(name, law, self._gains(), method)
        self.io = ControllerIO(self, self.law, self.grid.dt, self.grid.dt_ns)
        self.join = StampJoin([TOPIC_REFERENCE, TOPIC_MEASURED_SPEED])
        self.zeroed_sample = -1  # sample already answered with the watchdog's 0 N (real time)
        self.publisher = self.create_publisher(self.io.command_message_type(), TOPIC_THRUST_CMD, BENCH_QOS)
        self.add_on_set_parameters_callback(self._validate_parameters)
        self.add_post_set_parameters_callback(self._apply_parameters)
        self.open_when_matched([self.publisher], expected, self._listen)
        self.get_logger().info(f"controller {self.describe()}")

    # --- law -------------------------------------------------------------------------------------
    def _declare_gains(self, start: ControllerSpec | None) -> None:
        """``gains.<name>`` for every parameter of every law; defaults from the start preset, then others."""
        defaults: dict[str, float] = {}
        for spec in ([start] if start else []) + list(self.config.controllers.values()):
            for key, value in spec.params.items():
                defaults.setdefault(key, value)
        for law in self.laws:
            for key, text in law_parameters(law).items():
                name = GAINS_PREFIX + key
                if self.has_parameter(name):
                    continue
                description = f"{law}: {text} (controller '{CUSTOM}')"
                descriptor = ParameterDescriptor(name=name, description=description, dynamic_typing=True)
                self.declare_parameter(name, float(defaults.get(key, 0.0)), descriptor)

    def _gains(self, overrides: dict[str, Any] | None = None) -> dict[str, float]:
        names = self.list_parameters([GAINS_PREFIX.rstrip(".")], 1).names
        gains = {name[len(GAINS_PREFIX):]: self.get_parameter(name).value for name in names}
        for name, value in (overrides or {}).items():
            gains[name[len(GAINS_PREFIX):]] = value
        return gains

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
        return discretize(design(spec, self.config.plant), self.grid.dt, method)

    def describe(self) -> str:
        """'name (law, method): params' of the running law."""
        law = self.law
        params = ", ".join(f"{k}={v:g}" for k, v in law.params.items())
        return f"{law.name or CUSTOM} ({law.law}, {law.method}): {params}"

    # --- parameters ------------------------------------------------------------------------------
    def _requested_law(self, parameters: list[Parameter]) -> DiscreteController | None:
        """The law a change asks for, designed (None when it leaves the law alone); SurgeSilError: why not.

        A pure function of the node's parameters with ``parameters`` applied: the validate callback calls
        it to refuse a bad design, the apply callback calls it again for the law to swap in.
        """
        changed = {p.name: p.value for p in parameters}
        if not ({"controller", "law", "discretization"} & changed.keys()
                or any(n.startswith(GAINS_PREFIX) for n in changed)):
            return None
        name = changed.get("controller", self.get_parameter("controller").value)
        law = changed.get("law", self.get_parameter("law").value)
        method = changed.get("discretization", self.get_parameter("discretization").value)
        gains = self._gains({n: v for n, v in changed.items() if n.startswith(GAINS_PREFIX)})
        if name != CUSTOM and "controller" not in changed and "discretization" not in changed:
            return None  # law/gains edits only matter to the custom controller
        if name == CUSTOM and law not in self.laws:
            raise UnknownNameError("controller law", law, self.laws)
        if method not in METHODS:
            raise UnknownNameError("discretization method", method, METHODS)
        return self.build_law(name, law, gains, method)

    def _validate_parameters(self, parameters: list[Parameter]) -> SetParametersResult:
        """The one check of a change: finite gains, a law that can be designed, limits that fit it."""
        for parameter in parameters:
            if parameter.name.startswith(GAINS_PREFIX):
                reason = check_finite(parameter)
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
        self.io.apply(parameters, None)

    def swap_law(self, law: DiscreteController) -> None:
        """Switch to ``law`` without a bump: at the next step it continues from the last command."""
        self.io.replace_law(law)
        self.law = law
        self.get_logger().info(f"switched at sample {self.join.next} to {self.describe()}")

    # --- samples ---------------------------------------------------------------------------------
    def _listen(self) -> None:
        if self.io.sync == "latest":
            self.io.subscribe(TOPIC_REFERENCE, self.io.on_latest_reference,
                                  TOPIC_MEASURED_SPEED, self.io.on_latest_measurement)
        else:
            self.io.subscribe(TOPIC_REFERENCE, self._on_reference,
                                  TOPIC_MEASURED_SPEED, self._on_measurement)

    def _store(self, stamp: int, value: float, topic: str) -> None:
        join = self.join
        k = self.grid.index(stamp)
        if k is None or not join.put(topic, k, value):
            if k is not None and topic == TOPIC_MEASURED_SPEED:
                self.io.late_measurement(stamp, value)
                return
            self.get_logger().warning(f"ignoring {topic} stamped {stamp} ns (off the grid or repeated)",
                                      throttle_duration_sec=1.0)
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
        gate = super().deadline_ns()
        own = self.io.deadline_ns()
        return own if gate is None else min(gate, own)

    def on_deadline(self, now_ns: int) -> None:
        """Poll the output gate; publish ~/status; step the law in sync 'latest'."""
        super().on_deadline(now_ns)
        self.io.on_deadline(now_ns, self.publisher)


def main(args: list[str] | None = None) -> int:
    """Entry point of ``controller_node``."""
    return run_node(ControllerNode, args)


if __name__ == "__main__":
    sys.exit(main())
