"""Actuator limits, anti-windup, validation, watchdog and arming (surge_sil.core.safety)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from surge_sil.core.config import load_config
from surge_sil.core.controllers import design, discretize
from surge_sil.core.controllers.base import DiscreteController
from surge_sil.core.errors import ConfigError
from surge_sil.core.faults import SensorFaults
from surge_sil.core.lti import StateSpace
from surge_sil.core.plant import Plant
from surge_sil.core.safety import (
    LEVEL_ERROR,
    LEVEL_OK,
    LEVEL_WARN,
    SAFETY_PARAMETERS,
    ActuatorLimits,
    SafeController,
    SafetySettings,
    SafetySupervisor,
    SignalCheck,
    Watchdog,
    default_tracking_time_constant,
    finite_command,
)

CFG = load_config()
DT = CFG.plant.dt
PRESETS = list(CFG.controllers)
T200 = {"u_min": -39.9, "u_max": 51.5}


def law(preset: str) -> DiscreteController:
    return discretize(design(CFG.controllers[preset], CFG.plant), DT)


def nonminimum_phase_law() -> DiscreteController:
    """Law u = 2 x + e, x+ = 0.5 x + e: its zero (A - B C / D = -1.5) lies outside the unit circle."""
    system = StateSpace(np.array([[0.5]]), np.array([[1.0]]), np.array([[2.0]]), np.array([[1.0]]), DT)
    return DiscreteController(system, law="custom", method="tustin")


def closed_loop(preset: str, steps: int = 2000, **limits: float | str) -> tuple[np.ndarray, np.ndarray]:
    """Step to 2 m/s on the exact-ZOH plant through a SafeController; returns (y, u)."""
    safe = SafeController(law(preset), DT, ActuatorLimits(**limits))
    plant = Plant(CFG.plant)
    y, u = np.empty(steps), np.empty(steps)
    for k in range(steps):
        y[k] = plant.output()
        u[k] = safe.step(2.0 - y[k]).u
        plant.step(u[k])
    return y, u


@pytest.mark.parametrize("preset", PRESETS)
def test_default_limits_leave_every_preset_bit_identical(preset: str) -> None:
    errors = np.random.default_rng(1).normal(0.0, 2.0, 500)
    plain, safe = law(preset), SafeController(law(preset), DT)
    assert [plain.step(e) for e in errors] == [safe.step(e).u for e in errors]


@pytest.mark.parametrize(
    ("values", "key"),
    [
        ({"u_min": 1.0}, "u_min"),
        ({"u_max": -1.0}, "u_min"),
        ({"u_min": 0.0, "u_max": 0.0}, "u_min"),
        ({"u_max": math.nan}, "u_max"),
        ({"u_max": "50"}, "u_max"),
        ({"u_max": True}, "u_max"),
        ({"slew_rate": -1.0}, "slew_rate"),
        ({"slew_rate": math.inf}, "slew_rate"),
        ({"deadband": -0.1}, "deadband"),
        ({"tracking_time_constant": -1.0}, "tracking_time_constant"),
        ({"antiwindup": "clamping"}, "antiwindup"),
    ],
)
def test_bad_limits_are_refused_naming_the_key(values: dict, key: str) -> None:
    with pytest.raises(ConfigError, match=key):
        ActuatorLimits(**values)


@pytest.mark.parametrize(
    ("values", "side"),
    [
        ({"u_max": 50.0, "deadband": 60.0}, "u_max"),
        ({"u_min": -39.9, "u_max": 51.5, "deadband": 45.0}, "u_min"),
    ],
)
def test_a_deadband_no_command_of_one_direction_can_pass_is_refused(values: dict, side: str) -> None:
    """Above u_max every forward command would go out as 0 N: impossible, refused, never clamped."""
    refused = rf"key 'deadband': .* N is above \|{side}\| .* N: every \w+ command would be sent as 0 N"
    with pytest.raises(ConfigError, match=refused):
        ActuatorLimits(**values)


def test_a_deadband_up_to_the_limits_or_on_a_one_way_thruster_is_kept() -> None:
    assert ActuatorLimits(u_min=-39.9, u_max=51.5, deadband=39.9).deadband == 39.9
    assert ActuatorLimits(u_min=0.0, u_max=51.5, deadband=5.0).deadband == 5.0  # no reverse to mask
    assert ActuatorLimits(deadband=5.0).deadband == 5.0  # no saturation


def test_unknown_limit_parameter_is_refused() -> None:
    with pytest.raises(ConfigError, match="u_maxx"):
        ActuatorLimits.from_mapping({"u_maxx": 5.0})
    assert ActuatorLimits.from_mapping({"u_max": 5}).u_max == 5.0


def test_saturation_slew_and_deadband_bound_the_command() -> None:
    _, u = closed_loop("mrc", u_min=-10.0, u_max=20.0, slew_rate=400.0, deadband=0.5)
    assert u.max() == pytest.approx(20.0) and u.min() >= -10.0
    assert np.any(u == 0.0) and not np.any((np.abs(u) > 0.0) & (np.abs(u) < 0.5))
    steps = np.abs(np.diff(u))
    both_outside = (u[1:] != 0.0) & (u[:-1] != 0.0)
    assert np.max(steps[both_outside]) <= 400.0 * DT * (1 + 1e-12)
    # crossing the deadband edge adds at most the deadband's width to one step
    assert np.all(steps <= 400.0 * DT + 0.5 + 1e-12)


def test_slew_rate_limit_alone_is_exact() -> None:
    _, u = closed_loop("pid_de", slew_rate=1000.0)
    assert np.max(np.abs(np.diff(np.concatenate([[0.0], u])))) <= 1000.0 * DT * (1 + 1e-12)


def test_deadband_masks_small_commands_but_not_the_law() -> None:
    safe = SafeController(law("pid_de"), DT, ActuatorLimits(deadband=5.0))
    first = safe.step(0.01)
    assert first.u == 0.0 and first.u_unsat == pytest.approx(109.067465 * 0.01)
    assert safe.step(1.0).u == pytest.approx(safe.u_last)


def test_control_toolbox_default_tracking_time_constant() -> None:
    assert default_tracking_time_constant(108.909, 63.386, 0.0) == pytest.approx(108.909 / 63.386)
    assert default_tracking_time_constant(108.842, 63.386, 0.067) == pytest.approx(math.sqrt(0.067 / 63.386))
    with pytest.raises(ConfigError, match="ki"):
        default_tracking_time_constant(1.0, 0.0, 0.0)


def _hand_tustin_pi(errors: np.ndarray, kp: float, ki: float, u_max: float, strategy: str, tt: float) -> list:
    """Independent Tustin PI: u = i + (kp + ki dt/2) e; control_toolbox's anti-windup on i."""
    i_term, out = 0.0, []
    for e in errors:
        u_unsat = i_term + (kp + ki * DT / 2) * e
        u = min(u_unsat, u_max)
        if strategy == "back_calculation":
            i_term += DT * (ki * e + (u - u_unsat) / tt)
        elif strategy == "conditional_integration":
            if not (u != u_unsat and e * u_unsat > 0):
                i_term += DT * ki * e
        else:
            i_term += DT * ki * e
        out.append(u)
    return out


