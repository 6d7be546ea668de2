"""A missing or dying participant never hangs the graph: the plant names the topic it waited for.

Also: invalid parameters are refused with a reason (never clamped), and a controller swapped at run time
continues without a bump.
"""

from __future__ import annotations

import json
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import rclpy
from rclpy.context import Context
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from rosgraph_msgs.msg import Clock

from surge_sil.bags.reader import open_bag
from surge_sil.core.config import default_config_files, load_config
from surge_sil.core.simulate import simulate
from surge_sil.errors import ExitCode
from surge_sil.graph.launcher import RunSpec, write_run_parameters
from surge_sil.graph.processes import node_command
from surge_sil.nodes.wire import BENCH_QOS

pytestmark = pytest.mark.integration

GRAPH = ("controller_node", "sensor_node", "reference_node", "wave_node", "plant_node")


def wait_for_line(path: Path, text: str, timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if path.exists() and text in path.read_text(errors="replace"):
            return
        time.sleep(0.05)
    raise AssertionError(f"'{text}' not in {path} after {timeout_s} s:\n{path.read_text(errors='replace')}")


def start_graph(group, tmp_path: Path, env: dict[str, str], nodes=GRAPH, **spec_fields) -> Path:
    """Start the graph's nodes (no recorder) with the launcher's parameter files; returns the run.yaml dir."""
    spec = RunSpec(
        config=load_config(),
        config_files=tuple(default_config_files()),
        scenario="nominal",
        controller="mrc",
        bag=tmp_path / "unused_bag",
        nodes=nodes,
        **spec_fields,
    )
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    ros_args, _ = write_run_parameters(spec, run_dir)
    for name in nodes:
        group.start(name, [*node_command(name), *ros_args], env=env)
    return run_dir


@pytest.mark.timeout(60)
def test_missing_node_fails_with_one_line_naming_its_topic(
    tmp_path: Path, ros_env, leftover_processes, surge_sil
) -> None:
    result = surge_sil(
        "run",
        "--scenario",
        "nominal",
        "--duration",
        "1",
        "--no-node",
        "wave_node",
        "--connect-timeout",
        "2",
        "--bag",
        str(tmp_path / "bag"),
        env=ros_env,
        timeout=60,
    )
    assert result.returncode == 7
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith("surge-sil run: error: plant_node failed: graph not connected after 2 s")
    assert "/surge/disturbance: no publisher" in lines[0]
    kept_logs = re.search(r"\(node logs in (\S+)\)$", lines[0])
    assert kept_logs and Path(kept_logs.group(1), "plant_node.log").is_file()
    shutil.rmtree(kept_logs.group(1))
    assert leftover_processes() == []


@pytest.mark.timeout(60)
def test_node_dying_mid_run_ends_the_run_with_the_topic_it_stopped(
    tmp_path: Path, ros_env, node_processes
) -> None:
    start_graph(node_processes, tmp_path, ros_env, duration=30.0, real_time_factor=2.0, step_timeout=1.0)
    plant_log = node_processes.nodes["plant_node"].log_path
    wait_for_line(plant_log, "graph connected", 30)
    node_processes.nodes["wave_node"].process.send_signal(signal.SIGKILL)
    plant = node_processes.nodes["plant_node"].process
    assert plant.wait(timeout=10) == 7
    log = plant_log.read_text()
    assert "step timeout: waited 1 s for /surge/disturbance stamped" in log
    assert "/surge/thrust_cmd" not in log.split("step timeout")[1].splitlines()[0]


@pytest.fixture
def parameter_client(ros_domain_id: int):
    context = Context()
    rclpy.init(context=context)
    node = Node("graph_test_client", context=context)
    executor = rclpy.executors.SingleThreadedExecutor(context=context)
    executor.add_node(node)

    latest = [0.0]
    node.create_subscription(
        Clock, "/clock", lambda m: latest.__setitem__(0, m.clock.sec + m.clock.nanosec * 1e-9), BENCH_QOS
    )

    def wait_for_clock(seconds: float, timeout_s: float = 60.0) -> None:
        deadline = time.monotonic() + timeout_s
        while latest[0] < seconds and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        assert latest[0] >= seconds, "the simulation did not advance"

    def call(target: str, parameters: list[Parameter]) -> list:
        client = AsyncParameterClient(node, target)
        assert client.wait_for_services(timeout_sec=20.0), f"{target} has no parameter services"
        future = client.set_parameters_atomically(parameters)
        executor.spin_until_future_complete(future, timeout_sec=10.0)
        assert future.done()
        return [future.result().result]

    call.wait_for_clock = wait_for_clock
    try:
        yield call
    finally:
        executor.shutdown()
        node.destroy_node()
        context.try_shutdown()


@pytest.mark.timeout(90)
def test_invalid_parameters_are_refused_with_the_valid_choices(
    tmp_path: Path, ros_env, node_processes, parameter_client
) -> None:
    start_graph(
        node_processes, tmp_path, ros_env, nodes=("controller_node", "plant_node"), connect_timeout=60.0
    )
    (refused,) = parameter_client("/controller_node", [Parameter("controller", value="no_such_preset")])
    assert not refused.successful
    assert "unknown controller 'no_such_preset'" in refused.reason and "pid_woa" in refused.reason
    (refused,) = parameter_client("/controller_node", [Parameter("discretization", value="euler")])
    assert not refused.successful and "tustin" in refused.reason
    (refused,) = parameter_client(
        "/controller_node",
        [
            Parameter("controller", value="custom"),
            Parameter("law", value="pid"),
            Parameter("gains.kp", value=-500.0),
        ],
    )
    assert not refused.successful and "kp must be >= 0" in refused.reason
    (refused,) = parameter_client("/plant_node", [Parameter("step_timeout", value=-1.0)])
    assert not refused.successful
    (refused,) = parameter_client("/plant_node", [Parameter("mode", value="realtime")])
    assert not refused.successful and "read-only" in refused.reason
    (accepted,) = parameter_client("/controller_node", [Parameter("controller", value="imc")])
    assert accepted.successful
    wait_for_line(node_processes.nodes["controller_node"].log_path, "switched at sample 0 to imc", 10)


@pytest.mark.timeout(90)
def test_controller_swap_at_run_time_is_bumpless(tmp_path: Path, ros_env, parameter_client) -> None:
    """Swap mrc -> pid_woa in the transient (paced at 1/10 real time: 6 s wall); look at u at the swap."""
    bag = tmp_path / "bag"
    run = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "surge_sil.cli",
            "run",
            "--scenario",
            "nominal",
            "--duration",
            "0.6",
            "--real-time-factor",
            "0.1",
            "--bag",
            str(bag),
            "--format",
            "json",
        ],
        env=ros_env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        parameter_client.wait_for_clock(0.2)
        (accepted,) = parameter_client("/controller_node", [Parameter("controller", value="pid_woa")])
        assert accepted.successful
        stdout, stderr = run.communicate(timeout=60)
    finally:
        run.kill()
        run.wait()
    assert run.returncode == 0, stderr
    assert (
        "pid_woa" not in json.loads(stdout)["nominal"]
    )  # the run is reported under the preset it started with
    u = open_bag(bag).series({"u": ("/surge/thrust_cmd", None)})["u"].values
    mrc = simulate(load_config(), "nominal", "mrc", duration=0.6).u[0]
    switched = int(np.argmax(np.abs(u - mrc) > 1e-9))
    assert 0 < switched < len(u) - 1, "the swap did not happen during the run"
    steps = np.abs(np.diff(u))
    typical = np.max(steps[max(0, switched - 20) : switched])
    assert steps[switched - 1] <= 2 * typical + 1e-6  # no bump at the first new-law sample


