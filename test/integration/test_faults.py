"""Fault injection with real node processes over loopback DDS: kills, NaN bursts, dropouts, parameter fuzz.

Each test runs its own graph in its own ROS domain (safety range 90-119), loopback only, and reads what
happened from the real bag (rosbags) or from an independent rclpy subscriber in the test process.
"""

from __future__ import annotations

import itertools
import math
import os
import signal
import subprocess
import sys
import threading
import time
import xml.etree.ElementTree as ElementTree
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import rclpy
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterType, ParameterValue
from rcl_interfaces.srv import DescribeParameters, GetParameters, ListParameters, SetParameters
from rclpy.executors import SingleThreadedExecutor
from rosbags.highlevel import AnyReader

from surge_sil.core.safety import SafetySettings
from surge_sil.interface import StampedCodec
from surge_sil.nodes.wire import BENCH_QOS

pytestmark = pytest.mark.integration
ROOT = Path(__file__).resolve().parents[2]
CONFIG = [f"{ROOT}/config/{name}.yaml" for name in ("plant", "scenarios", "controllers")]
DT = 0.005
NODES = ("plant_node", "wave_node", "reference_node", "sensor_node", "controller_node")


def environment(domain_id: int) -> dict[str, str]:
    """Loopback-only DDS in the test's own domain; the nodes themselves never set these."""
    path = os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH", "")]))
    return {
        **os.environ,
        "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
        "ROS_DOMAIN_ID": str(domain_id),
        "PYTHONPATH": path,
        "PYTHONUNBUFFERED": "1",
    }


class Graph:
    """Node processes of one test, each in its own session; everything is stopped at teardown."""

    def __init__(self, workdir: Path, domain_id: int) -> None:
        self.workdir = workdir
        self.env = environment(domain_id)
        self.processes: dict[str, subprocess.Popen] = {}

    def start(
        self,
        name: str,
        *,
        files: tuple[str, ...] = (),
        remap: dict[str, str] | None = None,
        **parameters: object,
    ) -> subprocess.Popen:
        """Start ``surge_sil.nodes.<name>`` with the config files (+ ``files``), remaps and parameters."""
        args = [sys.executable, "-m", f"surge_sil.nodes.{name}", "--ros-args"]
        for path in (*CONFIG, *files):
            args += ["--params-file", path]
        for old, new in (remap or {}).items():
            args += ["-r", f"{old}:={new}"]
        for key, value in parameters.items():
            args += ["-p", f"{key}:={_ros_value(value)}"]
        log = open(self.workdir / f"{name}.log", "w")  # noqa: SIM115 - closed with the process
        process = subprocess.Popen(
            args, env=self.env, stdout=log, stderr=subprocess.STDOUT, start_new_session=True
        )
        log.close()
        self.processes[name] = process
        return process

    def log(self, name: str) -> str:
        """Everything node ``name`` printed so far."""
        return (self.workdir / f"{name}.log").read_text()

    def stop(self, name: str, timeout: float = 10.0) -> int:
        """SIGINT a node (its clean shutdown) and wait; SIGKILL if it does not exit in time."""
        process = self.processes[name]
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGINT)
            try:
                process.wait(timeout)
            except subprocess.TimeoutExpired:
                os.killpg(process.pid, signal.SIGKILL)
                process.wait()
        return process.returncode

    def stop_all(self) -> None:
        """Stop every node that is still running."""
        for name in self.processes:
            self.stop(name)


def _ros_value(value: object) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (list, tuple)):
        return "[" + ",".join(_ros_value(v) for v in value) + "]"
    return str(value)


_DOMAIN_IDS = itertools.count(90)  # the safety helper's range is 90-119; one id per test


@pytest.fixture
def domain_id() -> int:
    """A ROS domain of this test's own."""
    value = next(_DOMAIN_IDS)
    assert value <= 119
    return value


@pytest.fixture
def graph(tmp_path: Path, domain_id: int) -> Iterator[Graph]:
    running = Graph(tmp_path, domain_id)
    yield running
    running.stop_all()