@pytest.mark.parametrize("strategy", ["none", "back_calculation", "conditional_integration"])
def test_pid_antiwindup_matches_control_toolbox_formulas(strategy: str) -> None:
    kp, ki = 108.909, 63.386
    errors = np.concatenate([np.full(300, 2.0), np.full(300, -0.5), np.full(100, 0.3)])
    safe = SafeController(law("pid_de"), DT, ActuatorLimits(u_max=50.0, antiwindup=strategy))
    got = [safe.step(e).u for e in errors]
    assert got == pytest.approx(_hand_tustin_pi(errors, kp, ki, 50.0, strategy, kp / ki), rel=1e-12, abs=1e-9)


def test_explicit_tracking_time_constant_is_used() -> None:
    errors = np.full(200, 2.0)
    safe = SafeController(
        law("pid_de"),
        DT,
        ActuatorLimits(u_max=50.0, antiwindup="back_calculation", tracking_time_constant=0.05),
    )
    got = [safe.step(e).u for e in errors] + [safe.step(-1.0).u]
    assert got == pytest.approx(
        _hand_tustin_pi(np.append(errors, -1.0), 108.909, 63.386, 50.0, "back_calculation", 0.05), rel=1e-12
    )


@pytest.mark.parametrize("preset", ["pid_de", "pid_pso"])
@pytest.mark.parametrize("strategy", ["back_calculation", "conditional_integration"])
def test_pid_antiwindup_cuts_the_windup_overshoot_at_t200_limits(preset: str, strategy: str) -> None:
    y_none, _ = closed_loop(preset, **T200)
    y_aw, _ = closed_loop(preset, antiwindup=strategy, **T200)
    assert y_none.max() > 2.8  # ~51 % overshoot: the integrator winds up while saturated
    assert y_aw.max() < 2.35
    assert abs(y_aw[-1] - 2.0) < 0.02