@pytest.mark.timeout(60)
def test_existing_bag_is_never_overwritten(tmp_path: Path, ros_env, leftover_processes, surge_sil) -> None:
    bag = tmp_path / "bag"
    bag.mkdir()
    (bag / "keep.txt").write_text("mine")
    result = surge_sil("run", "--duration", "1", "--bag", str(bag), env=ros_env, timeout=60)
    assert result.returncode == 6
    assert (
        result.stderr.strip() == f"surge-sil run: error: {bag}: already exists; runs never overwrite a bag, "
        "choose another --bag"
    )
    assert (bag / "keep.txt").read_text() == "mine"
    assert leftover_processes() == []


@pytest.mark.timeout(60)
@pytest.mark.parametrize(
    ("options", "message"),
    [
        (["--step-timeout", "-1"], "--step-timeout must be >= 0.001 and <= 3600 s, got -1"),
        (["--connect-timeout", "nan"], "--connect-timeout must be >= 0.001 and <= 3600 s, got nan"),
        (["--real-time-factor", "-1"], "--real-time-factor must be >= 0 and <= 1e+06, got -1"),
        (["--duration", "-1"], "--duration must be > 0 and <= 1e+07 s, got -1"),
        (["--duration", "inf"], "--duration must be > 0 and <= 1e+07 s, got inf"),
        (["--duration", "nan"], "--duration must be > 0 and <= 1e+07 s, got nan"),
        (["--scenario", "noise", "--seed", "-1"], "--seed must be >= 0 and <= 9223372036854775807, got -1"),
    ],
)
def test_a_value_the_nodes_would_refuse_is_refused_before_any_node_starts(
    tmp_path: Path, ros_env, leftover_processes, surge_sil, options: list[str], message: str
) -> None:
    bag = tmp_path / "runs" / "bag"
    result = surge_sil(
        "run", "--scenario", "nominal", "--duration", "0.5", "--bag", str(bag), *options,
        env=ros_env, timeout=60,
    )  # fmt: skip
    assert result.returncode == 2
    assert result.stderr == f"surge-sil run: error: {message}\n"
    assert not bag.parent.exists()
    assert leftover_processes() == []


