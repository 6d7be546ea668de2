"""controller_node as a managed node: a real rclpy client drives it through the lifecycle_msgs services.

The node is a real process with ``autostart: false``; this test feeds /surge/reference and
/surge/measured_speed (matching stamps, sync 'stamp') and counts /surge/thrust_cmd in each state:
nothing while unconfigured or inactive, one command per sample while active, exactly one 0 N on
deactivate (and on shutdown from active), and the process ends with 0 after shutdown. A configure refused
for a bad start-up parameter leaves it unconfigured with the reason logged; fixed, it configures.

The drop-in (config/rov_dropin.yaml's command line, sync 'latest') is driven as on a robot: a fake DVL
(nav_msgs/Odometry, 10 Hz) and setpoint (5 Hz), a reliable reader of the thruster command: SIGINT or
SIGTERM while armed ends it with 0 and one last 0 N; its watchdog trips (and says so) with use_sim_time.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
import rclpy
from geometry_msgs.msg import TwistStamped, WrenchStamped
from lifecycle_msgs.msg import State, Transition
from lifecycle_msgs.srv import ChangeState, GetState
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from rclpy.executors import SingleThreadedExecutor
from std_srvs.srv import SetBool

from surge_sil.core.config import load_config
from surge_sil.interface import FRAME_ID, TOPIC_MEASURED_SPEED, TOPIC_REFERENCE, TOPIC_THRUST_CMD
from surge_sil.nodes.wire import BENCH_QOS

pytestmark = pytest.mark.integration
ROOT = Path(__file__).resolve().parents[2]
CONFIG = [ROOT / "config" / f"{name}.yaml" for name in ("plant", "scenarios", "controllers")]
NODE = "/controller_node"


class Client:
    """A test-side rclpy node: lifecycle and parameter clients, input publishers, a command subscriber."""

    def __init__(self, dt_ns: int, command_topic: str = TOPIC_THRUST_CMD) -> None:
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node("lifecycle_test_client", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.commands: list[tuple[int, float]] = []
        self.arrivals: list[float] = []  # monotonic time each command arrived
        self.node.create_subscription(WrenchStamped, command_topic, self._on_command, BENCH_QOS)
        self.reference = self.node.create_publisher(TwistStamped, TOPIC_REFERENCE, BENCH_QOS)
        self.measurement = self.node.create_publisher(TwistStamped, TOPIC_MEASURED_SPEED, BENCH_QOS)
        self.change = self.node.create_client(ChangeState, f"{NODE}/change_state")
        self.get = self.node.create_client(GetState, f"{NODE}/get_state")
        self.set_parameters = self.node.create_client(SetParameters, f"{NODE}/set_parameters")
        self.enable = self.node.create_client(SetBool, f"{NODE}/enable")
        self.dt_ns = dt_ns
        self.k = 0

    def _on_command(self, message: WrenchStamped) -> None:
        stamp = message.header.stamp
        self.commands.append((stamp.sec * 1_000_000_000 + stamp.nanosec, message.wrench.force.x))
        self.arrivals.append(time.monotonic())

    def call(self, client, request, timeout_s: float = 10.0):
        assert client.wait_for_service(timeout_sec=20.0), client.srv_name
        future = client.call_async(request)
        self.executor.spin_until_future_complete(future, timeout_sec=timeout_s)
        assert future.done(), f"{client.srv_name}: no answer in {timeout_s} s"
        return future.result()

    def state(self) -> int:
        return self.call(self.get, GetState.Request()).current_state.id

    def transition(self, transition_id: int) -> bool:
        return self.call(self.change, ChangeState.Request(transition=Transition(id=transition_id))).success

    def set_string(self, name: str, value: str) -> bool:
        parameter = ParameterMsg(
            name=name, value=ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=value)
        )
        answer = self.call(self.set_parameters, SetParameters.Request(parameters=[parameter]))
        return answer.results[0].successful

    def _sample(self, value: float) -> TwistStamped:
        message = TwistStamped()
        stamp = self.k * self.dt_ns
        message.header.stamp.sec, message.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
        message.header.frame_id = FRAME_ID
        message.twist.linear.x = value
        return message

    def feed(self, seconds: float) -> list[tuple[int, float]]:
        """Publish matching r_k = 1, y_k = 0 every 10 ms for ``seconds``; the commands since the clear."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.reference.publish(self._sample(1.0))
            self.measurement.publish(self._sample(0.0))
            self.k += 1
            self._spin(0.01)
        return list(self.commands)

    def _spin(self, seconds: float) -> None:
        """Handle every callback that is ready, then wait up to ``seconds`` for more."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=max(0.0, end - time.monotonic()))

    def listen(self, seconds: float) -> list[tuple[int, float]]:
        self._spin(seconds)
        return list(self.commands)

    def settle(self) -> None:
        """Let what is in flight arrive, then forget it: the next state's commands start from nothing."""
        self._spin(0.5)
        self.commands.clear()

    def close(self) -> None:
        self.executor.shutdown(timeout_sec=0.0)
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


