"""Actuator limits, anti-windup, input validation, watchdog and arming around a discrete controller.

Pure Python (no rclpy) so the same safety logic runs in the controller node, in tests and offline.
Everything is off by default: with default ``ActuatorLimits`` a ``SafeController`` returns exactly
``controller.step(e)``, so the paper presets keep the study's numbers.

Command chain at each step (u_unsat = the law's output):

    u_sat = clip(u_unsat, u_min, u_max)                      saturation
    u_lim = clip(u_sat, u_last - rate·dt, u_last + rate·dt)  slew-rate limit (u_last: previous u_lim)
    u_out = 0 if |u_lim| < deadband else u_lim               command deadband (output only)

Anti-windup sees u_lim (saturation and slew are limits the law must not wind against; the deadband only
masks small commands on the way out, so the law keeps integrating to push through it). Strategies use
control_toolbox's names:

- PID (parallel form, integrator state i): ``back_calculation`` adds dt·(u_lim − u_unsat)/T_t to the
  integrator after each step (T_t = ``tracking_time_constant``; 0 picks control_toolbox's default
  √(kd/ki) if kd ≠ 0 else kp/ki); ``conditional_integration`` freezes the integrator while the command
  is limited and e·u_unsat > 0; ``none`` integrates freely. A PID without integral action (ki = 0) has
  nothing to wind up: as in control_toolbox, its state advances unchanged.
- State-space laws (MRC, IMC, any (A, B, C, D) realisation without a separate integrator state):
  ``back_calculation`` is the Hanus conditioning technique — while limited, the state advances with the
  error that would have produced the applied command, e + κ·(u_lim − u_unsat)/D, κ = min(1, dt/T_t)
  (T_t = 0 → κ = 1: full conditioning); ``conditional_integration`` conditions (κ = 1) only while the
  error drives further into the limit (e·u_unsat > 0), like the PID rule, and advances freely otherwise.
  Both need D ≠ 0 and the conditioned dynamics A − κ·B·C/D stable (their eigenvalues are the law's
  zeros for κ = 1), else the limits are refused. Holding the whole state while limited was tried and
  rejected: it freezes the law mid-transient and replays it on leaving the limit (128 % overshoot for
  ``mrc`` at the T200 limits, against 0 % with no anti-windup).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from surge_sil.core.errors import ConfigError

if TYPE_CHECKING:
    from surge_sil.core.controllers.base import DiscreteController

ANTIWINDUP_STRATEGIES = ("none", "back_calculation", "conditional_integration")
DROP_REASONS = ("non_finite", "out_of_range", "frame_id", "missing")

# DiagnosticStatus levels (diagnostic_msgs/DiagnosticStatus OK, WARN, ERROR), kept numeric here.
LEVEL_OK, LEVEL_WARN, LEVEL_ERROR = 0, 1, 2


def real_number(value: Any, key: str) -> float:
    """Return ``value`` as a float if it is a real number (not bool, not NaN), else raise ConfigError."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(f"must be a number, got {type(value).__name__} {value!r}", key=key)
    number = float(value)
    if math.isnan(number):
        raise ConfigError("must not be NaN", key=key)
    return number


