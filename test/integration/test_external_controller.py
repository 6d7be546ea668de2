"""A controller this package did not write: examples/external_pi_controller.py drives the bench.

The file is run as a user runs it (README shows it verbatim): its own process, plain rclpy, next to
`surge-sil run --no-node controller_node --controller-label LABEL`, in lockstep and in real time; each bag
is then scored and its metadata read. The contract it follows: subscribe /surge/measured_speed and
/surge/reference (TwistStamped), publish /surge/thrust_cmd (WrenchStamped, reliable) stamped with the
stamp of the measurement it answers. A variant stamping its commands with the wall clock
(``get_clock().now()``, what most ROS controllers do) drives the plant in real time and is refused in
lockstep, at its first command, with the contract named.
"""

from __future__ import annotations

import importlib.util
import json
import math
import signal
import subprocess
import sys
import time
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_typestore

from surge_sil.bags.reader import open_bag
from surge_sil.errors import ExitCode
from surge_sil.interface import RunMetadata

pytestmark = pytest.mark.integration

REPO = Path(__file__).resolve().parents[2]
EXAMPLE = REPO / "examples" / "external_pi_controller.py"
SCENARIO = "nominal"
DURATION_S = 10.0  # 2,001 samples at 200 Hz: covers the scenario's 8 s window, short enough for CI
SAMPLES = 2_001
DT_NS = 5_000_000
MEASURED, REFERENCE, COMMAND = "/surge/measured_speed", "/surge/reference", "/surge/thrust_cmd"
SIGINT_EXIT_S = 2.0
LABEL = "my_pi"
ECHOED_STAMP = "header=msg.header"
WALL_CLOCK_STAMP = "header=type(msg.header)(stamp=self.get_clock().now().to_msg())"
CONTRACT = "in lockstep each command must carry the header.stamp of the /surge/measured_speed it answers"