@pytest.fixture
def managed(ros_env: dict[str, str], tmp_path: Path) -> Iterator[tuple[subprocess.Popen, Client, Path]]:
    """controller_node (autostart false, a bad start-up controller name) and the test's client."""
    log = tmp_path / "controller_node.log"
    files = [arg for path in CONFIG for arg in ("--params-file", str(path))]
    with log.open("w") as out:
        process = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "surge_sil.nodes.controller_node",
                "--ros-args",
                *files,
                "-p",
                "autostart:=false",
                "-p",
                "controller:=bogus",
                "-p",
                "measurement_timeout:=0.0",
            ],
            env=ros_env,
            stdout=out,
            stderr=subprocess.STDOUT,
        )
    client = Client(load_config(CONFIG).plant.dt_ns)
    try:
        yield process, client, log
    finally:
        client.close()
        if process.poll() is None:
            process.kill()
        process.wait(timeout=10)


def test_lifecycle_transitions_gate_the_command_topic(managed) -> None:
    process, client, log = managed
    assert client.state() == State.PRIMARY_STATE_UNCONFIGURED
    assert client.feed(0.3) == [], "unconfigured: no command"
    assert not client.transition(Transition.TRANSITION_ACTIVATE), "not a transition of unconfigured"
    assert client.state() == State.PRIMARY_STATE_UNCONFIGURED

    # a refused configure: one logged reason, still unconfigured; fixed with ros2 param set, it configures
    assert not client.transition(Transition.TRANSITION_CONFIGURE)
    assert client.state() == State.PRIMARY_STATE_UNCONFIGURED
    assert "configure refused: unknown controller 'bogus'" in log.read_text()
    assert not client.call(client.enable, SetBool.Request(data=True)).success  # not active
    assert client.set_string("controller", "mrc")

    assert client.transition(Transition.TRANSITION_CONFIGURE)
    assert client.state() == State.PRIMARY_STATE_INACTIVE
    assert client.feed(0.5) == [], "inactive: no command"
    answer = client.call(client.enable, SetBool.Request(data=True))
    assert not answer.success and "not active (state inactive)" in answer.message

    assert client.transition(Transition.TRANSITION_ACTIVATE)
    assert client.state() == State.PRIMARY_STATE_ACTIVE
    client.settle()
    active = client.feed(1.0)
    assert len(active) > 10, "active: one command per sample"
    assert all(stamp % client.dt_ns == 0 for stamp, _ in active), "stamped on the sample grid"
    assert any(u > 0 for _, u in active), "r = 1, y = 0: the law pushes forward"

    client.settle()
    assert client.transition(Transition.TRANSITION_DEACTIVATE)
    after = client.feed(0.5)
    assert client.state() == State.PRIMARY_STATE_INACTIVE
    assert [u for _, u in after] == [0.0], "deactivate: exactly one 0 N, then silence"

    client.settle()
    assert client.transition(Transition.TRANSITION_CLEANUP)
    assert client.state() == State.PRIMARY_STATE_UNCONFIGURED
    assert client.feed(0.3) == [], "cleaned up: no command"

    assert client.transition(Transition.TRANSITION_CONFIGURE)
    assert client.transition(Transition.TRANSITION_ACTIVATE)
    assert len(client.feed(1.0)) > 10, "configured and active again: commands"
    client.settle()
    assert client.transition(Transition.TRANSITION_ACTIVE_SHUTDOWN)
    assert [u for _, u in client.listen(0.3)] == [0.0], "shutdown from active: one 0 N"
    assert process.wait(timeout=5) == 0, log.read_text()
    assert "Traceback" not in log.read_text()


# --- the drop-in on a (fake) robot ----------------------------------------------------------------------

DROPIN_FILES = [ROOT / "config" / f"{name}.yaml" for name in ("plant", "controllers", "rov_dropin")]
DVL, SETPOINT, THRUST = "/dvl/odom", "/surge/speed_setpoint", "/thrusters/surge_force"
DROPIN_REMAPS = {TOPIC_MEASURED_SPEED: DVL, TOPIC_REFERENCE: SETPOINT, TOPIC_THRUST_CMD: THRUST}
MEASUREMENT_TIMEOUT_S = 0.5  # config/rov_dropin.yaml's