@dataclass(frozen=True)
class ActuatorLimits:
    """Saturation [u_min, u_max] N, slew-rate limit N/s (0 = off), deadband N (0 = off), anti-windup."""

    u_min: float = -math.inf
    u_max: float = math.inf
    slew_rate: float = 0.0
    deadband: float = 0.0
    antiwindup: str = "none"
    tracking_time_constant: float = 0.0

    def __post_init__(self) -> None:
        u_min, u_max = real_number(self.u_min, "u_min"), real_number(self.u_max, "u_max")
        if not u_min <= 0.0 <= u_max or u_min == u_max:
            raise ConfigError(
                f"need u_min <= 0 <= u_max and u_min < u_max (0 N must be allowed), got [{u_min}, {u_max}]",
                key="u_min/u_max",
            )
        for key in ("slew_rate", "deadband", "tracking_time_constant"):
            number = real_number(getattr(self, key), key)
            if not math.isfinite(number) or number < 0.0:
                raise ConfigError(f"must be finite and >= 0 (0 = off/default), got {number}", key=key)
            object.__setattr__(self, key, number)
        for side, way, limit in (("u_max", "forward", u_max), ("u_min", "reverse", u_min)):
            if limit != 0.0 and self.deadband > abs(limit):  # u_min = 0: a one-way thruster, nothing masked
                raise ConfigError(
                    f"{self.deadband:g} N is above |{side}| {abs(limit):g} N: every {way} command would be "
                    f"sent as 0 N; need deadband <= |{side}|",
                    key="deadband",
                )
        if self.antiwindup not in ANTIWINDUP_STRATEGIES:
            raise ConfigError(
                f"unknown strategy {self.antiwindup!r}; valid: {', '.join(ANTIWINDUP_STRATEGIES)}",
                key="antiwindup",
            )
        object.__setattr__(self, "u_min", u_min)
        object.__setattr__(self, "u_max", u_max)

    @property
    def limiting(self) -> bool:
        """True when saturation or the slew-rate limit can change the law's command."""
        return math.isfinite(self.u_min) or math.isfinite(self.u_max) or self.slew_rate > 0.0

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any]) -> ActuatorLimits:
        """Build from a parameter mapping (unknown keys refused so typos do not pass silently)."""
        unknown = sorted(set(values) - set(cls.__dataclass_fields__))
        if unknown:
            valid = ", ".join(cls.__dataclass_fields__)
            raise ConfigError(f"unknown limit parameter(s) {', '.join(unknown)}; valid: {valid}")
        return cls(**values)


def default_tracking_time_constant(kp: float, ki: float, kd: float) -> float:
    """control_toolbox's default back-calculation T_t: √(kd/ki) if kd ≠ 0, else kp/ki (needs ki ≠ 0)."""
    if ki == 0.0:
        raise ConfigError("back_calculation needs integral action (ki != 0)", key="tracking_time_constant")
    return math.sqrt(kd / ki) if kd != 0.0 else kp / ki


@dataclass(frozen=True)
class Command:
    """One step's result: the command to send and why it is what it is."""

    u: float
    u_unsat: float
    limited: str = ""  # "", "u_max", "u_min", "slew"
    reason: str = "ok"  # ok, disarmed, watchdog, no_measurement, no_reference, held, non_finite


def _realisation(law: DiscreteController) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """(A, B, C, D) of the law's discrete realisation, with B and C as 1-D arrays."""
    system = law.system
    return system.a, system.b[:, 0], system.c[0], float(system.d[0, 0])