class Listener:
    """An rclpy node in the test process, in the test's domain, spinning in a background thread."""

    def __init__(self, domain_id: int) -> None:
        os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = rclpy.create_node("fault_probe", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.received: dict[str, list[tuple[float, int, float]]] = {}
        self._clients: dict[str, Any] = {}
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._running = True
        self._thread.start()

    def _spin(self) -> None:
        while self._running and self.context.ok():
            self.executor.spin_once(timeout_sec=0.02)

    def record(self, topic: str, msg_type: type) -> None:
        """Keep (monotonic receive time, stamp ns, x) of every message on ``topic``."""
        self.received[topic] = []

        def callback(payload: bytes) -> None:
            stamp, value = StampedCodec.decode(payload)
            with self._lock:
                self.received[topic].append((time.monotonic(), stamp, value))

        self.node.create_subscription(msg_type, topic, callback, BENCH_QOS, raw=True)

    def messages(self, topic: str) -> list[tuple[float, int, float]]:
        """A copy of what arrived on ``topic`` so far."""
        with self._lock:
            return list(self.received[topic])

    def call(
        self, service_type: type, name: str, request: object, timeout: float = 5.0, first_try: float = 1.0
    ) -> object:
        """Call a service from the spinning node; the response (or fail the test).

        One client per service, kept for the test: a new client's first response can be lost (the server
        may answer before its response writer has matched the client's reader: DDS discovery is per
        endpoint), so a request unanswered after ``first_try`` s is sent once more and waited for up to
        ``timeout`` s. A request that must not be handled twice (a lifecycle transition) passes
        ``first_try=timeout``.
        """
        client = self._clients.get(name)
        if client is None:
            client = self._clients[name] = self.node.create_client(service_type, name)
        assert client.wait_for_service(timeout_sec=timeout), f"service {name} not available"
        for wait_s in (min(first_try, timeout), timeout):
            future = client.call_async(request)
            end = time.monotonic() + wait_s
            while not future.done() and time.monotonic() < end:
                time.sleep(0.005)
            if future.done():
                return future.result()
            client.remove_pending_request(future)
        raise AssertionError(f"service {name} did not answer in {first_try:g} s, then in {timeout:g} s")

    def close(self) -> None:
        """Stop spinning and shut the context down."""
        self._running = False
        self._thread.join(timeout=2.0)
        self.executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)


@pytest.fixture
def listener(domain_id: int) -> Iterator[Listener]:
    probe = Listener(domain_id)
    yield probe
    probe.close()


def wait_until(condition: object, timeout: float, step: float = 0.02) -> bool:
    """Poll ``condition()`` until it holds or ``timeout`` s pass."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if condition():
            return True
        time.sleep(step)
    return bool(condition())


def unrepaired_tail(real_time_factor: float) -> int:
    """How many of a SIGKILLed writer's last samples a reader may never get, at this lockstep pace.

    The kill can land between the writer's sends to its readers (one gets u_k, another not), and a
    sample a busy reader dropped in transit waits for a repair that only the writer could send: one
    heartbeat period plus the NACK suppression of the package's Fast DDS profile (50 + 50 ms) of samples.
    """
    times = ElementTree.parse(ROOT / "config" / "fastdds_sil.xml").getroot()
    horizon_s = sum(
        int(element.findtext("{*}sec")) + int(element.findtext("{*}nanosec")) / 1e9
        for element in times.iter()
        if element.tag.split("}")[-1] in ("heartbeatPeriod", "nackSupressionDuration")
    )
    return 1 + math.ceil(horizon_s * real_time_factor / DT)


def bag_series(path: Path) -> dict[str, list[tuple[int, float]]]:
    """(stamp ns, x) per topic, read back with rosbags' own deserializer (independent of our codec)."""
    series: dict[str, list[tuple[int, float]]] = {}
    with AnyReader([path]) as reader:
        for connection, _, raw in reader.messages():
            message = reader.deserialize(raw, connection.msgtype)
            if connection.msgtype == "rosgraph_msgs/msg/Clock":
                continue
            stamp = message.header.stamp.sec * 1_000_000_000 + message.header.stamp.nanosec
            wrench = connection.msgtype.endswith("WrenchStamped")
            value = message.wrench.force.x if wrench else message.twist.linear.x
            series.setdefault(connection.topic, []).append((stamp, value))
    return series


# --- real time: the sensor dies ----------------------------------------------------------------------