@pytest.mark.timeout(60)
@pytest.mark.parametrize("in_the_way", ["a file", "/proc/forbidden", "/proc"])
def test_a_bag_whose_directory_cannot_be_created_is_refused_in_one_line(
    tmp_path: Path, ros_env, leftover_processes, surge_sil, in_the_way: str
) -> None:
    """Before any node starts: also where the parent exists but takes no new entry (/proc, even for root)."""
    if in_the_way == "a file":
        blocking = tmp_path / "a_file"
        blocking.write_text("not a directory")
        reason = f"{blocking} is not a directory"
    elif in_the_way == "/proc/forbidden":
        blocking = Path(in_the_way)
        reason = f"cannot create the directory {blocking}: No such file or directory"
    else:
        blocking = Path(in_the_way)
        reason = f"cannot create anything in {blocking}: No such file or directory"
    bag = blocking / "bag"
    result = surge_sil("run", "--scenario", "nominal", "--duration", "0.5", "--bag", str(bag), env=ros_env)
    assert result.returncode == 2
    assert result.stderr == f"surge-sil run: error: {bag}: {reason}\n"
    assert leftover_processes() == []


@pytest.mark.timeout(60)
def test_a_preset_that_cannot_be_designed_stops_the_run_and_leaves_no_bag(
    tmp_path: Path, ros_env, leftover_processes, surge_sil
) -> None:
    """The launcher designs the presets while the nodes start: a bad one ends the run as load_config would."""
    presets = tmp_path / "bad_preset.yaml"
    presets.write_text(
        "/**:\n  ros__parameters:\n    controller_names: [mrc_bad]\n"
        "    controllers:\n      mrc_bad: {law: mrc, zeta: 0.9, wn: -5.5, tau_f: 0.1}\n"
    )
    bag = tmp_path / "bag"
    result = surge_sil(
        "run", "--controller", "mrc", "--duration", "1", "--params-file", str(presets), "--bag", str(bag),
        env=ros_env, timeout=60,
    )  # fmt: skip
    assert result.returncode == 2
    assert result.stderr.strip() == (
        f"surge-sil run: error: {presets}, key 'controllers.mrc_bad': mrc: wn must be > 0, got -5.5"
    )
    assert not bag.exists()
    assert leftover_processes() == []


@pytest.mark.timeout(90)
@pytest.mark.parametrize(
    ("node", "parameter"),
    [
        ("wave_node", "lookahead:=-1"),  # outside the descriptor's integer range
        ("reference_node", "tick_topic:=/surge/lockstep_ticks"),  # sparse ticks without a lookahead
        ("controller_node", "reference_lookahead:=abc"),  # wrong type
        ("controller_node", "sync:=never"),  # not one of its names
        ("plant_node", "step_timeout:=0.0"),
        ("plant_node", "mode:=warp"),
        ("plant_node", "duration:=nan"),
        ("sensor_node", "fault_dropout_rate:=-1.0"),
        ("recorder_node", "chunk_messages:=abc"),
        ("replay_node", "rate:=fast"),
        ("plant_node", "rate_hz:=100"),  # no such parameter (plant.rate_hz): rclpy alone would ignore it
        ("controller_node", "controler:=imc"),  # refused before autostart configures a law
        ("recorder_node", "chunk_message:=5"),  # refused before the bag is created
    ],
)
def test_a_bad_start_up_parameter_ends_a_node_in_one_line_with_the_usage_code(
    tmp_path: Path, ros_env, node: str, parameter: str
) -> None:
    """A value the node or rclpy refuses at start-up is the user's to fix: exit 2, one line, no traceback."""
    files = [item for path in default_config_files() for item in ("--params-file", str(path))]
    extra = ["-p", f"bag_path:={tmp_path / 'bag'}"] if node == "recorder_node" else []
    result = subprocess.run(
        [*node_command(node), "--ros-args", *files, *extra, "-p", parameter],
        env=ros_env, capture_output=True, text=True, timeout=60, check=False,
    )  # fmt: skip
    output = (result.stdout + result.stderr).strip()
    assert result.returncode == ExitCode.USAGE, output
    assert "Traceback" not in output
    assert parameter.split(":=")[0] in output.splitlines()[-1]
    assert not (tmp_path / "bag").exists()