@pytest.mark.parametrize("preset", ["mrc", "mrc_r", "imc"])
@pytest.mark.parametrize("strategy", ["back_calculation", "conditional_integration"])
def test_state_space_conditioning_improves_tracking_at_t200_limits(preset: str, strategy: str) -> None:
    y_none, _ = closed_loop(preset, **T200)
    y_aw, u_aw = closed_loop(preset, antiwindup=strategy, **T200)
    iae_none, iae_aw = np.sum(np.abs(2.0 - y_none)) * DT, np.sum(np.abs(2.0 - y_aw)) * DT
    assert iae_aw < 0.95 * iae_none
    assert y_aw.max() < 2.0 * 1.01
    assert u_aw.max() == pytest.approx(51.5)


def test_full_conditioning_reproduces_the_applied_command() -> None:
    ctrl = law("mrc")
    safe = SafeController(ctrl, DT, ActuatorLimits(u_max=10.0, antiwindup="back_calculation"))
    limited = 0
    for e in np.linspace(20.0, 0.0, 60):
        before = ctrl.state.copy()
        command = safe.step(e)
        a, b, c = ctrl.system.a, ctrl.system.b[:, 0], ctrl.system.c[0]
        # Hanus: while limited, x advances with the realisable error e_r = (u_applied - C x)/D
        e_r = (10.0 - c @ before) / ctrl.feedthrough if command.limited else e
        limited += bool(command.limited)
        assert ctrl.state == pytest.approx(a @ before + b * e_r, rel=1e-12, abs=1e-12)
    assert 0 < limited < 60


def test_conditional_integration_on_state_space_advances_freely_when_error_opposes() -> None:
    conditioned, plain = law("imc"), law("imc")
    safe = SafeController(
        conditioned, DT, ActuatorLimits(u_min=-1.0, u_max=1.0, antiwindup="conditional_integration")
    )
    plain.state = np.full(plain.system.order, 10.0)
    conditioned.state = plain.state.copy()
    command = safe.step(-0.001)  # saturated high (C x large) but the error pulls down: no conditioning
    assert command.limited == "u_max"
    plain.commit(-0.001)
    assert conditioned.state == pytest.approx(plain.state, rel=1e-15)


def test_back_calculation_refused_on_strictly_proper_and_unstable_conditioning() -> None:
    strictly_proper = DiscreteController(
        StateSpace(np.array([[0.9]]), np.array([[1.0]]), np.array([[1.0]]), np.array([[0.0]]), DT),
        law="custom",
        method="tustin",
    )
    with pytest.raises(ConfigError, match="strictly proper"):
        SafeController(strictly_proper, DT, ActuatorLimits(u_max=1.0, antiwindup="back_calculation"))
    # a zero outside the unit circle: A - B C / D = 0.5 - 2 = -1.5
    nonminimum = nonminimum_phase_law()
    with pytest.raises(ConfigError, match="unstable"):
        SafeController(nonminimum, DT, ActuatorLimits(u_max=1.0, antiwindup="conditional_integration"))
    safe = SafeController(nonminimum, DT)
    with pytest.raises(ConfigError):
        safe.set_limits(ActuatorLimits(u_max=1.0, antiwindup="back_calculation"))
    assert safe.limits == ActuatorLimits()