@pytest.mark.timeout(60)
def test_sensor_sigkill_in_real_time_zeroes_the_command_and_the_plant_keeps_running(
    graph: Graph, listener: Listener
) -> None:
    from geometry_msgs.msg import TwistStamped, WrenchStamped

    timeout = 0.25  # long enough that a busy 2-core machine does not trip it before the kill
    listener.record("/surge/thrust_cmd", WrenchStamped)
    listener.record("/surge/true_speed", TwistStamped)
    for name in ("wave_node", "reference_node", "sensor_node"):
        graph.start(name, scenario="nominal")
    graph.start("controller_node", controller="mrc", measurement_timeout=timeout)
    plant = graph.start(
        "plant_node",
        scenario="nominal",
        mode="realtime",
        duration=8.0,
        expected_subscribers=2,
        report_file=str(graph.workdir / "plant.json"),
    )
    assert wait_until(lambda: len(listener.messages("/surge/thrust_cmd")) > 400, 40), graph.log("plant_node")
    sensor = graph.processes["sensor_node"]
    os.killpg(sensor.pid, signal.SIGKILL)
    killed = time.monotonic()
    sensor.wait()

    def zeroed() -> bool:
        return any(t > killed and u == 0.0 for t, _, u in listener.messages("/surge/thrust_cmd"))

    assert wait_until(zeroed, 5.0), "no zero command after the sensor died"
    commands = listener.messages("/surge/thrust_cmd")
    before = [u for t, _, u in commands if t <= killed]
    zero_at = next(i for i, (t, _, u) in enumerate(commands) if t > killed and u == 0.0)
    first_zero = commands[zero_at][0]
    reaction = first_zero - killed
    print(
        f"sensor SIGKILL -> first 0 N command after {reaction * 1e3:.1f} ms "
        f"(measurement_timeout {timeout * 1e3:.0f} ms + one period {DT * 1e3:.0f} ms)"
    )
    assert before[-1] != 0.0
    # trip = last valid stamp + timeout, seen at the next reference (one period); 20 ms of delivery jitter.
    # On failure, arrival (s after the kill), stamp and value of the commands before the first 0 N tell a
    # late trip (stamps far past the kill's) from a late delivery (stamps ~timeout after, arrivals late).
    seen = [(round(t - killed, 3), stamp, u) for t, stamp, u in commands[max(0, zero_at - 4) : zero_at + 2]]
    assert reaction <= timeout + DT + 0.02, f"commands up to the first 0 N (s, stamp ns, N): {seen}"
    assert all(u == 0.0 for t, _, u in commands if t > first_zero)
    speeds_at_kill = len([m for m in listener.messages("/surge/true_speed") if m[0] <= first_zero])
    assert wait_until(lambda: len(listener.messages("/surge/true_speed")) > speeds_at_kill + 100, 5.0)
    assert plant.poll() is None or plant.returncode == 0
    assert plant.wait(20) == 0
    assert graph.processes["controller_node"].poll() is None


# --- lockstep: the controller dies -------------------------------------------------------------------


@pytest.mark.timeout(90)
def test_controller_sigkill_in_lockstep_names_the_topic_and_the_bag_is_finalised(
    graph: Graph, listener: Listener, tmp_path: Path
) -> None:
    from geometry_msgs.msg import WrenchStamped

    listener.record("/surge/thrust_cmd", WrenchStamped)
    bag = tmp_path / "bag"
    recorder = graph.start("recorder_node", bag_path=str(bag))
    for name in ("wave_node", "reference_node", "sensor_node"):
        graph.start(name, scenario="nominal", expected_subscribers=2)  # recorder + the node downstream
    # thrust_cmd has three readers: plant, recorder and this test's listener. Counting only two let the
    # controller start before the recorder had matched it (once: a bag with no command at all).
    graph.start("controller_node", scenario="nominal", expected_subscribers=3)
    plant = graph.start(
        "plant_node",
        scenario="nominal",
        step_timeout=1.0,
        real_time_factor=5.0,
        expected_subscribers=2,
        expected_clock_subscribers=3,
    )
    assert wait_until(lambda: len(listener.messages("/surge/thrust_cmd")) > 500, 40), graph.log("plant_node")
    controller = graph.processes["controller_node"]
    os.killpg(controller.pid, signal.SIGKILL)
    controller.wait()
    assert plant.wait(15) != 0
    log = graph.log("plant_node")
    assert "step timeout" in log and "/surge/thrust_cmd" in log
    assert graph.stop("recorder_node") == 0
    series = bag_series(bag)
    commands, speeds = series["/surge/thrust_cmd"], series["/surge/true_speed"]
    # every command the recorder got before the controller died is in the bag, with no gap, and so is
    # every y_k. The plant publishes y_(k+1) for every u_k it gets, so speeds outnumber commands by one,
    # give or take the controller's last few samples that one of its readers never got (CI: bag 2.535 s
    # and this listener 2.530 s; 729 speeds for 727 commands): see unrepaired_tail.
    tail = unrepaired_tail(5.0)
    last_seen = listener.messages("/surge/thrust_cmd")[-1][1]
    assert abs(commands[-1][0] - last_seen) <= tail * 5_000_000
    assert 0 <= len(speeds) - len(commands) <= tail + 1
    assert [s for s, _ in commands] == [k * 5_000_000 for k in range(len(commands))]
    assert recorder.returncode == 0


