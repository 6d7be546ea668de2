"""Node parameters: the config files as read-only parameters, descriptors with ranges, change checks.

``declare_config`` declares the config keys with the package's own config files (``share/surge_sil/config``)
as their defaults, so a node runs with no arguments; parameter files and ``-p`` on the command line override
them in command-line order. The core config is built from the result, so the core validates every value
and names the key.
"""

from __future__ import annotations

import difflib
import functools
import math
from collections.abc import Callable, Iterable, Sequence
from typing import Any, TypeVar

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter

from surge_sil.core.config import (
    MAX_RATE_HZ,
    SilConfig,
    config_from_mapping,
    default_config_files,
    read_parameter_files,
)
from surge_sil.core.errors import ConfigError, SurgeSilError
from surge_sil.core.laws import law_parameters
from surge_sil.core.safety import SAFETY_PARAMETERS
from surge_sil.errors import ExitCode
from surge_sil.interface import RunMetadata

__all__ = [
    "GRAPH_PARAMETERS",
    "NodeFailure",
    "StartupParameterError",
    "accept",
    "check_choice",
    "check_finite",
    "command_line_parameters",
    "declare",
    "declare_config",
    "float_range",
    "guarded_check",
    "int_range",
    "package_defaults",
    "refuse",
    "refuse_unknown_command_line_parameters",
]


class NodeFailure(SurgeSilError):  # noqa: N818 - name used by the nodes and controller_io
    """A node cannot go on (a participant is missing, a peer broke the contract): a graph failure."""

    exit_code = ExitCode.GRAPH_FAILED


class StartupParameterError(SurgeSilError):
    """A node's start-up parameter is invalid: the user's to fix, so it exits 2 as any bad value does."""

    exit_code = ExitCode.USAGE


#: The name lists that say which ``scenarios.*`` / ``controllers.*`` sections exist.
_NAME_LISTS = ("scenario_names", "controller_names")


@functools.cache
def package_defaults(node_name: str) -> tuple[dict[str, Any], str | None]:
    """The package's own config values for ``node_name`` (dotted names), or ({}, why they are missing).

    Read in-process from ``default_config_dir()`` (the ament share directory when sourced, the installed
    copy otherwise) and used as ``declare_parameter`` defaults, never as overrides: anything given on the
    command line wins over them.
    """
    try:
        table = read_parameter_files(default_config_files(), node_name)
    except ConfigError as error:
        return {}, str(error)
    return {name: entry.value for name, entry in table.items()}, None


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
#: Descriptor ranges of the positive plant values (the core refuses the same values, naming the key).
_POSITIVE_RANGES = {"plant.mass": (1e-9, 1e9), "plant.rate_hz": (1e-9, MAX_RATE_HZ)}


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
    if name in _POSITIVE_RANGES:
        descriptor.floating_point_range = [float_range(*_POSITIVE_RANGES[name])]
    return descriptor


def _probe(node: Node, name: str, description: str) -> Any:
    """Declare ``name`` (read-only), the package's value as default; None and undeclared if neither has it.

    A name list (``scenario_names``, ``controller_names``) given on the command line adds names to the
    package's, as ``load_config`` merges extra files: a user's preset file need not repeat the built-in ones.
    """
    if node.has_parameter(name):
        return node.get_parameter(name).value
    default = package_defaults(node.get_name())[0].get(name)
    value = node.declare_parameter(name, default, _descriptor(name, description)).value
    if value is None:
        node.undeclare_parameter(name)
        return None
    if name in _NAME_LISTS and isinstance(default, list) and isinstance(value, (list, tuple)):
        merged = [*default, *(v for v in value if v not in default)]
        if merged != list(value):
            node.set_parameters([Parameter(name, value=merged)])
            value = merged
    node.set_descriptor(name, _descriptor(name, description, read_only=True))
    return value


def _probe_list(node: Node, name: str) -> list[str]:
    value = _probe(node, name, _CONFIG_DESCRIPTIONS[name])
    return [v for v in value if isinstance(v, str)] if isinstance(value, (list, tuple)) else []


def _missing_hint(node: Node, error: ConfigError) -> ConfigError:
    """``error`` with what to pass when a required value is missing (and why the package's is not there)."""
    if error.key is None or "missing" not in str(error):
        return error
    why = package_defaults(node.get_name())[1]
    found = f"the package config was not found ({why})" if why else "the package config does not set it"
    return ConfigError(
        "missing required parameter: pass --params-file FILE (a file that sets it) or "
        f"-p {error.key}:=VALUE; {found}",
        source=f"{node.get_name()} parameters",
        key=error.key,
    )


def declare_config(node: Node, *, presets: bool = False) -> SilConfig:
    """Declare the config parameters (read-only) and build the core config from them.

    Defaults are the package's config files; parameter files (``--params-file``, the same the offline
    tools read) and ``-p`` override them. The core validates the values, so a bad one stops the node with
    the core's message naming the key. Only a node that runs controllers declares (and validates) the
    presets; the others get none.
    """
    values: dict[str, Any] = {} if presets else {"controller_names": []}
    for name, description in _config_keys(node, presets):
        value = _probe(node, name, description)
        if value is not None:
            values[name] = list(value) if isinstance(value, (list, tuple)) else value
    try:
        config = config_from_mapping(values, f"{node.get_name()} parameters")
    except ConfigError as error:
        raise _missing_hint(node, error) from None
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
        valid = ", ".join(choices)
        raise StartupParameterError(f"parameter '{name}': unknown value '{value}'; valid: {valid}")
    return value