class Robot(Client):
    """The drop-in's surroundings: a DVL at 10 Hz, a setpoint at 5 Hz, a reliable thruster driver."""

    def __init__(self) -> None:
        super().__init__(load_config(CONFIG).plant.dt_ns, command_topic=THRUST)
        self.dvl = self.node.create_publisher(Odometry, DVL, 10)
        self.setpoint = self.node.create_publisher(TwistStamped, SETPOINT, 10)
        self.pings = 0
        self.last_ping = 0.0

    def bring_up(self) -> None:
        """configure, activate, arm: as `ros2 lifecycle set` and `ros2 service call .../enable` do."""
        assert self.transition(Transition.TRANSITION_CONFIGURE)
        assert self.transition(Transition.TRANSITION_ACTIVATE)
        assert self.call(self.enable, SetBool.Request(data=True)).success

    def drive(self, seconds: float, *, dvl: bool = True) -> None:
        """Every 100 ms a DVL ping (at rest; none without ``dvl``), every 200 ms a 1 m/s setpoint."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            now = self.node.get_clock().now().to_msg()
            if dvl:
                ping = Odometry()
                ping.header.stamp, ping.header.frame_id, ping.child_frame_id = now, "odom", "base_link"
                self.dvl.publish(ping)
                self.last_ping = time.monotonic()
            if self.pings % 2 == 0:
                setpoint = TwistStamped()
                setpoint.header.stamp, setpoint.header.frame_id = now, "base_link"
                setpoint.twist.linear.x = 1.0
                self.setpoint.publish(setpoint)
            self.pings += 1
            self._spin(0.1)

    def since(self, t: float) -> list[float]:
        """The commands [N] that arrived after monotonic time ``t``."""
        return [u for arrived, (_, u) in zip(self.arrivals, self.commands, strict=True) if arrived > t]


@pytest.fixture
def robot(ros_env: dict[str, str]) -> Iterator[Robot]:
    """The drop-in's surroundings, in this test's domain."""
    robot = Robot()
    try:
        yield robot
    finally:
        robot.close()


@pytest.fixture
def dropin(ros_env: dict[str, str], tmp_path: Path) -> Iterator[Callable[..., tuple[subprocess.Popen, Path]]]:
    """Start the drop-in with config/rov_dropin.yaml's command line (plus ``extra`` ROS arguments)."""
    started: list[subprocess.Popen] = []
    log = tmp_path / "controller_node.log"
    files = [arg for path in DROPIN_FILES for arg in ("--params-file", str(path))]
    remaps = [arg for pair in DROPIN_REMAPS.items() for arg in ("-r", ":=".join(pair))]

    def start(*extra: str) -> tuple[subprocess.Popen, Path]:
        command = [sys.executable, "-m", "surge_sil.nodes.controller_node", "--ros-args", *files, *remaps]
        with log.open("w") as out:
            process = subprocess.Popen(
                [*command, *extra], env=ros_env, stdout=out, stderr=subprocess.STDOUT, start_new_session=True
            )
        started.append(process)
        return process, log

    try:
        yield start
    finally:
        for process in started:
            if process.poll() is None:
                os.killpg(process.pid, signal.SIGKILL)
            process.wait(timeout=10)


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_a_signal_stops_the_armed_dropin_with_one_zero_newton_and_exit_0(
    dropin, robot: Robot, signum: int
) -> None:
    """Ctrl-C or SIGTERM: as deactivate, one 0 N (acknowledged by the reader) is the last command."""
    process, log = dropin()
    robot.bring_up()
    robot.drive(1.0)
    assert robot.since(robot.last_ping - 0.5) and all(u > 0 for u in robot.since(robot.last_ping - 0.5))
    sent = time.monotonic()
    os.killpg(process.pid, signum)
    while process.poll() is None and time.monotonic() < sent + 5.0:
        robot.listen(0.05)
    robot.listen(0.2)
    assert process.poll() == 0, log.read_text()
    assert time.monotonic() - sent < 2.5
    after = robot.since(sent)
    assert after and after[-1] == 0.0 and all(u > 0 for u in after[:-1]), after
    text = log.read_text()
    assert "stopping: 0 N published once" in text and "Traceback" not in text, text


def test_the_dropin_watchdog_trips_with_use_sim_time_and_logs_trip_and_recovery(dropin, robot: Robot) -> None:
    """The loop steps on the steady clock at 200 Hz; so does the watchdog, however ROS time stands."""
    process, log = dropin("-p", "use_sim_time:=true")  # no /clock: ROS time stays 0
    robot.bring_up()
    robot.drive(1.0)
    assert robot.since(robot.last_ping - 0.5) and all(u > 0 for u in robot.since(robot.last_ping - 0.5))
    lost = robot.last_ping
    robot.drive(1.0, dvl=False)  # the DVL stops; setpoints go on
    tripped = robot.since(lost + MEASUREMENT_TIMEOUT_S + 0.2)  # 0.2 s for the last commands to arrive
    assert tripped and set(tripped) == {0.0}, tripped
    back = time.monotonic()
    robot.drive(0.5)
    assert robot.since(back + 0.2) and all(u > 0 for u in robot.since(back + 0.2))
    os.killpg(process.pid, signal.SIGINT)
    assert process.wait(timeout=5) == 0
    text = log.read_text()
    trip = f"watchdog tripped: no valid measurement on {DVL} for 0.5 s (measurement_timeout); commanding 0 N"
    recovery = f"watchdog recovered: a valid measurement on {DVL}; the law restarts from zero state"
    assert text.count(trip) == 1 and text.count(recovery) == 1, text