# --- sensor faults: NaN bursts and dropouts ----------------------------------------------------------


@pytest.mark.timeout(60)
def test_nan_bursts_in_lockstep_never_reach_the_thrust_command(
    graph: Graph, listener: Listener, tmp_path: Path
) -> None:
    from diagnostic_msgs.msg import DiagnosticStatus

    statuses: list[DiagnosticStatus] = []
    listener.node.create_subscription(DiagnosticStatus, "/controller_node/status", statuses.append, 10)
    bag = tmp_path / "bag"
    samples = 1001  # 5 s
    graph.start("recorder_node", bag_path=str(bag), expected_samples=samples, dt=DT)
    graph.start("wave_node", scenario="noise_wave", expected_subscribers=2)
    graph.start("reference_node", scenario="noise_wave", expected_subscribers=2)
    graph.start(
        "sensor_node",
        scenario="noise_wave",
        fault_nan_rate=3.0,
        fault_nan_length=8,
        fault_seed=1,
        expected_subscribers=2,
    )
    graph.start("controller_node", controller="pid_de", status_rate=20.0, expected_subscribers=2)
    plant = graph.start(
        "plant_node",
        scenario="noise_wave",
        duration=5.0,
        expected_subscribers=2,
        expected_clock_subscribers=3,
    )
    assert plant.wait(40) == 0, graph.log("plant_node")
    assert graph.processes["recorder_node"].wait(15) == 0
    series = bag_series(bag)
    commands = [u for _, u in series["/surge/thrust_cmd"]]
    measured = [y for _, y in series["/surge/measured_speed"]]
    assert len(commands) == samples and all(math.isfinite(u) for u in commands)
    nan_samples = sum(1 for y in measured if math.isnan(y))
    assert nan_samples >= 8  # the faults really were injected
    assert wait_until(
        lambda: (
            statuses and int(_status_value(statuses[-1], "dropped_measurement_non_finite")) == nan_samples
        ),
        5.0,
    )


def _status_value(status: object, key: str) -> str:
    return next(kv.value for kv in status.values if kv.key == key)


@pytest.mark.timeout(60)
def test_dropouts_and_nan_bursts_in_real_time_leave_only_finite_commands(
    graph: Graph, tmp_path: Path
) -> None:
    bag = tmp_path / "bag"
    graph.start("recorder_node", bag_path=str(bag))
    graph.start("wave_node", scenario="noise_wave", expected_subscribers=2)
    graph.start("reference_node", scenario="noise_wave", expected_subscribers=2)
    graph.start(
        "sensor_node",
        scenario="noise_wave",
        fault_nan_rate=4.0,
        fault_nan_length=6,
        fault_dropout_rate=4.0,
        fault_dropout_length=6,
        fault_seed=2,
        expected_subscribers=2,
    )
    graph.start("controller_node", controller="mrc", expected_subscribers=2, measurement_timeout=0.25)
    plant = graph.start(
        "plant_node",
        scenario="noise_wave",
        mode="realtime",
        duration=4.0,
        expected_subscribers=2,
        expected_clock_subscribers=3,
    )
    assert plant.wait(40) == 0, graph.log("plant_node")
    assert graph.stop("recorder_node") == 0
    series = bag_series(bag)
    stamps = {s for s, _ in series["/surge/measured_speed"]}
    commands = series["/surge/thrust_cmd"]
    assert len(stamps) < len(series["/surge/true_speed"])  # dropouts happened
    assert all(math.isfinite(u) for _, u in commands)
    # the controller kept answering after every dropout: commands stamped after the last missing sample
    missing = [s for s, _ in series["/surge/true_speed"] if s not in stamps]
    assert max(s for s, _ in commands) > max(missing)
    assert len(commands) > 0.8 * len(series["/surge/true_speed"])


