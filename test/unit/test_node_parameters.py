"""Package defaults of the nodes' config parameters, and the command-line order that overrides them.

Real rclpy nodes parse real ``--ros-args`` (rcl's parser and rclpy's override table): no arguments give the
package's config, a parameter file overrides it, and a later ``-p`` overrides the file.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

rclpy = pytest.importorskip("rclpy")

from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult  # noqa: E402
from rclpy.context import Context  # noqa: E402
from rclpy.lifecycle import TransitionCallbackReturn  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402

from surge_sil.core.config import default_config_dir, load_config, load_yaml_file  # noqa: E402
from surge_sil.core.errors import ConfigError  # noqa: E402
from surge_sil.core.safe_yaml import dump_parameter_yaml  # noqa: E402
from surge_sil.nodes import parameters  # noqa: E402
from surge_sil.nodes.parameters import (  # noqa: E402
    StartupParameterError,
    command_line_parameters,
    declare,
    declare_config,
    refuse_unknown_command_line_parameters,
)

CONFIG = default_config_dir()


@pytest.fixture()
def context() -> Iterator[Context]:
    """An rclpy context of its own (no other participant is needed)."""
    context = Context()
    rclpy.init(args=[], context=context, domain_id=int(os.environ.get("ROS_DOMAIN_ID", "0")))
    yield context
    context.try_shutdown()


@pytest.fixture()
def make_node(context: Context) -> Iterator:
    """Build a node named like a bench node with the given --ros-args; destroyed after the test."""
    nodes: list[Node] = []

    def make(name: str, *arguments: str) -> Node:
        node = Node(name, context=context, cli_args=["--ros-args", *arguments] if arguments else None)
        nodes.append(node)
        return node

    yield make
    for node in nodes:
        node.destroy_node()


def parameter_file(path: Path, body: str) -> str:
    """Write a one-section (``/**``) ROS 2 parameter file and return its path."""
    path.write_text("/**:\n  ros__parameters:\n" + "".join(f"    {line}\n" for line in body.splitlines()))
    return str(path)


def test_no_arguments_give_the_package_configuration(make_node) -> None:
    package = load_config()
    node = make_node("controller_node")
    config = declare_config(node, presets=True)
    assert config.plant == package.plant
    assert config.scenarios == package.scenarios
    designs = {name: (preset.law, preset.params) for name, preset in config.controllers.items()}
    assert designs == {name: (preset.law, preset.params) for name, preset in package.controllers.items()}
    assert node.get_parameter("plant.mass").value == package.plant.mass
    assert node.get_parameter("controller_names").value == list(package.controllers)
    assert node.describe_parameter("plant.mass").read_only


def test_a_node_without_presets_declares_none(make_node) -> None:
    node = make_node("sensor_node")
    config = declare_config(node)
    assert config.controllers == {}
    assert not node.has_parameter("controller_names")
    assert config.scenario("noise").noise_std == load_config().scenario("noise").noise_std


def test_a_parameter_file_overrides_the_package_value(make_node, tmp_path: Path) -> None:
    heavy = parameter_file(tmp_path / "heavy.yaml", "plant:\n  mass: 3.5")
    config = declare_config(make_node("plant_node", "--params-file", heavy))
    assert config.plant.mass == 3.5
    assert config.plant.rate_hz == load_config().plant.rate_hz  # the rest stays the package's


def test_parameters_apply_in_command_line_order(make_node, tmp_path: Path) -> None:
    heavy = parameter_file(tmp_path / "heavy.yaml", "plant:\n  mass: 3.5")
    later = declare_config(make_node("plant_node", "--params-file", heavy, "-p", "plant.mass:=4.5"))
    assert later.plant.mass == 4.5  # -p after the file wins
    earlier = declare_config(make_node("wave_node", "-p", "plant.mass:=4.5", "--params-file", heavy))
    assert earlier.plant.mass == 3.5  # a file after the -p wins


def test_rov_dropin_file_then_p_controller_takes_effect(make_node) -> None:
    files = [
        item
        for name in ("plant", "controllers", "rov_dropin")
        for item in ("--params-file", str(CONFIG / f"{name}.yaml"))
    ]
    dropin = make_node("controller_node", *files)
    declare_config(dropin, presets=True)  # no scenario file: the package's scenarios are the defaults
    assert declare(dropin, "controller", "mrc", "preset") == "imc"
    chosen = make_node("controller_node", *files, "-p", "controller:=mrc")
    declare_config(chosen, presets=True)
    assert declare(chosen, "controller", "imc", "preset") == "mrc"


def test_a_user_preset_file_adds_to_the_package_presets(make_node, tmp_path: Path) -> None:
    mine = parameter_file(
        tmp_path / "mine.yaml",
        "controller_names: [mine]\ncontrollers:\n  mine: {law: pid, kp: 100.0, ki: 50.0, kd: 0.0, tf: 100.0}",
    )
    node = make_node("controller_node", "--params-file", mine)
    config = declare_config(node, presets=True)
    assert list(config.controllers) == [*load_config().controllers, "mine"]
    assert config.controller("mine").params["kp"] == 100.0
    assert node.get_parameter("controller_names").value == list(config.controllers)


def test_a_missing_value_says_what_to_pass(make_node, tmp_path: Path) -> None:
    incomplete = parameter_file(
        tmp_path / "mine.yaml", "scenario_names: [mine]\nscenarios:\n  mine: {wave_enabled: true}"
    )
    with pytest.raises(ConfigError) as raised:
        declare_config(make_node("plant_node", "--params-file", incomplete))
    message = str(raised.value)
    assert "\n" not in message
    assert "key 'scenarios.mine.duration'" in message
    assert "pass --params-file FILE (a file that sets it) or -p scenarios.mine.duration:=VALUE" in message
    assert message.endswith("the package config does not set it")


def test_without_the_package_config_the_error_says_where_it_looked(
    make_node, monkeypatch: pytest.MonkeyPatch
) -> None:
    def not_installed() -> list[Path]:
        raise ConfigError("cannot find the configuration directory", source="/nowhere")

    monkeypatch.setattr(parameters, "default_config_files", not_installed)
    parameters.package_defaults.cache_clear()
    try:
        with pytest.raises(ConfigError) as raised:
            declare_config(make_node("wave_node"))
    finally:
        parameters.package_defaults.cache_clear()
    message = str(raised.value)
    assert message.startswith("wave_node parameters, key 'plant.")
    assert "pass --params-file FILE" in message
    assert "the package config was not found (/nowhere: cannot find the configuration directory" in message


def test_a_check_that_fails_refuses_the_change_and_the_node_lives_on(make_node) -> None:
    """A bug in a parameter check (here an OverflowError) refuses that change; later changes still work."""

    class Probe(Node):
        @parameters.guarded_check
        def check(self, changes: list[rclpy.parameter.Parameter]) -> SetParametersResult:
            if any(change.value > 1e300 for change in changes):
                raise OverflowError("cannot convert float to nanoseconds")
            return parameters.accept()

    node = make_node("probe")
    probe = Probe("guarded_probe", context=node.context)
    try:
        probe.declare_parameter("timeout", 1.0)
        probe.add_on_set_parameters_callback(probe.check)
        [refused] = probe.set_parameters([rclpy.parameter.Parameter("timeout", value=1e308)])
        assert not refused.successful
        assert "timeout (OverflowError: cannot convert float to nanoseconds)" in refused.reason
        [accepted] = probe.set_parameters([rclpy.parameter.Parameter("timeout", value=2.0)])
        assert accepted.successful and probe.get_parameter("timeout").value == 2.0
    finally:
        probe.destroy_node()


#: Plain scalars where YAML 1.1 (PyYAML) and rcl disagree, and their neighbours (a node reads them as rcl).
SCALARS = (
    "1e9 -2E-3 1e+9 nan NaN -inf Infinity 1_000 1:30 0b101 0o17 ~ null y n Y N yes on Off true FALSE tRue "
    "0x1F -0x10 +0x1F 017 0777 0778 08 09.5 0x1p3 0x1.8p1 +1 -0 .5 1. .inf -.inf +.inf .nan .NaN +.nan "
    "99999999999999999999 9223372036854775807 9223372036854775808 -9223372036854775809 1e400 -1e400 "
    "1e-400 1e-310 2e-308 2.2250738585072014e-308 0x1p-1074 0x1p-1080 0e-999 12abc 1e 1.5e 0x nan(abc) 1,5 "
    "0000000000000000000000000001 -0x8000000000000000 0x8000000000000000 0777777777777777777777 "
    "07777777777777777777777 0xFFFFFFFFFFFFFFFFFFFF"
).split()


def test_parameter_files_are_typed_as_rcl_types_them_for_a_node(make_node, tmp_path: Path) -> None:
    """The offline tools and a node read one value from one file: ``1e9`` a double, ``1:30`` a string."""
    path = parameter_file(tmp_path / "scalars.yaml", "\n".join(f"k{i}: {v}" for i, v in enumerate(SCALARS)))
    ours = load_yaml_file(path)["/**"]["ros__parameters"]
    node = make_node("scalars", "--params-file", path)
    kinds = {bool: Parameter.Type.BOOL, int: Parameter.Type.INTEGER, float: Parameter.Type.DOUBLE}
    for index, text in enumerate(SCALARS):
        theirs = node.declare_parameter(f"k{index}", descriptor=ParameterDescriptor(dynamic_typing=True))
        mine = ours[f"k{index}"]
        assert theirs.type_ == kinds.get(type(mine), Parameter.Type.STRING), text
        assert theirs.value == mine or (math.isnan(theirs.value) and math.isnan(mine)), text


def test_parameter_files_we_write_reach_a_node_as_written(make_node, tmp_path: Path) -> None:
    """run.yaml, a campaign entry's and a tuned preset's file: PyYAML left ``y``, ``1e5``, ``nan`` plain."""
    values = {f"s{i}": text for i, text in enumerate(SCALARS)}
    values.update(number=1e-05, integer=-(2**63), flag=False, gains=[0.5, 2.0], infinite=float("inf"))
    path = tmp_path / "written.yaml"
    path.write_text(dump_parameter_yaml({"/**": {"ros__parameters": values}}))
    node = make_node("written", "--params-file", str(path))
    for name, value in values.items():
        got = node.declare_parameter(name, descriptor=ParameterDescriptor(dynamic_typing=True)).value
        assert got == value, name


@pytest.mark.parametrize(
    "arguments",
    [
        ["--ros-args", "-p", "a:=1", "--param", "b.c:=x"],
        ["--ros-args", "-p", "plant_node:a:=1", "-p", "wave_node:b:=2"],  # rcl's node-name prefix
        ["--ros-args", "-r", "__node:=hull", "-p", "hull:a:=1", "-p", "plant_node:b:=2"],  # renamed node
        ["--ros-args", "-r", "in:=out", "--log-level", "warn", "-p", "a:=[1, 2]"],
        ["--ros-args", "-p", "a:=1", "--", "-p", "b:=2", "--ros-args", "-p", "c:=3"],  # `--` ends a section
        ["-p", "a:=1", "--ros-args", "-p", "b:=2"],  # before --ros-args: the program's own
    ],
)
def test_the_command_line_parameter_names_are_those_rcl_gives_the_node(
    context: Context, arguments: list[str]
) -> None:
    """What ``-p`` sets for a node, against rcl's own override table for that node (no file given)."""
    node = Node(
        "plant_node",
        context=context,
        cli_args=arguments,
        automatically_declare_parameters_from_overrides=True,
    )
    try:
        built_in = {"use_sim_time", "start_type_description_service"}
        assert command_line_parameters(["prog", *arguments], node.get_name()) == [
            name for name in node._parameters if name not in built_in
        ]
    finally:
        node.destroy_node()


def test_a_command_line_name_the_node_never_declared_is_refused_naming_the_nearest(
    make_node, tmp_path: Path
) -> None:
    """An undeclared override is ignored by rclpy; a ``-p`` near one of the node's names is refused.

    A file's names, and a ``-p`` of another node's (``autostart``, ``gains.kp``), pass.
    """
    others = parameter_file(tmp_path / "graph.yaml", "bag_path: run.mcap\nstep_timeout: 2.0")
    arguments = ("--params-file", others, "-p", "autostart:=false", "-p", "gains.kp:=1.0")
    arguments += ("-p", "plant.mass:=3.0", "-p", "rate_hz:=100")
    node = make_node("plant_node", *arguments)
    declare_config(node)
    with pytest.raises(StartupParameterError) as refused:
        refuse_unknown_command_line_parameters(node, ["plant_node", "--ros-args", *arguments])
    assert str(refused.value) == (
        "-p rate_hz: plant_node has no parameter 'rate_hz'; did you mean 'plant.rate_hz'? "
        "(`ros2 param list /plant_node` lists them)"
    )
    assert refused.value.exit_code == 2
    refuse_unknown_command_line_parameters(node, ["plant_node", "--ros-args", *arguments[:-2]])  # passes


@pytest.mark.parametrize(("sync", "history"), [("stamp", "KEEP_ALL"), ("latest", "KEEP_LAST")])
def test_a_controller_on_the_wall_clock_keeps_no_command_for_a_slow_reader(
    context: Context, sync: str, history: str
) -> None:
    """Lockstep ('stamp') loses no command; 'latest' (real time, a vehicle) keeps the last 1000 only.

    A keep-all writer blocks once a stuck reader has let its history fill, and then fails the publish:
    the command loop of a vehicle must neither stall nor die for a reader of its command.
    """
    from rclpy.qos import HistoryPolicy

    from surge_sil.nodes.controller_node import ControllerNode

    node = ControllerNode(context=context, parameter_overrides=[Parameter("sync", value=sync)])
    try:
        assert node.state_label == "active"
        assert node.publisher.qos_profile.history == HistoryPolicy[history]
    finally:
        node.destroy_node()


def test_command_sign_and_scale_are_wiring_set_at_start_and_refused_live(context: Context) -> None:
    """A live flip of the sign (+60 N -> -60 N in one step) or a 1e6 scale would bypass slew and u_max."""
    from surge_sil.nodes.controller_node import ControllerNode

    overrides = [Parameter("sync", value="latest"), Parameter("command_sign", value=-1.0)]
    node = ControllerNode(context=context, parameter_overrides=overrides)
    try:
        assert node.io.command_sign == -1.0  # the wiring, given at start
        for name, value in (("command_sign", 1.0), ("command_scale", 1_000_000.0)):
            [result] = node.set_parameters([Parameter(name, value=value)])
            assert not result.successful and "read-only" in result.reason, (name, result.reason)
            assert node.describe_parameter(name).read_only
        assert (node.io.command_sign, node.io.command_scale) == (-1.0, 1.0)
    finally:
        node.destroy_node()


@pytest.mark.parametrize(
    ("name", "value", "reason"),
    [
        ("u_max", -5.0, "need u_min <= 0 <= u_max"),
        ("measurement_timeout", math.inf, "key 'measurement_timeout': must be >= 0"),
        ("slew_rate", math.inf, "key 'slew_rate': must be finite and >= 0"),
    ],
)
def test_an_unconfigured_controller_refuses_a_value_configure_would_refuse(
    context: Context, name: str, value: float, reason: str
) -> None:
    """They were accepted, and configure then failed with the reason only in the node's log."""
    from surge_sil.nodes.controller_node import ControllerNode

    node = ControllerNode(context=context, parameter_overrides=[Parameter("autostart", value=False)])
    try:
        assert node.state_label == "unconfigured"
        [result] = node.set_parameters([Parameter(name, value=value)])
        assert not result.successful and reason in result.reason, result.reason
        assert node.trigger_configure() == TransitionCallbackReturn.SUCCESS  # the old values were kept
    finally:
        node.destroy_node()


def test_a_dropped_inputs_reason_names_the_topic_as_remapped(context: Context) -> None:
    """The status named /surge/reference when the setpoint came on /surge/speed_setpoint."""
    from surge_sil.interface import StampedCodec
    from surge_sil.nodes.controller_node import ControllerNode

    remap = ["--ros-args", "-r", "/surge/reference:=/surge/speed_setpoint"]
    overrides = [Parameter("sync", value="latest"), Parameter("expected_subscribers", value=0)]
    node = ControllerNode(context=context, cli_args=remap, parameter_overrides=overrides)
    try:
        node.on_deadline(time.monotonic_ns())  # the inputs' gate opens at once
        [setpoint] = [s for s in node.subscriptions if s.topic_name == "/surge/speed_setpoint"]
        setpoint.callback(StampedCodec("odom").encode(0, 0.5))
        assert node.io.supervisor.last_error == "/surge/speed_setpoint: frame_id 'odom' != 'base_link'"
    finally:
        node.destroy_node()


def test_the_rov_dropin_file_opens_the_inputs_without_a_reader_of_the_command(context: Context) -> None:
    """On a robot nothing need read the command before the DVL counts (lockstep's readiness gate is off)."""
    from surge_sil.nodes.controller_node import ControllerNode

    files = [
        a
        for n in ("plant", "controllers", "rov_dropin")
        for a in ("--params-file", str(CONFIG / f"{n}.yaml"))
    ]
    node = ControllerNode(context=context, cli_args=["--ros-args", *files])
    try:
        assert node.state_label == "unconfigured"  # autostart false in the file
        assert node.trigger_configure() == TransitionCallbackReturn.SUCCESS
        node.on_deadline(time.monotonic_ns())  # the gate's poll
        assert node.publisher.get_subscription_count() == 0
        assert len(node.inputs) == 2
    finally:
        node.destroy_node()


def test_a_controller_that_waits_for_a_reader_of_its_command_says_so_once(
    context: Context, capfd: pytest.CaptureFixture[str]
) -> None:
    from surge_sil.nodes.controller_node import ControllerNode

    node = ControllerNode(context=context)  # autostart: configured and active, expected_subscribers 1
    try:
        for _ in range(3):
            node.on_deadline(time.monotonic_ns())
        assert node.inputs == []
    finally:
        node.destroy_node()
    told = "waiting for 1 matched reader(s) of /surge/thrust_cmd before subscribing to /surge/measured_speed "
    told += "and /surge/reference (expected_subscribers; 0 = subscribe at once)"
    assert capfd.readouterr().err.count(told) == 1


@pytest.mark.parametrize(
    ("overrides", "reason"),
    [
        (
            {"controller": "pid_pso", "gains.kp": 50.0},
            "parameter gains.kp: ignored unless controller is 'custom' (it is 'pid_pso'); "
            "give -p controller:=custom or drop it",
        ),
        (
            {"controller": "imc", "law": "pid"},
            "parameter law: ignored unless controller is 'custom' (it is 'imc'); "
            "give -p controller:=custom or drop it",
        ),
        (
            {"controller": "custom", "law": "pid", "gains.lambda": 0.3},
            "parameter gains.lambda: ignored by law 'pid' (its gains: gains.kd, gains.ki, gains.kp, "
            "gains.tf); give -p controller:=custom or drop it",
        ),
    ],
)
def test_a_law_or_gain_the_controller_would_ignore_is_refused_at_start(
    context: Context, overrides: dict, reason: str
) -> None:
    """``-p gains.kp:=50.0`` with a preset ran the preset's kp = 108.8, silently (autostart off too)."""
    from surge_sil.nodes.controller_node import ControllerNode

    given = [Parameter("autostart", value=False), *(Parameter(k, value=v) for k, v in overrides.items())]
    with pytest.raises(StartupParameterError) as refused:
        ControllerNode(context=context, parameter_overrides=given)
    assert str(refused.value) == reason
    assert refused.value.exit_code == 2


def test_a_law_or_gain_the_controller_would_ignore_is_refused_live(context: Context) -> None:
    """A live ``gains.kp`` under a preset was accepted and changed nothing; the way to it is custom first."""
    from surge_sil.nodes.controller_node import ControllerNode

    node = ControllerNode(context=context, parameter_overrides=[Parameter("controller", value="pid_pso")])
    try:
        [result] = node.set_parameters([Parameter("gains.kp", value=50.0)])
        assert not result.successful
        assert result.reason == (
            "gains.kp: ignored unless controller is 'custom' (it is 'pid_pso'); "
            "set controller and law first, or in the same call"
        )
        [result] = node.set_parameters([Parameter("gains.kp", value=node.get_parameter("gains.kp").value)])
        assert result.successful  # no change (a `ros2 param load` of a dump): nothing to ignore
        change = [Parameter("controller", value="custom"), Parameter("gains.kp", value=50.0)]
        assert node.set_parameters_atomically(change).successful
        assert (node.law.law, node.law.params["kp"]) == ("pid", 50.0)
        [result] = node.set_parameters([Parameter("gains.lambda", value=0.3)])
        assert not result.successful and result.reason.startswith("gains.lambda: ignored by law 'pid'")
        assert node.set_parameters([Parameter("controller", value="mrc")])[0].successful  # back to a preset
    finally:
        node.destroy_node()


def test_a_deadband_above_u_max_is_refused_at_start_and_live(context: Context) -> None:
    """Every forward command would have gone out as 0 N; it was accepted at start and live."""
    from surge_sil.nodes.controller_node import ControllerNode

    told = "key 'deadband': 60 N is above |u_max| 50 N: every forward command would be sent as 0 N"
    u_max, deadband = Parameter("u_max", value=50.0), Parameter("deadband", value=60.0)
    with pytest.raises(StartupParameterError) as refused:
        ControllerNode(context=context, parameter_overrides=[u_max, deadband])  # autostart: configure
    assert str(refused.value).startswith(f"safety parameters: {told}")
    node = ControllerNode(context=context, parameter_overrides=[u_max])
    try:
        [result] = node.set_parameters([deadband])
        assert not result.successful and told in result.reason, result.reason
        assert node.get_parameter("deadband").value == 0.0
        assert node.io.supervisor.controller.limits.deadband == 0.0
    finally:
        node.destroy_node()


def test_an_unconfigured_controller_says_so_on_its_status(context: Context) -> None:
    """``ros2 topic echo /controller_node/status`` printed nothing until configure (autostart off)."""
    from diagnostic_msgs.msg import DiagnosticStatus

    from surge_sil.nodes.controller_node import ControllerNode

    overrides = [Parameter("autostart", value=False), Parameter("controller", value="bogus")]
    node = ControllerNode(context=context, parameter_overrides=overrides)
    sent: list[DiagnosticStatus] = []
    node.io.status_publisher.publish = sent.append
    try:
        node.on_deadline(node.deadline_ns())
        [status] = sent
        values = {v.key: v.value for v in status.values}
        assert (status.level, status.message) == (
            DiagnosticStatus.WARN,
            "unconfigured: not armed, no command published",
        )
        assert (values["lifecycle_state"], values["armed"], values["last_error"]) == (
            "unconfigured",
            "false",
            "",
        )
        assert node.trigger_configure() == TransitionCallbackReturn.FAILURE
        node.on_deadline(node.deadline_ns())
        values = {v.key: v.value for v in sent[-1].values}
        assert values["last_error"].startswith("configure refused: unknown controller 'bogus'; valid: ")
        assert node.set_parameters([Parameter("controller", value="imc")])[0].successful
        assert node.trigger_configure() == TransitionCallbackReturn.SUCCESS
        node.on_deadline(node.deadline_ns())
        values = {v.key: v.value for v in sent[-1].values}
        assert (values["lifecycle_state"], values["law"], values["last_error"]) == (
            "inactive",
            "imc (imc, tustin)",
            "",
        )
    finally:
        node.destroy_node()


@pytest.fixture()
def graph_nodes(context: Context, tmp_path: Path) -> Iterator[list[Node]]:
    """The six nodes of a graph, built with the package's configuration (the recorder's bag in tmp_path)."""
    from surge_sil.nodes.controller_node import ControllerNode
    from surge_sil.nodes.plant_node import PlantNode
    from surge_sil.nodes.recorder_node import RecorderNode
    from surge_sil.nodes.reference_node import ReferenceNode
    from surge_sil.nodes.sensor_node import SensorNode
    from surge_sil.nodes.wave_node import WaveNode

    bag = [Parameter("bag_path", value=str(tmp_path / "bag"))]
    nodes = [
        kind(context=context) for kind in (PlantNode, WaveNode, SensorNode, ReferenceNode, ControllerNode)
    ]
    nodes.append(RecorderNode(context=context, parameter_overrides=bag))
    yield nodes
    for node in nodes:
        node.destroy_node()


def test_a_name_of_any_graph_node_given_to_every_node_passes_and_bag_is_refused(graph_nodes) -> None:
    """``-p bag:=/x`` on the recorder (its name is bag_path) recorded to rosbag2_<date> silently.

    A name another node of the graph declares is no typo (one ``-p`` goes to every node): ``deadband``
    (the controller's) was refused on the plant as ``plant.actuator.deadband``, ``duration`` on the
    sensor, ``reference`` on the controller. GRAPH_PARAMETERS is every name the graph's nodes declare.
    """
    built_in = {"use_sim_time", "start_type_description_service"}
    names = {node.get_name(): set(node.list_parameters([], 0).names) - built_in for node in graph_nodes}
    config = set(parameters._CONFIG_DESCRIPTIONS)
    own = {n for declared in names.values() for n in declared if n not in config and "." not in n}
    assert own == parameters.GRAPH_PARAMETERS
    every = sorted(set().union(*names.values()))
    for node in graph_nodes:
        argv = ["node", "--ros-args", *(a for name in every for a in ("-p", f"{name}:=1"))]
        refuse_unknown_command_line_parameters(node, argv)  # passes
    recorder = graph_nodes[-1]
    with pytest.raises(StartupParameterError) as refused:
        refuse_unknown_command_line_parameters(recorder, ["recorder_node", "--ros-args", "-p", "bag:=/x"])
    assert str(refused.value) == (
        "-p bag: recorder_node has no parameter 'bag'; did you mean 'bag_path'? "
        "(`ros2 param list /recorder_node` lists them)"
    )
    controller = graph_nodes[-2]
    for typo in ("gains.kpp", "controllers.mrc.wm"):  # the controller's own families are still checked
        with pytest.raises(StartupParameterError, match=f"-p {typo}: controller_node has no parameter"):
            refuse_unknown_command_line_parameters(controller, ["c", "--ros-args", "-p", f"{typo}:=1.0"])