class SafeController:
    """A DiscreteController behind saturation, slew-rate limit, deadband and anti-windup (composition)."""

    def __init__(
        self, controller: DiscreteController, dt: float, limits: ActuatorLimits | None = None
    ) -> None:
        if not dt > 0.0:
            raise ConfigError(f"dt must be > 0, got {dt}", key="dt")
        self.dt = float(dt)
        self._controller = controller
        self._limits = ActuatorLimits()
        self._kappa = 1.0
        self._tracking = 0.0
        self._pending: DiscreteController | None = None
        self.u_last = 0.0
        self.limited_steps = 0
        self.set_limits(limits or ActuatorLimits())

    @property
    def controller(self) -> DiscreteController:
        """The law that the next step uses (a pending replacement if there is one)."""
        return self._pending or self._controller

    @property
    def limits(self) -> ActuatorLimits:
        """The limits in force."""
        return self._limits

    def set_limits(self, limits: ActuatorLimits, controller: DiscreteController | None = None) -> None:
        """Apply ``limits`` if its anti-windup works on the law; ConfigError keeps the old limits."""
        self._tracking, self._kappa = self._antiwindup_constants(limits, controller or self.controller)
        self._limits = limits

    def check_limits(self, limits: ActuatorLimits, controller: DiscreteController | None = None) -> None:
        """Raise ConfigError if ``limits`` cannot work on the law (current, or ``controller``); no change."""
        self._antiwindup_constants(limits, controller or self.controller)

    def replace(self, controller: DiscreteController) -> None:
        """Swap in a new law at the next step, bumplessly; ConfigError (limits unusable) keeps the old."""
        self.set_limits(self._limits, controller)
        self._pending = controller

    def reset(self) -> None:
        """Restart the law from zero state and the slew limiter from 0 N (re-arm, watchdog recovery)."""
        if self._pending is not None:
            self._controller, self._pending = self._pending, None
        self._controller.reset()
        self.u_last = 0.0

    def step(self, e: float) -> Command:
        """Compute, limit and commit one step for error ``e``; returns the command to send."""
        if self._pending is not None:
            self._pending.bumpless_from(self.u_last, e)
            self._controller, self._pending = self._pending, None
        limits = self._limits
        if not limits.limiting and limits.deadband == 0.0:
            u = float(self._controller.step(e))
            self.u_last = u
            return Command(u, u)
        u_unsat = float(self._controller.compute(e))
        u_lim = min(max(u_unsat, limits.u_min), limits.u_max)
        limited = "u_max" if u_lim < u_unsat else "u_min" if u_lim > u_unsat else ""
        if limits.slew_rate > 0.0:
            max_step = limits.slew_rate * self.dt
            slewed = min(max(u_lim, self.u_last - max_step), self.u_last + max_step)
            if slewed != u_lim:
                u_lim, limited = slewed, "slew"
        self._commit(e, u_unsat, u_lim)
        self.u_last = u_lim
        if limited:
            self.limited_steps += 1
        u_out = 0.0 if abs(u_lim) < limits.deadband else u_lim
        return Command(u_out, u_unsat, limited)

    def _commit(self, e: float, u_unsat: float, u_lim: float) -> None:
        """Advance the law's state with the anti-windup strategy in force."""
        law, strategy = self._controller, self._limits.antiwindup
        excess = u_lim - u_unsat
        if strategy == "none" or excess == 0.0 or (law.law == "pid" and law.params.get("ki", 0.0) == 0.0):
            law.commit(e, u_lim)
            return
        _, _, c, d = _realisation(law)
        index = law.integrator_state
        if index is not None:
            before = float(law.state[index])
            law.commit(e, u_lim)
            if strategy == "back_calculation":
                law.state[index] += self.dt * excess / (self._tracking * c[index])
            elif e * u_unsat > 0.0:
                law.state[index] = before
        elif strategy == "back_calculation" or e * u_unsat > 0.0:
            law.commit(e + self._kappa * excess / d, u_lim)
        else:
            law.commit(e, u_lim)

    def _antiwindup_constants(self, limits: ActuatorLimits, law: DiscreteController) -> tuple[float, float]:
        """Return (T_t, κ) for ``limits`` on ``law``; raise ConfigError if the strategy cannot work there."""
        tracking = limits.tracking_time_constant
        if limits.antiwindup == "none" or (law.law == "pid" and law.params.get("ki", 0.0) == 0.0):
            return tracking, 1.0
        a, b, c, d = _realisation(law)
        if law.integrator_state is not None:
            if limits.antiwindup == "back_calculation" and tracking == 0.0:
                gains = law.params
                tracking = default_tracking_time_constant(gains["kp"], gains["ki"], gains.get("kd", 0.0))
                if not tracking > 0.0:
                    raise ConfigError(
                        f"default tracking time constant {tracking:g} s is not > 0; set it",
                        key="tracking_time_constant",
                    )
            return tracking, 1.0
        if d == 0.0:
            raise ConfigError(
                f"{limits.antiwindup} on a state-space law conditions its state through D, "
                "which is 0 for this strictly proper law; use antiwindup none",
                key="antiwindup",
            )
        use_tracking = limits.antiwindup == "back_calculation" and tracking > 0.0
        kappa = min(1.0, self.dt / tracking) if use_tracking else 1.0
        radius = float(np.max(np.abs(np.linalg.eigvals(a - kappa * np.outer(b, c) / d)))) if a.size else 0.0
        if radius >= 1.0:
            raise ConfigError(
                f"back_calculation would make the conditioned law unstable (spectral radius "
                f"{radius:.6g} >= 1); use antiwindup none",
                key="antiwindup",
            )
        return tracking, kappa


@dataclass
class SignalCheck:
    """Accept a sample only if finite and within [minimum, maximum]; count what is dropped, by reason."""

    name: str
    minimum: float = -math.inf
    maximum: float = math.inf
    dropped: dict[str, int] = field(default_factory=lambda: dict.fromkeys(DROP_REASONS, 0))

    def __post_init__(self) -> None:
        low = real_number(self.minimum, f"{self.name}_min")
        high = real_number(self.maximum, f"{self.name}_max")
        if not low < high:
            raise ConfigError(
                f"need {self.name}_min < {self.name}_max, got [{low}, {high}]", key=f"{self.name}_min"
            )
        self.minimum, self.maximum = low, high

    def accept(self, value: float) -> str:
        """Return '' if ``value`` is usable, else the reason it was dropped (and count it)."""
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            reason = "non_finite"
        elif not self.minimum <= value <= self.maximum:
            reason = "out_of_range"
        else:
            return ""
        self.drop(reason)
        return reason

    def drop(self, reason: str) -> None:
        """Count one dropped sample (also for reasons decided outside, e.g. a wrong frame_id)."""
        self.dropped[reason] = self.dropped.get(reason, 0) + 1

    @property
    def total_dropped(self) -> int:
        """All samples dropped so far."""
        return sum(self.dropped.values())