# --- parameter fuzz ----------------------------------------------------------------------------------


def _random_value(rng: np.random.Generator, kind: int | None = None) -> ParameterValue:
    """A parameter value of type ``kind`` (random if None): plausible, extreme and nonsense values alike."""
    kind = int(rng.integers(1, 10)) if not kind else kind
    value = ParameterValue(type=kind)
    floats = [
        math.nan,
        math.inf,
        -math.inf,
        0.0,
        -0.0,
        1e308,
        -1e308,
        5e-324,
        float(rng.normal(0, 100)),
        float(rng.uniform(-2, 2)),
    ]
    words = [
        "",
        "imc",
        "mrc",
        "pid_de",
        "custom",
        "tustin",
        "zoh",
        "realtime",
        "none",
        "back_calculation",
        "conditional_integration",
        "odometry",
        "\x00",
        "ü" * 300,
        "../../etc",
    ]
    if kind == ParameterType.PARAMETER_BOOL:
        value.bool_value = bool(rng.integers(2))
    elif kind == ParameterType.PARAMETER_INTEGER:
        value.integer_value = int(rng.choice([0, 1, -1, 7, 2**62, -(2**62), int(rng.integers(-1000, 1000))]))
    elif kind == ParameterType.PARAMETER_DOUBLE:
        value.double_value = float(rng.choice(floats))
    elif kind == ParameterType.PARAMETER_STRING:
        value.string_value = str(rng.choice(words))
    elif kind == ParameterType.PARAMETER_BYTE_ARRAY:
        value.byte_array_value = [bytes([int(b)]) for b in rng.integers(0, 256, int(rng.integers(0, 5)))]
    elif kind == ParameterType.PARAMETER_BOOL_ARRAY:
        value.bool_array_value = [bool(b) for b in rng.integers(0, 2, int(rng.integers(0, 5)))]
    elif kind == ParameterType.PARAMETER_INTEGER_ARRAY:
        value.integer_array_value = [int(i) for i in rng.integers(-10, 10, int(rng.integers(0, 5)))]
    elif kind == ParameterType.PARAMETER_DOUBLE_ARRAY:
        value.double_array_value = [float(rng.choice(floats)) for _ in range(int(rng.integers(0, 5)))]
    else:
        value.string_array_value = [str(rng.choice(words)) for _ in range(int(rng.integers(0, 4)))]
    return value


def _in_descriptor(value: ParameterValue, descriptor: object) -> bool:
    """Check that ``value`` respects the parameter's declared type and numeric range."""
    if not descriptor.dynamic_typing and value.type != descriptor.type:
        return False
    for bounds in descriptor.floating_point_range:
        if value.type == ParameterType.PARAMETER_DOUBLE and not (
            bounds.from_value <= value.double_value <= bounds.to_value
        ):
            return False
    for bounds in descriptor.integer_range:
        if value.type == ParameterType.PARAMETER_INTEGER and not (
            bounds.from_value <= value.integer_value <= bounds.to_value
        ):
            return False
    return True


def _python_value(value: ParameterValue) -> object:
    return {
        ParameterType.PARAMETER_BOOL: value.bool_value,
        ParameterType.PARAMETER_INTEGER: value.integer_value,
        ParameterType.PARAMETER_DOUBLE: value.double_value,
        ParameterType.PARAMETER_STRING: value.string_value,
    }.get(value.type)