def test_pid_without_integral_action_has_nothing_to_wind() -> None:
    y_none, _ = closed_loop("pid_woa", **T200)
    y_aw, _ = closed_loop("pid_woa", antiwindup="back_calculation", **T200)
    assert np.array_equal(y_none, y_aw)


@pytest.mark.parametrize(("old", "new"), [("mrc", "pid_woa"), ("pid_de", "imc"), ("imc", "mrc_r")])
def test_replace_is_bumpless_at_the_next_step(old: str, new: str) -> None:
    safe = SafeController(law(old), DT)
    plant = Plant(CFG.plant)
    for _ in range(400):
        plant.step(safe.step(2.0 - plant.output()).u)
    last = safe.u_last
    safe.replace(law(new))
    assert safe.step(2.0 - plant.output()).u == pytest.approx(last, rel=1e-12, abs=1e-12)
    assert safe.controller.law == CFG.controllers[new].law


def test_replace_keeps_the_old_law_when_the_limits_do_not_fit() -> None:
    old = law("mrc")
    safe = SafeController(old, DT, ActuatorLimits(u_max=5.0, antiwindup="back_calculation"))
    nonminimum = nonminimum_phase_law()
    with pytest.raises(ConfigError):
        safe.replace(nonminimum)
    assert safe.controller is old


def test_signal_check_drops_and_counts_by_reason() -> None:
    check = SignalCheck("measurement", -5.0, 5.0)
    verdicts = [check.accept(v) for v in (1.0, math.nan, math.inf, -math.inf, 7.0, -5.0, True, 3)]
    assert verdicts == ["", "non_finite", "non_finite", "non_finite", "out_of_range", "", "non_finite", ""]
    check.drop("frame_id")
    assert check.dropped == {"non_finite": 4, "out_of_range": 1, "frame_id": 1, "missing": 0}
    assert check.total_dropped == 6
    with pytest.raises(ConfigError, match="measurement_min"):
        SignalCheck("measurement", 1.0, 1.0)


def test_watchdog_trips_at_the_timeout_and_latches_until_fresh_data() -> None:
    dog = Watchdog(0.1)
    dog.feed(0)
    assert not dog.check(99_999_999)
    assert dog.check(100_000_000)
    assert dog.check(100_000_001) and dog.trips == 1
    assert dog.feed(200_000_000) is True and not dog.check(250_000_000)
    assert Watchdog(0.0).check(10**15) is False and Watchdog(0.0).state == "off"
    silent = Watchdog(0.5)
    assert not silent.check(3_000_000_000)  # the first check starts the clock
    assert silent.check(3_500_000_000)
    with pytest.raises(ConfigError, match="measurement_timeout"):
        Watchdog(-1.0)


@pytest.mark.parametrize("timeout", [1e308, math.inf, math.nan, 1e6 + 1.0])
def test_watchdog_refuses_a_timeout_its_nanosecond_clock_cannot_hold(timeout: float) -> None:
    with pytest.raises(ConfigError, match="measurement_timeout"):  # 1e308 s once overflowed to a traceback
        Watchdog(timeout)
    with pytest.raises(ConfigError, match="measurement_timeout"):
        SafetySettings.from_parameters({"measurement_timeout": timeout})


def supervisor(preset: str = "mrc", timeout: float = 0.05, **limits: float) -> SafetySupervisor:
    return SafetySupervisor(
        SafeController(law(preset), DT, ActuatorLimits(**limits)),
        SignalCheck("measurement", -10.0, 10.0),
        SignalCheck("reference", -5.0, 5.0),
        Watchdog(timeout),
    )


def test_supervisor_matches_the_plain_law_when_inputs_are_clean() -> None:
    sup, plain = supervisor(), law("mrc")
    y = np.random.default_rng(3).normal(1.0, 0.3, 200)
    got = [sup.update(k * 5_000_000, y[k], 2.0).u for k in range(200)]
    assert got == [plain.step(2.0 - v) for v in y]
    assert sup.status()[0] == LEVEL_OK