#: Longest watchdog timeout [s] (about 11.6 days): its nanoseconds stay an exact integer of the clock.
MAX_TIMEOUT_S = 1e6


class Watchdog:
    """Trip when no valid measurement came for ``timeout_s`` (0 = off); latched until fresh data."""

    def __init__(self, timeout_s: float) -> None:
        timeout = real_number(timeout_s, "measurement_timeout")
        if not 0.0 <= timeout <= MAX_TIMEOUT_S:  # also refuses NaN
            raise ConfigError(
                f"must be >= 0 (0 = off) and <= {MAX_TIMEOUT_S:g} s, got {timeout}", key="measurement_timeout"
            )
        self.timeout_ns = round(timeout * 1e9)
        self.last_valid_ns: int | None = None
        self._since_ns: int | None = None
        self.tripped = False
        self.trips = 0

    def feed(self, t_ns: int) -> bool:
        """Record a valid measurement at ``t_ns``; returns True if this clears a trip."""
        cleared = self.tripped
        newest = t_ns if self.last_valid_ns is None else max(t_ns, self.last_valid_ns)
        self.last_valid_ns, self._since_ns, self.tripped = newest, newest, False
        return cleared

    def check(self, t_ns: int) -> bool:
        """Return True if tripped at ``t_ns`` (the first check without data starts the clock)."""
        if self.timeout_ns == 0:
            return False
        if self._since_ns is None:
            self._since_ns = t_ns
        if not self.tripped and t_ns - self._since_ns >= self.timeout_ns:
            self.tripped = True
            self.trips += 1
        return self.tripped

    @property
    def state(self) -> str:
        """'off', 'ok' or 'tripped' for the status."""
        return "off" if self.timeout_ns == 0 else "tripped" if self.tripped else "ok"


def finite_command(u: Any) -> float:
    """Guard the publish point: anything but a finite number becomes 0 N."""
    try:
        value = float(u)
    except (TypeError, ValueError):
        return 0.0
    return value if math.isfinite(value) else 0.0


#: Safety parameters of the controller node: name -> (default, description). Limits are off by default
#: (the paper presets keep the study's numbers); the watchdog is on (it never acts on a healthy graph).
SAFETY_PARAMETERS: dict[str, tuple[float | str | bool, str]] = {
    "u_min": (-math.inf, "lower command saturation [N] (-inf = off); must be <= 0"),
    "u_max": (math.inf, "upper command saturation [N] (inf = off); must be >= 0"),
    "slew_rate": (0.0, "command slew-rate limit [N/s] (0 = off)"),
    "deadband": (0.0, "command deadband: |u| below this is sent as 0 N (0 = off)"),
    "antiwindup": ("none", "anti-windup strategy: none | back_calculation | conditional_integration"),
    "tracking_time_constant": (0.0, "back_calculation tracking time T_t [s] (0 = control_toolbox default)"),
    "measurement_min": (-math.inf, "measured speeds below this [m/s] are dropped and counted"),
    "measurement_max": (math.inf, "measured speeds above this [m/s] are dropped and counted"),
    "reference_min": (-math.inf, "references below this [m/s] are dropped and counted"),
    "reference_max": (math.inf, "references above this [m/s] are dropped and counted"),
    "measurement_timeout": (0.1, "watchdog: no valid measurement this long [s] -> 0 N, latched (0 = off)"),
}
LIMIT_KEYS = ("u_min", "u_max", "slew_rate", "deadband", "antiwindup", "tracking_time_constant")