@pytest.mark.timeout(90)
def test_parameter_fuzz_leaves_every_node_up_with_valid_parameters(graph: Graph, listener: Listener) -> None:
    from geometry_msgs.msg import WrenchStamped

    listener.record("/surge/thrust_cmd", WrenchStamped)
    for name in ("wave_node", "reference_node", "sensor_node", "controller_node"):
        graph.start(name, scenario="noise_wave")
    # Long enough to outlast the calls below however slowly they are answered; stopped by SIGINT at the end.
    plant = graph.start(
        "plant_node", scenario="noise_wave", mode="realtime", duration=60.0, expected_subscribers=1
    )
    assert wait_until(lambda: len(listener.messages("/surge/thrust_cmd")) > 100, 40), graph.log("plant_node")
    rng = np.random.default_rng(2026)
    names = {
        node: listener.call(ListParameters, f"/{node}/list_parameters", ListParameters.Request()).result.names
        for node in NODES
    }
    types = {
        node: dict(
            zip(
                names[node],
                (
                    d.type
                    for d in listener.call(
                        DescribeParameters,
                        f"/{node}/describe_parameters",
                        DescribeParameters.Request(names=names[node]),
                    ).descriptors
                ),
                strict=True,
            )
        )
        for node in NODES
    }
    tried = refused = 0
    end = time.monotonic() + 6.0
    while time.monotonic() < end:
        node = str(rng.choice(NODES))
        chosen = rng.choice(names[node], size=int(rng.integers(1, 4)), replace=False)
        # mostly values of the declared type (the nodes' own checks must refuse the bad ones), else any type
        request = SetParameters.Request(
            parameters=[
                ParameterMsg(
                    name=str(n), value=_random_value(rng, types[node][n] if rng.random() < 0.7 else 0)
                )
                for n in chosen
            ]
        )
        try:
            results = listener.call(SetParameters, f"/{node}/set_parameters", request).results
        except AssertionError as unanswered:  # say which nodes still run, and what the one asked printed
            codes = {n: graph.processes[n].poll() for n in NODES}
            seen = f"exit codes (None: running) {codes}\n{graph.log(node)}"
            raise AssertionError(f"{unanswered}; {seen}") from None
        tried += len(results)
        refused += sum(not r.successful for r in results)
    print(f"parameter fuzz: {tried} values set, {refused} refused with a reason")
    assert refused > 0 and refused < tried
    for node in NODES:
        assert graph.processes[node].poll() is None, f"{node} died:\n{graph.log(node)}"
        described = listener.call(
            DescribeParameters, f"/{node}/describe_parameters", DescribeParameters.Request(names=names[node])
        ).descriptors
        values = listener.call(
            GetParameters, f"/{node}/get_parameters", GetParameters.Request(names=names[node])
        ).values
        for name, descriptor, value in zip(names[node], described, values, strict=True):
            assert _in_descriptor(value, descriptor), f"{node}: {name} = {value} violates its descriptor"
        if node == "controller_node":
            current = {n: _python_value(v) for n, v in zip(names[node], values, strict=True)}
            SafetySettings.from_parameters(current)  # still a valid set of safety parameters
            assert current["command_sign"] in (-1.0, 1.0)
    assert all(math.isfinite(u) for _, _, u in listener.messages("/surge/thrust_cmd"))
    assert plant.poll() is None, graph.log("plant_node")
    assert graph.stop("plant_node") == 0, graph.log("plant_node")


# --- live reconfiguration and arming -----------------------------------------------------------------


def _set(listener: Listener, **values: object) -> list[object]:
    """Set controller_node parameters in one request; the per-parameter results."""
    parameters = []
    for name, value in values.items():
        message = ParameterValue()
        if isinstance(value, str):
            message.type, message.string_value = ParameterType.PARAMETER_STRING, value
        else:
            message.type, message.double_value = ParameterType.PARAMETER_DOUBLE, float(value)
        parameters.append(ParameterMsg(name=name, value=message))
    return listener.call(
        SetParameters, "/controller_node/set_parameters", SetParameters.Request(parameters=parameters)
    ).results


