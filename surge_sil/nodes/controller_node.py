"""controller_node: any controller preset (or explicit law + gains) as a discrete law at the loop rate.

For each sample k it waits for both r_k (/surge/reference) and y_m,k (/surge/measured_speed) with the
same stamp (buffered by stamp), computes u_k = C_d(e_k), e_k = r_k − y_m,k, with zero computational
delay, and publishes /surge/thrust_cmd stamped t_k. A non-finite error or output is never published:
the last finite command is held and the law's state is left untouched.

Run-time swaps: setting ``controller`` (a preset name, or ``custom`` for ``law`` + ``gains.*``), or
``discretization``, designs the new law first (refusing unknown names with the valid ones, and
unstable designs with the core's reason) and then switches bumplessly: the new law's state is chosen
so that it continues from the last command (DiscreteController.bumpless_from).

Safety (surge_sil/nodes/controller_safety.py over surge_sil/core/safety.py): limits and anti-windup,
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
from surge_sil.nodes.common import (
    BENCH_QOS,
    TOPIC_MEASURED_SPEED,
    TOPIC_REFERENCE,
    TOPIC_THRUST_CMD,
    BenchNode,
    SampleGrid,
    accept,
    check_finite,
    declare,
    declare_config,
    refuse,
    run_node,
)
from surge_sil.nodes.controller_safety import ControllerSafety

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
                           "matched readers /surge/thrust_cmd needs before the controller listens",
                           read_only=True, integer=(0, 1000))
        self.reference_lookahead = declare(self, "reference_lookahead", 0,
                                           "samples the reference source publishes ahead of /clock (its "
                                           "lookahead); r_k then proves only that t_(k - this) has come",
                                           read_only=True, integer=(0, 100_000))
        self.law = self.build_law(name, law, self._gains(), method)
        self.pending_law: DiscreteController | None = None
        self.safety = ControllerSafety(self, self.law, self.grid.dt, self.grid.dt_ns)
        self.references: dict[int, float] = {}
        self.measurements: dict[int, float] = {}
        self.next_sample = 0
        self.zeroed_sample = -1  # sample already answered with the watchdog's 0 N (real time)
        self.publisher = self.create_publisher(self.safety.command_message_type(), TOPIC_THRUST_CMD,
                                               BENCH_QOS)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._after_set_parameters)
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
    def _on_set_parameters(self, parameters: list[Parameter]) -> SetParametersResult:
        """Validate a change by designing the law it asks for; the swap happens after it is accepted."""
        changed = {p.name: p.value for p in parameters}
        for parameter in parameters:
            if parameter.name.startswith(GAINS_PREFIX):
                reason = check_finite(parameter)
                if reason:
                    return refuse(reason)
        if not ({"controller", "law", "discretization"} & changed.keys()
                or any(n.startswith(GAINS_PREFIX) for n in changed)):
            return accept()
        name = changed.get("controller", self.get_parameter("controller").value)
        law = changed.get("law", self.get_parameter("law").value)
        method = changed.get("discretization", self.get_parameter("discretization").value)
        gains = self._gains({n: v for n, v in changed.items() if n.startswith(GAINS_PREFIX)})
        if name != CUSTOM and "controller" not in changed and "discretization" not in changed:
            return accept()  # law/gains edits only matter to the custom controller
        try:
            if name == CUSTOM and law not in self.laws:
                raise UnknownNameError("controller law", law, self.laws)
            if method not in METHODS:
                raise UnknownNameError("discretization method", method, METHODS)
            self.pending_law = self.build_law(name, law, gains, method)
        except SurgeSilError as error:
            self.pending_law = None
            return refuse(str(error))
        return accept()

    def _after_set_parameters(self, parameters: list[Parameter]) -> None:
        if self.pending_law is None:
            return
        self.swap_law(self.pending_law)
        self.pending_law = None

    def swap_law(self, law: DiscreteController) -> None:
        """Switch to ``law`` without a bump: at the next step it continues from the last command."""
        self.safety.replace_law(law)
        self.law = law
        self.get_logger().info(f"switched at sample {self.next_sample} to {self.describe()}")

    # --- samples ---------------------------------------------------------------------------------
    def _listen(self) -> None:
        if self.safety.sync == "latest":
            self.safety.subscribe(TOPIC_REFERENCE, self.safety.on_latest_reference,
                                  TOPIC_MEASURED_SPEED, self.safety.on_latest_measurement)
        else:
            self.safety.subscribe(TOPIC_REFERENCE, self._on_reference,
                                  TOPIC_MEASURED_SPEED, self._on_measurement)

    def _store(self, stamp: int, value: float, buffer: dict[int, float], topic: str) -> None:
        k = self.grid.index(stamp)
        if k is None or k < self.next_sample:
            if k is not None and buffer is self.measurements:
                self.safety.late_measurement(stamp, value)
                return
            self.get_logger().warning(f"ignoring {topic} stamped {stamp} ns (off the grid or repeated)",
                                      throttle_duration_sec=1.0)
            return
        buffer[k] = value
        if k > self.next_sample:
            self._catch_up(k, buffer is self.measurements)
        while self.next_sample in self.references and self.next_sample in self.measurements:
            k = self.next_sample
            stamp = self.grid.stamp(k)
            self.follow_time(stamp)
            command = self.safety.update(stamp, self.references.pop(k), self.measurements.pop(k))
            if k != self.zeroed_sample:
                self.safety.publish(self.publisher, stamp, command)
            self.next_sample = k + 1

    def _catch_up(self, k: int, measured: bool) -> None:
        """Real time only: sample k arrived while an earlier one still waits for its measurement.

        A later measurement means the earlier ones were lost: skip them (counted as dropped "missing").
        A later reference (beyond ``reference_lookahead``: r_k published L samples early proves only that
        t_(k-L) has come) runs the watchdog at that time: once it trips, 0 N is commanded for that sample,
        which still takes its measurement if it comes (feeding the watchdog) but publishes nothing more.
        """
        if measured:
            while self.next_sample < k and self.next_sample not in self.measurements:
                self.references.pop(self.next_sample, None)
                self.safety.supervisor.measurement.drop("missing")
                self.next_sample += 1
            return
        k -= self.reference_lookahead
        if k <= self.next_sample:
            return
        zero = self.safety.watchdog_tick(self.grid.stamp(k))
        if zero is not None:
            for j in range(self.next_sample, k):
                self.references.pop(j, None)
            self.safety.publish(self.publisher, self.grid.stamp(k), zero)
            self.next_sample = self.zeroed_sample = k

    def _on_reference(self, stamp: int, value: float) -> None:
        self._store(stamp, value, self.references, TOPIC_REFERENCE)

    def _on_measurement(self, stamp: int, value: float) -> None:
        self._store(stamp, value, self.measurements, TOPIC_MEASURED_SPEED)

    # --- time-driven work ------------------------------------------------------------------------
    def deadline_ns(self) -> int | None:
        """Output-gate polling, ~/status, and in sync 'latest' the loop period."""
        gate = super().deadline_ns()
        own = self.safety.deadline_ns()
        return own if gate is None else min(gate, own)

    def on_deadline(self, now_ns: int) -> None:
        """Poll the output gate; publish ~/status; step the law in sync 'latest'."""
        super().on_deadline(now_ns)
        self.safety.on_deadline(now_ns, self.publisher)


def main(args: list[str] | None = None) -> int:
    """Entry point of ``controller_node``."""
    return run_node(ControllerNode, args)


if __name__ == "__main__":
    sys.exit(main())
