"""A Jazzy user's `colcon build` of this repository: the installed layout, environment and executables."""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from surge_sil.nodes.spinning import STOP_WATCHDOG_S

pytestmark = pytest.mark.integration

REPO = Path(__file__).resolve().parents[2]
PACKAGE = "surge_sil"
NODE_EXECUTABLES = (
    "plant_node",
    "wave_node",
    "sensor_node",
    "reference_node",
    "controller_node",
    "recorder_node",
    "replay_node",
)
SITE_PACKAGES = f"lib/python{sys.version_info.major}.{sys.version_info.minor}/site-packages"


def colcon_command() -> list[str]:
    """The colcon of this interpreter's environment (the `colcon` script, or its entry point)."""
    pytest.importorskip("colcon_core", reason="colcon is not installed here (pip install -e '.[test]')")
    script = Path(sys.executable).with_name("colcon")
    if script.is_file():
        return [str(script)]
    found = shutil.which("colcon")
    if found:
        return [found]
    return [sys.executable, "-c", "import sys; from colcon_core.command import main; sys.exit(main())"]


def colcon_build(root: Path, *options: str) -> Path:
    """Run `colcon build` of the repository into ``root``, never into the source tree; return install/."""
    build = subprocess.run(
        [
            *colcon_command(),
            "--log-base",
            str(root / "log"),
            "build",
            "--base-paths",
            str(REPO),
            "--build-base",
            str(root / "build"),
            "--install-base",
            str(root / "install"),
            "--event-handlers",
            "console_direct-",
            *options,
        ],
        cwd=root,
        capture_output=True,
        text=True,
        timeout=180,
        check=False,
    )
    assert build.returncode == 0, f"colcon build failed:\n{build.stdout}\n{build.stderr}"
    assert "1 package finished" in build.stdout, build.stdout
    return root / "install"