@pytest.mark.timeout(60)
def test_live_law_swap_limits_refusals_and_arming(graph: Graph, listener: Listener) -> None:
    from geometry_msgs.msg import WrenchStamped
    from std_srvs.srv import SetBool

    listener.record("/surge/thrust_cmd", WrenchStamped)
    # The wave (8 N at 0.03 Hz: 3.6-8 N while the checks run, t = 2.5-9 s) keeps the law's demand far beyond
    # the limits set below (seen: -6 to -9 N); a settled nominal run demands ~0 N (a pure integrator).
    graph.start("wave_node", scenario="wave")
    for name in ("reference_node", "sensor_node", "controller_node"):
        graph.start(name, scenario="nominal")
    plant = graph.start("plant_node", scenario="nominal", mode="realtime", duration=9.0)
    assert wait_until(lambda: len(listener.messages("/surge/thrust_cmd")) > 500, 40), graph.log("plant_node")

    def commands_after(t: float) -> list[float]:
        return [u for received, _, u in listener.messages("/surge/thrust_cmd") if received > t]

    # swap mrc -> imc without a bump (from zero state imc would jump by ~5 N here; offline: steps < 0.2 N)
    mark = time.monotonic()
    assert _set(listener, controller="imc")[0].successful
    assert wait_until(lambda: len(commands_after(mark)) > 60, 5.0)
    assert np.max(np.abs(np.diff(commands_after(mark - 0.02)[:60]))) < 1.0
    # limits act from the next step
    assert _set(listener, u_min=-0.5, u_max=0.5, antiwindup="back_calculation")[0].successful
    mark = time.monotonic()
    assert wait_until(lambda: len(commands_after(mark + 0.05)) > 50, 5.0)
    after = commands_after(mark + 0.05)
    seen = f"commands {after[:8]}..., plant running: {plant.poll() is None}"
    assert all(-0.5 <= u <= 0.5 for u in after) and any(abs(u) == 0.5 for u in after), seen
    # refused with a reason; the old values stay
    bad = _set(listener, u_max=-5.0)[0]
    assert not bad.successful and "u_min <= 0 <= u_max" in bad.reason
    assert _set(listener, antiwindup="clamping")[0].reason.count("clamping") == 1
    unstable = _set(listener, controller="custom", law="mrc", **{"gains.tau_f": -1.0})
    assert not all(r.successful for r in unstable), [r.reason for r in unstable]
    mark = time.monotonic()
    assert wait_until(lambda: len(commands_after(mark)) > 20, 5.0)
    assert all(-0.5 <= u <= 0.5 for u in commands_after(mark))
    # disarmed: 0 N; re-armed: the law again
    disarm = listener.call(SetBool, "/controller_node/enable", SetBool.Request(data=False))
    assert "disarmed" in disarm.message
    mark = time.monotonic()
    assert wait_until(lambda: len(commands_after(mark + 0.05)) > 40, 5.0)
    assert set(commands_after(mark + 0.05)) == {0.0}
    assert listener.call(SetBool, "/controller_node/enable", SetBool.Request(data=True)).success
    mark = time.monotonic()
    assert wait_until(lambda: any(u != 0.0 for u in commands_after(mark + 0.05)), 5.0)
    assert plant.wait(30) == 0, graph.log("plant_node")
    assert graph.processes["controller_node"].poll() is None


def _children(pid: int) -> dict[int, str]:
    """Direct child processes of ``pid``: {pid: command line}."""
    found = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            parent = int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1])
            if parent == pid:
                found[int(entry.name)] = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode()
        except (FileNotFoundError, ProcessLookupError, IndexError):
            continue
    return found


@pytest.mark.timeout(60)
def test_surge_sil_run_fails_in_one_line_when_the_controller_dies_and_keeps_the_bag(
    tmp_path: Path, domain_id: int
) -> None:
    bag = tmp_path / "bag"
    run = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "surge_sil.cli",
            "run",
            "--scenario",
            "nominal",
            "--controller",
            "mrc",
            "--real-time-factor",
            "2",
            "--step-timeout",
            "1",
            "--bag",
            str(bag),
        ],
        env=environment(domain_id),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    try:
        assert wait_until(lambda: any("controller_node" in c for c in _children(run.pid).values()), 30)
        controller = next(p for p, c in _children(run.pid).items() if "controller_node" in c)
        assert wait_until(lambda: any(bag.glob("*.mcap")), 30)
        (mcap,) = bag.glob("*.mcap")
        # The file may already hold the MCAP header and schemas; it grows again only when the recorder
        # flushes a chunk of samples: then the run is past t = 0, however long the start-up took.
        assert wait_until(lambda: mcap.stat().st_size > 0, 30)
        opened = mcap.stat().st_size
        assert wait_until(lambda: mcap.stat().st_size > opened, 30)
        time.sleep(1.0)  # mid-run: 50 s at 2x real time
        os.kill(controller, signal.SIGKILL)
        out, err = run.communicate(timeout=40)
    finally:
        if run.poll() is None:
            os.killpg(run.pid, signal.SIGKILL)
            run.wait()
    assert run.returncode != 0
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("surge-sil run: error:") and "controller_node" in lines[0]
    assert not _children(run.pid)
    series = bag_series(bag)
    commands, speeds = series["/surge/thrust_cmd"], series["/surge/true_speed"]
    assert 0 < len(commands) < 10_001 and 0 <= len(speeds) - len(commands) <= unrepaired_tail(2.0) + 1