def test_supervisor_holds_on_bad_samples_then_zeroes_on_timeout_then_recovers() -> None:
    sup = supervisor(timeout=0.05)
    period = 5_000_000
    for k in range(20):
        good = sup.update(k * period, 0.5, 2.0)
    held = sup.update(20 * period, math.nan, 2.0)
    assert held.reason == "held" and held.u == good.u
    assert sup.update(21 * period, 50.0, 2.0).reason == "held"  # out of range
    assert sup.update(22 * period, 0.5, math.inf).reason == "ok"  # bad reference: last valid one kept
    commands = [sup.update(k * period, math.nan, 2.0) for k in range(23, 40)]
    tripped = [c for c in commands if c.reason == "watchdog"]
    assert tripped and all(c.u == 0.0 for c in tripped)
    assert commands.index(tripped[0]) + 23 == 32  # last valid at k = 22, timeout 10 periods
    level, message, values = sup.status()
    assert level == LEVEL_ERROR and "measurement_timeout" in message
    assert values["dropped_measurement_non_finite"] == str(1 + 17)
    assert values["dropped_measurement_out_of_range"] == "1"
    assert values["dropped_reference_non_finite"] == "1"
    assert values["watchdog"] == "tripped"
    fresh = sup.update(40 * period, 0.5, 2.0)
    plain = law("mrc")
    assert fresh.reason == "ok" and fresh.u == plain.step(1.5)  # restarted from zero state
    assert sup.status()[2]["watchdog"] == "ok"


def test_realtime_tick_zeroes_the_command_without_measurements() -> None:
    sup = supervisor(timeout=0.1)
    sup.update(0, 0.5, 2.0)
    assert sup.tick(50_000_000) is None
    assert sup.tick(100_000_000) == sup.last and sup.last.u == 0.0 and sup.last.reason == "watchdog"


def test_disarmed_gives_zero_and_rearming_restarts_the_law() -> None:
    sup = supervisor(timeout=0.0)
    for k in range(50):
        sup.update(k, 0.5, 2.0)
    assert "disarmed" in sup.set_armed(False)
    assert sup.update(51, 0.5, 2.0).u == 0.0
    assert sup.status()[0] == LEVEL_WARN and sup.status()[2]["armed"] == "false"
    sup.set_armed(True)
    assert sup.update(52, 0.5, 2.0).u == law("mrc").step(1.5)


def test_narrowing_a_range_drops_a_held_sample_it_refuses() -> None:
    """reference_max set below the held setpoint (ros2 param set, live): the controller kept chasing it."""
    sup = supervisor(timeout=0.0)
    sup.set_reference(0.5)
    sup.set_measurement(0, 0.3)
    assert sup.step(0).reason == "ok" and sup.last.u != 0.0
    sup.apply(SafetySettings.from_parameters({"reference_max": 0.2}))
    assert sup.step(1).reason == "no_reference" and sup.last.u == 0.0
    assert sup.last_error == "held reference 0.5 dropped (out_of_range after a range change)"
    sup.apply(SafetySettings.from_parameters({"measurement_min": 0.4}))
    assert sup.step(2).reason == "no_measurement"
    assert sup.set_reference(0.1) and sup.set_measurement(3, 0.45) and sup.step(3).reason == "ok"


def test_no_command_before_a_reference_arrives() -> None:
    sup = supervisor()
    assert sup.update(0, 0.5).reason == "no_reference" and sup.last.u == 0.0
    assert sup.update(1, 0.5, 2.0).reason == "ok"


def test_overflowing_law_output_is_suppressed_and_the_law_restarted() -> None:
    sup = SafetySupervisor(SafeController(law("mrc"), DT))
    bad = sup.update(0, -1e308, 1e308)  # e = 2e308 overflows to inf inside the law
    assert bad.u == 0.0 and bad.reason == "non_finite" and sup.suppressed_non_finite == 1
    assert sup.update(1, 0.5, 2.0).u == law("mrc").step(1.5)


@pytest.mark.parametrize(
    ("value", "expected"),
    [
        (1.5, 1.5),
        (math.nan, 0.0),
        (-math.inf, 0.0),
        ("x", 0.0),
        (None, 0.0),
        (np.float64(2.0), 2.0),
        (3, 3.0),
    ],
)
def test_finite_command_guard(value: object, expected: float) -> None:
    assert finite_command(value) == expected