def load_example() -> ModuleType:
    """The example as a module (its gains and limits), imported from the file the test runs."""
    spec = importlib.util.spec_from_file_location("external_pi_controller", EXAMPLE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def stamped_values(bag: Path) -> dict[str, list[tuple[int, float]]]:
    """(header stamp [ns], value) of every reference, measurement and command in the bag, in log order."""
    store = get_typestore(Stores.ROS2_JAZZY)
    out: dict[str, list[tuple[int, float]]] = {MEASURED: [], REFERENCE: [], COMMAND: []}
    with Reader(bag) as reader:
        wanted = [c for c in reader.connections if c.topic in out]
        for connection, _, payload in reader.messages(connections=wanted):
            message = store.deserialize_cdr(payload, connection.msgtype)
            stamp = message.header.stamp.sec * 10**9 + message.header.stamp.nanosec
            value = message.wrench.force.x if connection.topic == COMMAND else message.twist.linear.x
            out[connection.topic].append((stamp, value))
    return out


def run_with(controller_file: Path, mode: str, directory: Path, env: dict, surge_sil, *extra: str) -> dict:
    """A short nominal run with ``controller_file`` in place of controller_node, then Ctrl-C of it."""
    bag = directory / "bag"
    controller = subprocess.Popen(
        [sys.executable, str(controller_file)],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
    )
    try:
        started = time.monotonic()
        result = surge_sil(
            "run", "--no-node", "controller_node", "--controller-label", LABEL, "--scenario", SCENARIO,
            "--mode", mode, "--duration", str(DURATION_S), "--bag", str(bag), "--format", "json", *extra,
            env=env, timeout=240,
        )  # fmt: skip
        run_s = time.monotonic() - started
        alive_after_run = controller.poll() is None
        sent = time.monotonic()
        controller.send_signal(signal.SIGINT)
        try:
            output = controller.communicate(timeout=30)[0]
        except subprocess.TimeoutExpired:
            controller.kill()
            output = controller.communicate()[0] + "\n[killed: no exit 30 s after SIGINT]"
        exit_s = time.monotonic() - sent
    finally:
        if controller.poll() is None:
            controller.kill()
            controller.wait()
    return {
        "mode": mode,
        "bag": bag,
        "result": result,
        "run_s": run_s,
        "alive_after_run": alive_after_run,
        "controller_rc": controller.returncode,
        "controller_output": output,
        "controller_exit_s": exit_s,
    }


@pytest.fixture(scope="module", params=["lockstep", "realtime"])
def external_run(
    request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory, module_ros_env, surge_sil
) -> dict:
    """The example itself, once per mode."""
    directory = tmp_path_factory.mktemp(f"external_{request.param}")
    return run_with(EXAMPLE, request.param, directory, module_ros_env, surge_sil)


@pytest.fixture(scope="module")
def wall_clock_example(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The example with one change: its commands are stamped ``get_clock().now()`` (the wall clock)."""
    text = EXAMPLE.read_text()
    assert text.count(ECHOED_STAMP) == 1
    variant = tmp_path_factory.mktemp("wall_clock") / "wall_clock_pi.py"
    variant.write_text(text.replace(ECHOED_STAMP, WALL_CLOCK_STAMP))
    return variant


@pytest.fixture(scope="module")
def wall_clock_realtime(
    wall_clock_example: Path, tmp_path_factory: pytest.TempPathFactory, module_ros_env, surge_sil
) -> dict:
    """The wall-clock variant in real time."""
    directory = tmp_path_factory.mktemp("wall_clock_realtime")
    return run_with(wall_clock_example, "realtime", directory, module_ros_env, surge_sil)


@pytest.fixture(scope="module")
def wall_clock_lockstep(
    wall_clock_example: Path, tmp_path_factory: pytest.TempPathFactory, module_ros_env, surge_sil
) -> dict:
    """The wall-clock variant in lockstep, with a step timeout far longer than the refusal may take."""
    directory = tmp_path_factory.mktemp("wall_clock_lockstep")
    return run_with(
        wall_clock_example, "lockstep", directory, module_ros_env, surge_sil, "--step-timeout", "60"
    )


@pytest.mark.timeout(300)
def test_run_completes_and_the_controller_ends_on_sigint(external_run: dict) -> None:
    assert external_run["result"].returncode == 0, external_run["result"].stderr
    assert external_run["alive_after_run"], external_run["controller_output"]
    assert external_run["controller_rc"] == 0, external_run["controller_output"]
    assert external_run["controller_exit_s"] < SIGINT_EXIT_S
    assert "Traceback" not in external_run["controller_output"]


@pytest.mark.timeout(300)
def test_every_command_carries_the_stamp_of_a_measurement(external_run: dict) -> None:
    recorded = stamped_values(external_run["bag"])
    measured = [stamp for stamp, _ in recorded[MEASURED]]
    commands = recorded[COMMAND]
    assert all(math.isfinite(u) for _, u in commands)
    if external_run["mode"] == "lockstep":  # one command per sample, stamped t_k = k dt, in order
        assert [stamp for stamp, _ in commands] == [k * DT_NS for k in range(SAMPLES)]
        assert measured == [k * DT_NS for k in range(SAMPLES)]
    else:  # the plant holds the latest command; how many the bag got depends on the host's load
        stamps = [stamp for stamp, _ in commands]
        assert stamps, "no command recorded"
        assert all(stamp % DT_NS == 0 and 0 <= stamp < SAMPLES * DT_NS for stamp in stamps)  # t_k stamps
        assert stamps == sorted(set(stamps))  # one command per measurement, in order


@pytest.mark.timeout(300)
@pytest.mark.parametrize("external_run", ["lockstep"], indirect=True)  # real time: the plant holds commands
def test_lockstep_commands_are_the_pi_law_of_the_recorded_measurements(external_run: dict) -> None:
    """Replaying the example's own law on the bag's r and y_m gives its recorded u (k >= 1).

    u_0 may have been computed before the first reference arrived (the example holds the latest one);
    at t = 0 the step saturates the PI either way, so the integrator state after k = 0 is the same.
    """
    pi = load_example()
    recorded = stamped_values(external_run["bag"])
    reference = dict(recorded[REFERENCE])
    integral, replayed = 0.0, []
    for stamp, y in recorded[MEASURED]:
        error = reference[stamp] - y
        u = min(max(pi.KP * error + pi.KI * integral, pi.U_MIN), pi.U_MAX)
        integral += error * pi.DT if pi.U_MIN < u < pi.U_MAX else 0.0
        replayed.append(u)
    recorded_u = np.array([u for _, u in recorded[COMMAND]])
    np.testing.assert_allclose(recorded_u[1:], np.array(replayed)[1:], rtol=0, atol=1e-9)


@pytest.mark.timeout(300)
def test_the_bag_scores_like_a_tuned_pi(external_run: dict) -> None:
    """The metrics `surge-sil run` printed for the bag: it tracks the 2 m/s step, no windup, no NaN."""
    printed = json.loads(external_run["result"].stdout)[SCENARIO]
    assert list(printed) == [LABEL]  # the row is the user's label, not a preset's name
    metrics = printed[LABEL]
    assert all(math.isfinite(value) for value in metrics.values()), metrics
    assert metrics["rise_s"] < 2.5
    assert metrics["overshoot_pct"] < 10.0
    # A step from rest to 2 m/s: 0.645 measured in both modes; a plant that ignores the commands scores 2.0.
    # Real time gets a margin for a loaded host (late commands are held, not lost).
    assert metrics["rms"] < (0.7 if external_run["mode"] == "lockstep" else 0.8)


@pytest.mark.timeout(300)
def test_the_bag_records_the_label_and_no_preset(external_run: dict) -> None:
    """The metadata names the controller by the user's label; its parameters say external, no preset."""
    recorded = RunMetadata.from_custom_data(open_bag(external_run["bag"]).custom_data)
    assert recorded.controller == LABEL
    assert recorded.parameters() == {"law": "external"}
    assert recorded.mode == external_run["mode"]
    assert recorded.window_s == pytest.approx(8.0)  # the nominal scenario's window: scored like a preset


@pytest.mark.timeout(300)
def test_a_wall_clock_stamping_controller_drives_the_plant_in_real_time(wall_clock_realtime: dict) -> None:
    """Real time applies the latest command whatever its stamp, as hardware does: the PI tracks."""
    assert wall_clock_realtime["result"].returncode == 0, wall_clock_realtime["result"].stderr
    stamps = [stamp for stamp, _ in stamped_values(wall_clock_realtime["bag"])[COMMAND]]
    assert stamps and min(stamps) > 10**18  # the variant ran: stamps are wall-clock times, not t_k
    metrics = json.loads(wall_clock_realtime["result"].stdout)[SCENARIO][LABEL]
    assert metrics["rms"] < 0.8, metrics  # ignored commands score 2.0 (the true speed stays 0)
    assert metrics["rise_s"] < 2.5


@pytest.mark.timeout(300)
def test_a_wall_clock_stamping_controller_is_refused_in_lockstep_naming_the_contract(
    wall_clock_lockstep: dict,
) -> None:
    """Its first command fails the run at once (not after a step timeout) with the rule it broke."""
    result = wall_clock_lockstep["result"]
    assert result.returncode == ExitCode.GRAPH_FAILED, result.stderr
    assert CONTRACT in result.stderr
    assert "while waiting for sample 0 (t = 0.000 s)" in result.stderr
    assert "Traceback" not in result.stderr
    assert wall_clock_lockstep["run_s"] < 60.0  # the 60 s step timeout never ran out
    assert wall_clock_lockstep["controller_rc"] == 0, wall_clock_lockstep["controller_output"]