@pytest.fixture(scope="module")
def colcon_install(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A plain `colcon build` of the repository, shared by the tests of this module."""
    return colcon_build(tmp_path_factory.mktemp("colcon"))


def assert_ament_layout(install: Path) -> None:
    """Check what `ros2 run` / `ros2 launch` and ament_index_python need in an install prefix."""
    prefix = install / PACKAGE
    share = prefix / "share" / PACKAGE
    executables = prefix / "lib" / PACKAGE
    for name in ("surge-sil", *NODE_EXECUTABLES):
        assert (executables / name).is_file(), f"missing lib/{PACKAGE}/{name}"
        assert os.access(executables / name, os.X_OK), f"lib/{PACKAGE}/{name} is not executable"
    assert (prefix / "share" / "ament_index" / "resource_index" / "packages" / PACKAGE).is_file()
    assert (share / "package.xml").read_bytes() == (REPO / "package.xml").read_bytes()
    source_configs = sorted(p.name for p in (REPO / "config").iterdir() if p.suffix in (".yaml", ".xml"))
    assert "fastdds_sil.xml" in source_configs
    assert sorted(path.name for path in (share / "config").iterdir()) == source_configs
    assert (share / "launch" / "sil.launch.py").is_file()
    # The build wrote none of its trees into the source checkout.
    assert not any((REPO / name).exists() for name in ("build", "install", "log"))


def sourced_environment(install: Path) -> dict[str, str]:
    """The environment after `source install/setup.bash`, as a Jazzy user's shell would have it."""
    dump = subprocess.run(
        ["bash", "-c", f'source "{install / "setup.bash"}" && env -0'],
        capture_output=True,
        text=True,
        timeout=60,
        check=True,
    )
    environment = dict(entry.split("=", 1) for entry in dump.stdout.split("\0") if "=" in entry)
    environment.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    return environment


@pytest.mark.timeout(240)
def test_colcon_install_has_the_ament_layout(colcon_install: Path) -> None:
    assert_ament_layout(colcon_install)
    assert (colcon_install / PACKAGE / SITE_PACKAGES / PACKAGE / "core" / "config.py").is_file()


@pytest.mark.timeout(240)
def test_symlink_install_has_the_ament_layout(tmp_path: Path) -> None:
    install = colcon_build(tmp_path, "--symlink-install")
    assert_ament_layout(install)
    share_config = install / PACKAGE / "share" / PACKAGE / "config"
    assert all(path.is_symlink() for path in share_config.glob("*.yaml"))


@pytest.mark.timeout(240)
def test_sourced_colcon_install_runs_from_its_own_prefix(colcon_install: Path, tmp_path: Path) -> None:
    prefix = colcon_install / PACKAGE
    environment = sourced_environment(colcon_install)
    assert str(prefix) in environment["AMENT_PREFIX_PATH"].split(os.pathsep)
    assert str(prefix / SITE_PACKAGES) in environment["PYTHONPATH"].split(os.pathsep)

    probe = subprocess.run(
        [
            sys.executable,
            "-c",
            "import surge_sil; from surge_sil.core.config import default_config_dir; "
            "print(surge_sil.__file__); print(default_config_dir())",
        ],
        cwd=tmp_path,
        env=environment,
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert probe.returncode == 0, probe.stderr
    module_file, config_dir = probe.stdout.split()
    assert Path(module_file) == prefix / SITE_PACKAGES / PACKAGE / "__init__.py"
    assert Path(config_dir) == prefix / "share" / PACKAGE / "config"

    cli = subprocess.run(
        [str(prefix / "lib" / PACKAGE / "surge-sil"), "--help"],
        cwd=tmp_path,
        env=environment,
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert cli.returncode == 0, cli.stderr
    assert cli.stdout.startswith("usage: surge-sil")


SHORT_RUN_S = 0.5  # 101 samples at 200 Hz: enough to prove the graph steps, short enough for CI
#: A node not gone this long after SIGINT is stuck (they exit in ~0.1 s); its stop watchdog ends it later.
NATIVE_STACK_AFTER_S = STOP_WATCHDOG_S / 2


def stop_all(processes: dict[str, subprocess.Popen[str]]) -> dict[str, str]:
    """SIGINT each process still running and wait for it, one after another; return each one's output.

    One at a time: the three shutdown hangs CI saw (never reproduced by hand) all came with every node told
    to stop at once, in Fast DDS's teardown of readers (rcl_node_fini; the lifecycle state machine's
    services): most likely the deadlock of Fast-DDS issue 6502 (a timer unregistered while the event
    thread's callback waits for a lock the destroying thread holds), which peers leaving at the same time
    make likelier. The nodes bound that hang themselves (stop watchdog: exit 1); this test is
    about the installed layout. A node still there ``NATIVE_STACK_AFTER_S`` after its SIGINT gets its
    native stacks (gdb, where there is one) appended to its output; SIGKILL after 30 s more.
    """
    outputs = {}
    for name, process in processes.items():
        if process.poll() is None:
            process.send_signal(signal.SIGINT)
        stacks = ""
        try:
            output = process.communicate(timeout=NATIVE_STACK_AFTER_S)[0]
        except subprocess.TimeoutExpired:
            stacks = native_stacks(process.pid)
            try:
                output = process.communicate(timeout=30)[0]
            except subprocess.TimeoutExpired:
                os.killpg(process.pid, signal.SIGKILL)
                output = process.communicate()[0] + "\n[killed: no exit 30 s after SIGINT]"
        outputs[name] = output + stacks
    return outputs


def native_stacks(pid: int) -> str:
    """Every thread's native stack of process ``pid`` (gdb batch mode), or why there is none."""
    gdb = shutil.which("gdb")
    if gdb is None:
        return "\n[no gdb for the native stacks]"
    result = subprocess.run(
        [gdb, "-p", str(pid), "-batch", "-ex", "thread apply all bt"],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    return f"\n[native stacks {NATIVE_STACK_AFTER_S:g} s after SIGINT]\n{result.stdout}{result.stderr}"


@pytest.mark.timeout(240)
def test_installed_nodes_run_a_lockstep_graph(
    colcon_install: Path, tmp_path: Path, ros_env: dict[str, str]
) -> None:
    """What `ros2 run surge_sil <node>` starts: the five bench nodes from lib/surge_sil, one short run."""
    prefix = colcon_install / PACKAGE
    config = prefix / "share" / PACKAGE / "config"
    plant_parameters = yaml.safe_load((config / "plant.yaml").read_text())["/**"]["ros__parameters"]
    rate_hz = plant_parameters["plant"]["rate_hz"]
    environment = sourced_environment(colcon_install)
    environment.update({name: ros_env[name] for name in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE")})
    parameter_files = []
    for name in ("plant", "scenarios", "controllers"):
        parameter_files += ["--params-file", str(config / f"{name}.yaml")]
    report = tmp_path / "plant_report.json"
    run_parameters = {
        "plant_node": [f"duration:={SHORT_RUN_S}", f"report_file:={report}", "connect_timeout:=60.0"],
        "wave_node": ["seed:=3"],
        "sensor_node": ["seed:=3"],
        "reference_node": [],
        "controller_node": ["controller:=mrc"],
    }
    processes: dict[str, subprocess.Popen[str]] = {}
    try:
        for executable, parameters in run_parameters.items():
            arguments = ["scenario:=noise_wave", "use_sim_time:=true", *parameters]
            processes[executable] = subprocess.Popen(
                [
                    str(prefix / "lib" / PACKAGE / executable),
                    "--ros-args",
                    *parameter_files,
                    *(item for argument in arguments for item in ("-p", argument)),
                ],
                cwd=tmp_path,
                env=environment,
                stdout=subprocess.PIPE,
                stderr=subprocess.STDOUT,
                text=True,
                start_new_session=True,
            )
        try:
            processes["plant_node"].wait(timeout=120)
        except subprocess.TimeoutExpired:
            pass
    finally:
        plant_code = processes["plant_node"].poll() if "plant_node" in processes else None
        outputs = stop_all(processes)
    log = "\n".join(f"--- {name}\n{text}" for name, text in outputs.items())
    assert plant_code == 0, log
    summary = json.loads(report.read_text())
    assert summary["status"] == "ok", summary
    assert summary["published"] == summary["samples"] == round(SHORT_RUN_S * rate_hz) + 1
    exit_codes = {name: process.returncode for name, process in processes.items()}
    assert exit_codes == dict.fromkeys(processes, 0), log


#: A node started with no arguments is in the ROS graph within this [s]: seven cold interpreters side by
#: side on 2 vCPUs took 3.7-4.9 s to get there on an AMD EPYC VM whose host was stealing CPU (2026-12-17).
GRAPH_TIMEOUT_S = 10.0
STAY_UP_S = 1.0
#: `ros2 run PACKAGE EXECUTABLE ARGS...` for a shell without the ros2 CLI (CI): exec the installed executable,
#: which is what `ros2 run` starts. Command lines documented for `ros2 run` then run verbatim.
ROS2_RUN_STAND_IN = (
    'ros2() {{ [ "$1" = run ] || return 127; p=$2 e=$3; shift 3; exec "{prefix}/lib/$p/$e" "$@"; }}'
)


def start_sourced(install: Path, command: str, cwd: Path, env: dict[str, str]) -> subprocess.Popen[str]:
    """``bash -c 'source install/setup.bash && <command>'`` in a session of its own (a terminal's Ctrl-C)."""
    stand_in = ROS2_RUN_STAND_IN.format(prefix=install / PACKAGE)
    return subprocess.Popen(
        ["bash", "-c", f'source "{install / "setup.bash"}" && {stand_in} && {command}'],
        cwd=cwd,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
    )


@pytest.fixture()
def graph_probe(ros_env: dict[str, str]):
    """An rclpy node in the test's domain that sees the ROS graph (node names, parameter services)."""
    rclpy = pytest.importorskip("rclpy")
    from rclpy.context import Context

    context = Context()
    rclpy.init(args=[], context=context, domain_id=int(ros_env["ROS_DOMAIN_ID"]))
    node = rclpy.create_node("colcon_layout_probe", context=context)
    yield node
    node.destroy_node()
    context.try_shutdown()


def wait_in_graph(probe, names: dict[str, float], timeout_s: float) -> dict[str, float]:
    """Seconds from each name's start (monotonic) to its node being in the graph; absent ones left out."""
    seen: dict[str, float] = {}
    deadline = max(names.values()) + timeout_s
    while len(seen) < len(names) and time.monotonic() < deadline:
        present = {name for name, namespace in probe.get_node_names_and_namespaces() if namespace == "/"}
        now = time.monotonic()
        seen.update({name: now - names[name] for name in names if name in present and name not in seen})
        time.sleep(0.05)
    return seen


def interrupt(processes: dict[str, subprocess.Popen[str]], timeout_s: float = 15.0) -> dict[str, str]:
    """SIGINT each process's group as a terminal's Ctrl-C does; wait for it (SIGKILL after timeout_s)."""
    for process in processes.values():
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGINT)
    outputs = {}
    for name, process in processes.items():
        try:
            outputs[name] = process.communicate(timeout=timeout_s)[0]
        except subprocess.TimeoutExpired:
            os.killpg(process.pid, signal.SIGKILL)
            outputs[name] = process.communicate()[0] + f"\n[killed: no exit {timeout_s:g} s after SIGINT]"
    return outputs


@pytest.mark.timeout(240)
def test_every_installed_node_runs_with_no_arguments(
    colcon_install: Path, tmp_path: Path, ros_env: dict[str, str], graph_probe
) -> None:
    """`ros2 run surge_sil <node>` with no arguments: in the graph within 10 s, up, and a clean Ctrl-C.

    Side by side in one domain, on the package's own configuration (share/surge_sil/config). The
    recorder writes rosbag2_<date-time> into its working directory; replay_node has nothing to play.
    """
    lib = colcon_install / PACKAGE / "lib" / PACKAGE
    nodes = [name for name in NODE_EXECUTABLES if name != "replay_node"]
    processes: dict[str, subprocess.Popen[str]] = {}
    started: dict[str, float] = {}
    try:
        replay = start_sourced(colcon_install, f'exec "{lib / "replay_node"}"', tmp_path, ros_env)
        for name in nodes:
            started[name] = time.monotonic()
            processes[name] = start_sourced(colcon_install, f'exec "{lib / name}"', tmp_path, ros_env)
        seen = wait_in_graph(graph_probe, started, GRAPH_TIMEOUT_S)
        time.sleep(STAY_UP_S)
        running = {name: process.poll() is None for name, process in processes.items()}
    finally:
        outputs = interrupt(processes)
        replay_output = interrupt({"replay_node": replay})["replay_node"]
    log = "\n".join(f"--- {name}\n{text}" for name, text in outputs.items())
    late = {name: seen.get(name) for name in nodes if seen.get(name, GRAPH_TIMEOUT_S + 1) > GRAPH_TIMEOUT_S}
    assert not late, f"not in the graph within {GRAPH_TIMEOUT_S:g} s: {late} (seen after: {seen})\n{log}"
    assert all(running.values()), f"ended before SIGINT: {running}\n{log}"
    assert {name: process.returncode for name, process in processes.items()} == dict.fromkeys(nodes, 0), log
    assert "Traceback" not in log, log
    bags = [path for path in tmp_path.iterdir() if path.name.startswith("rosbag2_")]
    assert len(bags) == 1 and re.fullmatch(r"rosbag2_\d{4}_\d{2}_\d{2}-\d{2}_\d{2}_\d{2}", bags[0].name), bags
    assert (bags[0] / "metadata.yaml").is_file()
    assert replay.returncode != 0
    lines = replay_output.strip().splitlines()
    assert len(lines) == 1 and "replay_node" in lines[0] and "'bag'" in lines[0], replay_output


def documented_command(path: Path) -> str:
    """The `ros2 run ...` command line in a config file's comment, with its continuation lines."""
    lines = [line.removeprefix("#").strip() for line in path.read_text().splitlines() if line.startswith("#")]
    first = next(index for index, line in enumerate(lines) if line.startswith("ros2 run "))
    command = [lines[first]]
    while command[-1].endswith("\\"):
        command.append(lines[first + len(command)])
    return "\n".join(command)


def controller_parameter(probe, timeout_s: float = 10.0) -> str:
    """/controller_node's `controller` parameter, through its get_parameters service."""
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter_client import AsyncParameterClient

    client = AsyncParameterClient(probe, "controller_node")
    assert client.wait_for_services(timeout_sec=timeout_s), "no parameter services of /controller_node"
    executor = SingleThreadedExecutor(context=probe.context)
    executor.add_node(probe)
    try:
        future = client.get_parameters(["controller"])
        executor.spin_until_future_complete(future, timeout_sec=timeout_s)
    finally:
        executor.remove_node(probe)
    assert future.done(), "get_parameters did not answer"
    return future.result().values[0].string_value


@pytest.mark.timeout(240)
def test_rov_dropin_command_line_runs_verbatim(
    colcon_install: Path, ros_env: dict[str, str], graph_probe
) -> None:
    """config/rov_dropin.yaml's command line, run from the repository root; then + `-p controller:=mrc`."""
    command = documented_command(REPO / "config" / "rov_dropin.yaml")
    assert "scenarios.yaml" not in command  # a robot preset needs no scenario file
    chosen = {}
    for variant, extra in (("documented", ""), ("mrc", " -p controller:=mrc")):
        started = time.monotonic()
        process = start_sourced(colcon_install, command + extra, REPO, ros_env)
        try:
            seen = wait_in_graph(graph_probe, {"controller_node": started}, GRAPH_TIMEOUT_S)
            chosen[variant] = controller_parameter(graph_probe) if seen else None
        finally:
            output = interrupt({variant: process})[variant]
        assert seen, f"{variant}: not in the graph within {GRAPH_TIMEOUT_S:g} s\n{output}"
        assert process.returncode == 0 and "Traceback" not in output, output
    assert chosen == {"documented": "imc", "mrc": "mrc"}
