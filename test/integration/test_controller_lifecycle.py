"""controller_node as a managed node: a real rclpy client drives it through the lifecycle_msgs services.

The node is a real process with ``autostart: false``; this test feeds /surge/reference and
/surge/measured_speed (matching stamps, sync 'stamp') and counts /surge/thrust_cmd in each state:
nothing while unconfigured or inactive, one command per sample while active, exactly one 0 N on
deactivate (and on shutdown from active), and the process ends with 0 after shutdown. A configure refused
for a bad start-up parameter leaves it unconfigured with the reason logged; fixed, it configures.
"""

from __future__ import annotations

import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
import rclpy
from geometry_msgs.msg import TwistStamped, WrenchStamped
from lifecycle_msgs.msg import State, Transition
from lifecycle_msgs.srv import ChangeState, GetState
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

    def __init__(self, dt_ns: int) -> None:
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node("lifecycle_test_client", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.commands: list[tuple[int, float]] = []
        self.node.create_subscription(WrenchStamped, TOPIC_THRUST_CMD, self._on_command, BENCH_QOS)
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
