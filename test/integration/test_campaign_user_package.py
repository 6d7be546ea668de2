"""A user's own ROS 2 package tests its own controller node with ``surge_sil.testing``, as its CI would.

A throwaway ament_python package with a PI controller node (plain rclpy, no surge_sil import) and a
``test/`` that uses the ``surge_sil_campaign`` fixture is built with colcon; its tests then run with
pytest in the sourced workspace, the node started by the campaign in place of ``controller_node``.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
from conftest import DOMAINS_VARIABLE
from test_colcon_layout import colcon_command, sourced_environment

from surge_sil.campaign.domains import DOMAINS_VARIABLE as CAMPAIGN_DOMAINS_VARIABLE

pytestmark = pytest.mark.integration

PACKAGE = "surge_pi_pkg"

PACKAGE_XML = f"""<?xml version="1.0"?>
<package format="3">
  <name>{PACKAGE}</name>
  <version>0.0.1</version>
  <description>A user's PI surge-speed controller, tested on the surge_sil bench.</description>
  <maintainer email="user@example.com">user</maintainer>
  <license>MIT</license>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <test_depend>surge_sil</test_depend>
  <test_depend>python3-pytest</test_depend>
  <export><build_type>ament_python</build_type></export>
</package>
"""

SETUP_PY = f"""from setuptools import setup

setup(
    name="{PACKAGE}",
    version="0.0.1",
    packages=["{PACKAGE}"],
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/{PACKAGE}"]),
        ("share/{PACKAGE}", ["package.xml"]),
    ],
    entry_points={{"console_scripts": ["pi_controller = {PACKAGE}.pi_controller:main"]}},
)
"""

SETUP_CFG = f"""[develop]
script_dir=$base/lib/{PACKAGE}
[install]
install_scripts=$base/lib/{PACKAGE}
"""

# The user's node: u_k = kp e_k + ki Σ e_j dt for each sample, stamped like the sample it answers.
NODE = '''"""PI surge-speed controller following the bench's lockstep contract."""

import rclpy
from geometry_msgs.msg import TwistStamped, WrenchStamped
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

QOS = QoSProfile(
    history=HistoryPolicy.KEEP_ALL, depth=1,
    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE,
)
DT = 0.005


class PiController(Node):
    def __init__(self):
        super().__init__("controller_node")
        self.expected = self.declare_parameter("expected_subscribers", 1).value
        self.kp = self.declare_parameter("kp", 120.0).value
        self.ki = self.declare_parameter("ki", 60.0).value
        self.integral = 0.0
        self.references, self.measurements = {}, {}
        self.command = self.create_publisher(WrenchStamped, "/surge/thrust_cmd", QOS)

    def open_inputs(self):
        self.create_subscription(TwistStamped, "/surge/reference", self.on_reference, QOS)
        self.create_subscription(TwistStamped, "/surge/measured_speed", self.on_measurement, QOS)

    def on_reference(self, msg):
        self.references[self.key(msg)] = msg.twist.linear.x
        self.answer(self.key(msg))

    def on_measurement(self, msg):
        self.measurements[self.key(msg)] = (msg.twist.linear.x, msg.header)
        self.answer(self.key(msg))

    @staticmethod
    def key(msg):
        return (msg.header.stamp.sec, msg.header.stamp.nanosec)

    def answer(self, key):
        if key not in self.references or key not in self.measurements:
            return
        speed, header = self.measurements.pop(key)
        error = self.references.pop(key) - speed
        self.integral += error * DT
        out = WrenchStamped()
        out.header = header
        out.wrench.force.x = self.kp * error + self.ki * self.integral
        self.command.publish(out)


def main():
    rclpy.init()
    node = PiController()
    try:
        # Wait on the wall clock (with use_sim_time a timer would not run before /clock starts).
        while node.command.get_subscription_count() < node.expected:
            rclpy.spin_once(node, timeout_sec=0.01)
        node.open_inputs()
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
'''

USER_TEST = f'''from surge_sil.testing import external_controller, ros_executable


def test_my_pi_controller_tracks_the_step_on_the_bench(surge_sil_campaign):
    mine = external_controller("my_pi", ros_executable("{PACKAGE}", "pi_controller"), preset="pid_woa")
    outcome = surge_sil_campaign(
        controllers=[mine], seeds=[0], duration=4.0, require=["rise_s<1.5", "overshoot_pct<=25"]
    )
    assert outcome.passed, "\\n".join(f.line() for f in outcome.failures)
    metrics = outcome.metrics("nominal", "my_pi", 0)
    assert 0.5 < metrics["rise_s"] < 1.0 and 10 < metrics["overshoot_pct"] < 25
    assert outcome.junit.is_file() and (outcome.plan.out / "nominal" / "my_pi" / "seed0").is_dir()
    print("CAMPAIGN_OUT", outcome.plan.out)
'''


def write_package(source: Path) -> Path:
    package = source / PACKAGE
    (package / PACKAGE).mkdir(parents=True)
    (package / "resource").mkdir()
    (package / "test").mkdir()
    (package / "package.xml").write_text(PACKAGE_XML)
    (package / "setup.py").write_text(SETUP_PY)
    (package / "setup.cfg").write_text(SETUP_CFG)
    (package / "resource" / PACKAGE).write_text("")
    (package / PACKAGE / "__init__.py").write_text("")
    (package / PACKAGE / "pi_controller.py").write_text(NODE)
    (package / "test" / "conftest.py").write_text('pytest_plugins = ["surge_sil.testing"]\n')
    (package / "test" / "test_pi_campaign.py").write_text(USER_TEST)
    return package


@pytest.mark.timeout(400)
def test_a_users_package_runs_a_campaign_on_its_own_controller_node(tmp_path: Path) -> None:
    package = write_package(tmp_path / "src")
    build = subprocess.run(
        [
            *colcon_command(),
            "--log-base",
            str(tmp_path / "log"),
            "build",
            "--base-paths",
            str(tmp_path / "src"),
            "--build-base",
            str(tmp_path / "build"),
            "--install-base",
            str(tmp_path / "install"),
            "--event-handlers",
            "console_direct-",
        ],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=180,
        check=False,
    )
    assert build.returncode == 0, f"colcon build failed:\n{build.stdout}\n{build.stderr}"
    assert (tmp_path / "install" / PACKAGE / "lib" / PACKAGE / "pi_controller").is_file()
    env = sourced_environment(tmp_path / "install")
    env[CAMPAIGN_DOMAINS_VARIABLE] = os.environ.get(DOMAINS_VARIABLE) or "10-39"  # claim from this session's
    junit = tmp_path / "pytest.xml"
    tests = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-s", "-p", "no:cacheprovider", "test", f"--junitxml={junit}"],
        cwd=package,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert tests.returncode == 0, tests.stdout + tests.stderr
    suite = ET.parse(junit).getroot().find("testsuite")
    assert suite.get("tests") == "1" and suite.get("failures") == "0" and suite.get("errors") == "0"
    out = Path(next(line for line in tests.stdout.splitlines() if "CAMPAIGN_OUT" in line).split()[-1])
    run = json.loads((out / "campaign.json").read_text())["runs"][0]
    assert run["name"] == "nominal/my_pi/seed0" and run["status"] == "ok"
    assert run["determinism"] == {"checked": False}  # not our controller: no sampled model to hold it to
    log = out / "_runs" / "nominal" / "my_pi" / "seed0" / "attempt1" / "nodes" / "controller_node.log"
    assert log.is_file()