#: The ``--ros-args`` options that take one argument (rcl's); a parameter override is ``-p``/``--param``.
_ROS_OPTIONS_WITH_ARGUMENT = frozenset(
    {"-p", "--param", "-r", "--remap", "--params-file", "-e", "--enclave", "--log-level", "--log-config-file",
     "--log-file-name"}
)  # fmt: skip


def command_line_parameters(argv: Sequence[str], node_name: str) -> list[str]:
    """The parameter names ``-p``/``--param`` set for ``node_name`` in ``argv``'s ``--ros-args`` sections."""
    names: list[str] = []
    in_ros_args, index = False, 0
    while index < len(argv):
        token = argv[index]
        if token == "--ros-args":
            in_ros_args = True
        elif token == "--":
            in_ros_args = False
        elif in_ros_args and token in _ROS_OPTIONS_WITH_ARGUMENT and index + 1 < len(argv):
            index += 1
            if token in ("-p", "--param"):
                target, _, name = argv[index].partition(":=")[0].rpartition(":")
                if target.lstrip("/").rsplit("/", 1)[-1] in ("", "*", "**", node_name):
                    names.append(name)
        index += 1
    return names


#: Every parameter a node of the graph (plant, wave, sensor, reference, controller, recorder) declares beside
#: the configuration and ``gains.*`` (test_node_parameters checks it against the nodes): one user gives the
#: same ``-p`` to every node, so none is a typo on another. Not replay_node's (``bag``, ``rate``, …): it
#: plays a bag instead of a graph, and its ``bag`` on the recorder means ``bag_path``.
GRAPH_PARAMETERS = frozenset(
    {
        *("scenario", "mode", "duration", "step_timeout", "connect_timeout", "real_time_factor"),
        *("expected_subscribers", "expected_clock_subscribers", "expected_tick_subscribers", "tick_period"),
        *("realtime_scheduling", "report_file", "seed", "lookahead", "tick_topic", "exit_after_sample"),
        *("start_when_acked", "fault_nan_rate", "fault_nan_length", "fault_dropout_rate"),
        *("fault_dropout_length", "fault_seed", "controller", "law", "discretization", "reference_lookahead"),
        *("autostart", "measurement_type", "reference_type", "command_type", "sync", "input_reliability"),
        *("frame_id", "start_armed", "status_rate", "command_sign", "command_scale", *SAFETY_PARAMETERS),
        *("topics", "topic_types", "bag_path", "compression", "chunk_messages", "chunk_period"),
        *("drain_quiet", "drain_timeout", "expected_samples", "wait_for_publishers", *RunMetadata.names()),
    }
)
#: Families of parameters: the controller's gains and the configuration's sections (a node that has none
#: of a family takes a name in it as another node's).
_FAMILIES = ("gains.", "scenarios.", "controllers.")
#: rclpy's own parameters of every node (no near miss of a user's name).
_RCLPY_PARAMETERS = ("use_sim_time", "start_type_description_service")


def refuse_unknown_command_line_parameters(node: Node, argv: Sequence[str]) -> None:
    """Refuse a ``-p`` name that misspells one of ``node``'s: rclpy ignores it, the run used the default.

    Only the command line's overrides are held to the node's names (a parameter file's ``/**`` reaches
    every node), and of those only a near miss (``rate_hz`` for ``plant.rate_hz``, ``controler``, ``bag``
    for ``bag_path``): a name of the graph's (another node's, or the configuration's), such as ``scenario``
    given to every node, passes as rclpy lets it.
    """
    declared = [n for n in node.list_parameters([], 0).names if n not in _RCLPY_PARAMETERS]
    for name in command_line_parameters(argv, node.get_name()):
        if node.has_parameter(name) or name in GRAPH_PARAMETERS or name in _CONFIG_DESCRIPTIONS:
            continue
        family = next((f for f in _FAMILIES if name.startswith(f)), None)
        if family and not any(n.startswith(family) for n in declared):
            continue  # another node's family (the controller's gains to the plant)
        nearest = [n for n in declared if n.endswith("." + name) or n.startswith(name + "_")]
        nearest = nearest or difflib.get_close_matches(name, declared, cutoff=0.8)
        if nearest:
            raise StartupParameterError(
                f"-p {name}: {node.get_name()} has no parameter '{name}'; did you mean "
                f"{' or '.join(repr(n) for n in nearest)}? (`ros2 param list /{node.get_name()}` lists them)"
            )


def refuse(reason: str) -> SetParametersResult:
    """A refused parameter change, with the reason ``ros2 param set`` prints."""
    return SetParametersResult(successful=False, reason=reason)


def accept() -> SetParametersResult:
    """An accepted parameter change."""
    return SetParametersResult(successful=True)


NodeT = TypeVar("NodeT", bound=Node)
ParameterCheck = Callable[[NodeT, list[Parameter]], SetParametersResult]


def guarded_check(check: ParameterCheck[NodeT]) -> ParameterCheck[NodeT]:
    """``check`` refusing a change it fails on: an exception there would kill the node's parameter service."""

    @functools.wraps(check)
    def guarded(node: NodeT, parameters: list[Parameter]) -> SetParametersResult:
        try:
            return check(node, parameters)
        except Exception as error:  # noqa: BLE001 - any bug in a check refuses the change, the node lives on
            reason = f"cannot check {', '.join(p.name for p in parameters)} ({type(error).__name__}: {error})"
            node.get_logger().error(reason)
            return refuse(reason)

    return guarded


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