@dataclass(frozen=True)
class SafetySettings:
    """Every safety parameter, validated together so a live change is applied whole or not at all."""

    limits: ActuatorLimits
    measurement: SignalCheck
    reference: SignalCheck
    measurement_timeout: float

    @classmethod
    def from_parameters(cls, values: Mapping[str, Any]) -> SafetySettings:
        """Build from parameter values (missing keys take their defaults); ConfigError names the bad key."""
        merged = {name: default for name, (default, _) in SAFETY_PARAMETERS.items()}
        merged.update({key: value for key, value in values.items() if key in SAFETY_PARAMETERS})
        timeout = real_number(merged["measurement_timeout"], "measurement_timeout")
        Watchdog(timeout)
        return cls(
            ActuatorLimits.from_mapping({key: merged[key] for key in LIMIT_KEYS}),
            SignalCheck("measurement", merged["measurement_min"], merged["measurement_max"]),
            SignalCheck("reference", merged["reference_min"], merged["reference_max"]),
            timeout,
        )


class SafetySupervisor:
    """Arming, watchdog and input validation around a SafeController: one call per control instant."""

    def __init__(
        self,
        controller: SafeController,
        measurement: SignalCheck | None = None,
        reference: SignalCheck | None = None,
        watchdog: Watchdog | None = None,
        armed: bool = True,
    ) -> None:
        self.controller = controller
        self.measurement = measurement or SignalCheck("measurement")
        self.reference = reference or SignalCheck("reference")
        self.watchdog = watchdog or Watchdog(0.0)
        self.armed = armed
        self.last_error = ""
        self.last = Command(0.0, 0.0, reason="no_measurement")
        self.suppressed_non_finite = 0
        self._r: float | None = None
        self._y: float | None = None
        self._needs_reset = False

    @classmethod
    def from_settings(
        cls, controller: DiscreteController, dt: float, settings: SafetySettings, armed: bool = True
    ) -> SafetySupervisor:
        """Build a supervisor for ``controller`` at period ``dt`` from validated settings."""
        return cls(
            SafeController(controller, dt, settings.limits),
            settings.measurement,
            settings.reference,
            Watchdog(settings.measurement_timeout),
            armed,
        )

    def apply(self, settings: SafetySettings, controller: DiscreteController | None = None) -> None:
        """Apply new settings (and optionally a new law, bumplessly) at the next step; counters are kept.

        Raises ConfigError, leaving everything as it was, if the limits do not fit the (new) law.
        """
        if controller is not None:
            self.controller.set_limits(settings.limits, controller)
            self.controller.replace(controller)
        else:
            self.controller.set_limits(settings.limits)
        for check, new in ((self.measurement, settings.measurement), (self.reference, settings.reference)):
            check.minimum, check.maximum = new.minimum, new.maximum
        self._drop_held_outside_ranges()
        self.watchdog.timeout_ns = round(settings.measurement_timeout * 1e9)
        if self.watchdog.timeout_ns == 0:
            self.watchdog.tripped = False

    def _drop_held_outside_ranges(self) -> None:
        """A held sample the new ranges refuse is dropped, as a new one would be: a narrowing takes effect."""
        if self._r is not None and (reason := self.reference.accept(self._r)):
            self.last_error = f"held reference {self._r!r} dropped ({reason} after a range change)"
            self._r = None
        if self._y is not None and (reason := self.measurement.accept(self._y)):
            self.last_error = f"held measurement {self._y!r} dropped ({reason} after a range change)"
            self._y = None

    def set_armed(self, armed: bool) -> str:
        """Arm or disarm; arming restarts the law from zero state so it starts from 0 N. Returns a message."""
        if armed and not self.armed:
            self._needs_reset = True
        self.armed = armed
        return "armed" if armed else "disarmed: command held at 0 N"

    def set_reference(self, reference: float) -> bool:
        """Validate and keep a reference sample (the last valid one stays in use); False if dropped."""
        reason = self.reference.accept(reference)
        if reason:
            self.last_error = f"reference {reference!r} dropped ({reason})"
            return False
        self._r = float(reference)
        return True

    def set_measurement(self, t_ns: int, measurement: float) -> bool:
        """Validate a measurement sample; a valid one is kept and feeds the watchdog. False if dropped."""
        reason = self.measurement.accept(measurement)
        if reason:
            self.last_error = f"measurement {measurement!r} dropped ({reason})"
            return False
        self._needs_reset |= self.watchdog.feed(t_ns)
        self._y = float(measurement)
        return True

    def step(self, t_ns: int) -> Command:
        """Return the command for time ``t_ns`` from the last valid reference and measurement (ZOH)."""
        if self.watchdog.check(t_ns):
            self.last_error = self._watchdog_message()
            return self._emit(Command(0.0, 0.0, reason="watchdog"))
        if not self.armed:
            return self._emit(Command(0.0, 0.0, reason="disarmed"))
        if self._y is None:
            return self._emit(Command(0.0, 0.0, reason="no_measurement"))
        if self._r is None:
            return self._emit(Command(0.0, 0.0, reason="no_reference"))
        if self._needs_reset:
            self.controller.reset()
            self._needs_reset = False
        return self._emit(self.controller.step(self._r - self._y))

    def update(self, t_ns: int, measurement: float | None, reference: float | None = None) -> Command:
        """One sample of the SIL protocol: validate r_k and y_m,k; step the law only on a valid y_m,k.

        A dropped measurement holds the last command (the law's state untouched) until the watchdog trips.
        """
        if reference is not None:
            self.set_reference(reference)
        if measurement is not None and self.set_measurement(t_ns, measurement):
            return self.step(t_ns)
        if self.watchdog.check(t_ns) or not self.armed:
            return self.step(t_ns)  # 0 N with the reason
        if self.last.reason in ("ok", "held"):
            return self._emit(Command(self.last.u, self.last.u_unsat, self.last.limited, "held"))
        return self._emit(Command(0.0, 0.0, reason="no_measurement"))

    def tick(self, t_ns: int) -> Command | None:
        """Check the watchdog between measurements (real-time timer): 0 N if it trips, else None."""
        if not self.watchdog.check(t_ns):
            return None
        self.last_error = self._watchdog_message()
        return self._emit(Command(0.0, 0.0, reason="watchdog"))

    def _emit(self, command: Command) -> Command:
        """Apply the non-finite guard and remember the command."""
        if not math.isfinite(command.u):
            self.suppressed_non_finite += 1
            self.last_error = f"non-finite command {command.u!r} suppressed; law restarted"
            self._needs_reset = True
            command = Command(0.0, command.u_unsat, command.limited, "non_finite")
        self.last = command
        return command

    def _watchdog_message(self) -> str:
        """Build the error text of a tripped watchdog, naming the last valid sample time."""
        timeout = self.watchdog.timeout_ns / 1e9
        if self.watchdog.last_valid_ns is None:
            return f"watchdog: no valid measurement within measurement_timeout {timeout:g} s; command 0 N"
        return (
            f"watchdog: no valid measurement since t = {self.watchdog.last_valid_ns / 1e9:.3f} s "
            f"(measurement_timeout {timeout:g} s); command 0 N"
        )

    def status(self) -> tuple[int, str, dict[str, str]]:
        """(level, message, key/values) for diagnostic_msgs/DiagnosticStatus."""
        values = {
            "armed": str(self.armed).lower(),
            "command": f"{self.last.u:.6g}",
            "command_reason": self.last.reason,
            "saturation": self.last.limited or "none",
            "limited_steps": str(self.controller.limited_steps),
            "watchdog": self.watchdog.state,
            "watchdog_trips": str(self.watchdog.trips),
            "suppressed_non_finite_commands": str(self.suppressed_non_finite),
            "last_error": self.last_error,
        }
        for check in (self.measurement, self.reference):
            for reason, count in check.dropped.items():
                values[f"dropped_{check.name}_{reason}"] = str(count)
        if self.watchdog.tripped:
            return LEVEL_ERROR, self.last_error, values
        if not self.armed:
            return LEVEL_WARN, "disarmed: command 0 N", values
        if self.last.limited:
            return LEVEL_WARN, f"command limited ({self.last.limited})", values
        return LEVEL_OK, "ok", values


def check_safety_files(paths: Sequence[Path | str], node_name: str, consequence: str) -> None:
    """Refuse a safety value (``u_min``, ``measurement_timeout``…) that ``node_name`` would refuse at start.

    Its own check (``SafetySettings.from_parameters``) on what ``paths`` give that node (``/**`` and its
    own section, as rcl merges them), so a command refuses it before any process starts (``consequence``
    says what would have happened, e.g. "so every run would fail").
    """
    from surge_sil.core.config import read_parameter_files

    table = read_parameter_files(paths, node_name)
    try:
        SafetySettings.from_parameters(
            {name: table[name].value for name in SAFETY_PARAMETERS if name in table}
        )
    except ConfigError as error:
        sources = sorted({table[name].source for name in (error.key or "").split("/") if name in table})
        raise ConfigError(
            f"{error} ({node_name} refuses it, {consequence})", source=", ".join(sources) or None
        ) from None