def test_settings_from_parameters_default_to_off_and_refuse_bad_values() -> None:
    settings = SafetySettings.from_parameters({})
    assert settings.limits == ActuatorLimits() and not settings.limits.limiting
    assert settings.measurement_timeout == SAFETY_PARAMETERS["measurement_timeout"][0]
    for bad in (
        {"u_max": "big"},
        {"measurement_timeout": -1.0},
        {"reference_min": 3.0, "reference_max": 1.0},
        {"antiwindup": 7},
    ):
        with pytest.raises(ConfigError):
            SafetySettings.from_parameters(bad)


def test_live_apply_keeps_counters_and_swaps_the_law_bumplessly() -> None:
    sup = SafetySupervisor.from_settings(law("mrc"), DT, SafetySettings.from_parameters({}))
    for k in range(100):
        sup.update(k, 0.8, 2.0)
    sup.update(100, math.nan, 2.0)
    last = sup.last.u
    sup.apply(SafetySettings.from_parameters({"u_max": 500.0, "antiwindup": "back_calculation"}), law("imc"))
    assert sup.update(101, 0.8, 2.0).u == pytest.approx(last)
    assert sup.measurement.dropped["non_finite"] == 1
    assert sup.controller.limits.u_max == 500.0
    with pytest.raises(ConfigError):
        sup.apply(
            SafetySettings.from_parameters({"u_max": 5.0, "antiwindup": "back_calculation"}),
            nonminimum_phase_law(),
        )
    assert sup.controller.limits.u_max == 500.0 and sup.controller.controller.law == "imc"


def test_sensor_faults_are_seeded_sized_and_off_by_default() -> None:
    assert SensorFaults(DT).next() == "" and not SensorFaults(DT).active
    faults = SensorFaults(DT, nan_rate=2.0, nan_length=7, dropout_rate=1.0, dropout_length=3, seed=4)
    plan = [faults.next() for _ in range(20_000)]
    again = SensorFaults(DT, nan_rate=2.0, nan_length=7, dropout_rate=1.0, dropout_length=3, seed=4)
    assert plan == [again.next() for _ in range(20_000)]
    assert faults.nan_samples == plan.count("nan") and faults.dropped_samples == plan.count("drop")
    # 100 s at 2 bursts/s of 7 samples ~ 1400 NaN samples (Poisson; generous bounds)
    assert 900 < plan.count("nan") < 1900 and 150 < plan.count("drop") < 450
    # a dropout pre-empts a NaN burst without shortening it: with drops removed, NaN runs are whole bursts
    runs = "".join("n" if p == "nan" else "" if p == "drop" else "." for p in plan).split(".")
    assert {len(run) % 7 for run in runs} == {0}
    for bad in (
        {"fault_nan_rate": -1.0},
        {"fault_nan_rate": 1e6},
        {"fault_nan_length": 0},
        {"fault_dropout_length": 2.5},
        {"fault_seed": -1},
    ):
        with pytest.raises(ConfigError):
            SensorFaults.from_parameters(DT, bad)


def test_latest_value_stepping_holds_the_last_valid_sample() -> None:
    sup, plain = supervisor("imc", timeout=0.05), law("imc")
    assert sup.step(0).reason == "no_measurement"
    assert sup.set_reference(2.0) and sup.set_measurement(0, 0.4)
    assert not sup.set_measurement(1, math.nan)
    got = [sup.step(k * 5_000_000).u for k in range(5)]  # a slow sensor: the last valid sample is held
    assert got == [plain.step(1.6) for _ in range(5)]
    assert sup.step(50_000_000).reason == "watchdog"


@pytest.mark.parametrize("frame", ["", "base_link", "odom", "a" * 37])
def test_frame_id_is_read_from_serialized_stamped_messages(frame: str) -> None:
    from geometry_msgs.msg import TwistStamped
    from nav_msgs.msg import Odometry
    from rclpy.serialization import serialize_message

    from surge_sil.interface import cdr_frame_id

    twist = TwistStamped()
    twist.header.frame_id = frame
    odometry = Odometry()
    odometry.header.frame_id = frame
    assert cdr_frame_id(serialize_message(twist)) == frame
    assert cdr_frame_id(serialize_message(odometry)) == frame