# --- the real-robot preset ---------------------------------------------------------------------------


@pytest.mark.timeout(60)
def test_rov_dropin_preset_starts_disarmed_checks_frames_and_times_out(
    graph: Graph, listener: Listener
) -> None:
    from diagnostic_msgs.msg import DiagnosticStatus
    from geometry_msgs.msg import TwistStamped, WrenchStamped
    from lifecycle_msgs.msg import Transition
    from lifecycle_msgs.srv import ChangeState
    from nav_msgs.msg import Odometry
    from std_srvs.srv import SetBool

    statuses: list[DiagnosticStatus] = []
    listener.node.create_subscription(DiagnosticStatus, "/controller_node/status", statuses.append, 10)
    listener.record("/thrusters/surge", WrenchStamped)
    dvl = listener.node.create_publisher(Odometry, "/dvl/odom", 10)
    setpoint = listener.node.create_publisher(TwistStamped, "/surge/reference", 10)
    controller = graph.start(
        "controller_node",
        files=(f"{ROOT}/config/rov_dropin.yaml",),
        remap={"/surge/measured_speed": "/dvl/odom", "/surge/thrust_cmd": "/thrusters/surge"},
    )
    for transition in (Transition.TRANSITION_CONFIGURE, Transition.TRANSITION_ACTIVATE):  # managed there
        request = ChangeState.Request(transition=Transition(id=transition))
        assert listener.call(
            ChangeState, "/controller_node/change_state", request, timeout=30.0, first_try=30.0
        ).success

    def send(speed: float, frame: str = "base_link", pings: int = 10) -> None:
        for _ in range(pings):  # a 20 Hz DVL
            message = Odometry()
            message.child_frame_id = frame
            message.twist.twist.linear.x = speed
            dvl.publish(message)
            reference = TwistStamped()
            reference.header.frame_id = "base_link"
            reference.twist.linear.x = 1.0
            setpoint.publish(reference)
            time.sleep(0.05)

    def commands_after(t: float) -> list[float]:
        return [u for received, _, u in listener.messages("/thrusters/surge") if received > t]

    assert wait_until(lambda: dvl.get_subscription_count() and setpoint.get_subscription_count(), 30)
    mark = time.monotonic()
    send(0.2)
    assert commands_after(mark) and set(commands_after(mark)) == {0.0}  # starts disarmed
    assert listener.call(SetBool, "/controller_node/enable", SetBool.Request(data=True)).success
    mark = time.monotonic()
    send(0.2, pings=20)
    armed = commands_after(mark + 0.1)
    assert armed and all(0.0 < u <= 51.5 for u in armed)  # T200 forward limit
    send(0.2, frame="odom", pings=4)  # wrong frame: dropped and counted
    mark = time.monotonic()
    time.sleep(0.5 + 0.2)  # silence: measurement_timeout 0.5 s in the preset
    assert commands_after(mark + 0.5 + 0.05) and set(commands_after(mark + 0.5 + 0.05)) == {0.0}
    assert wait_until(lambda: statuses and _status_value(statuses[-1], "watchdog") == "tripped", 2.0)
    last = statuses[-1]
    assert last.level == DiagnosticStatus.ERROR and "measurement_timeout" in last.message
    assert int(_status_value(last, "dropped_measurement_frame_id")) == 4
    assert _status_value(last, "armed") == "true"
    assert controller.poll() is None
