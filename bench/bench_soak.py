"""Soak: the real-time graph at 200 Hz with the recorder for --minutes; nothing lost, memory flat.

Starts plant (realtime), wave, reference, sensor, controller and recorder as separate processes in their
own loopback-only ROS domain, plus an independent reliable keep-all subscriber in this process. At the end
it prints, per topic, the samples the plant stepped (every topic carries one message per sample), what the
independent subscriber received and what the bag holds (read back with rosbags), and per node the
resident memory (VmRSS from /proc/<pid>/status) after warm-up and at the end: growth and ratio.

    python bench/bench_soak.py --minutes 10          # the issue's soak
    python bench/bench_soak.py --minutes 1           # the short version
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import rclpy
from geometry_msgs.msg import TwistStamped, WrenchStamped
from rclpy.executors import SingleThreadedExecutor
from rosbags.rosbag2 import Reader
from rosgraph_msgs.msg import Clock

from surge_sil.interface import StampedCodec
from surge_sil.nodes.wire import BENCH_QOS

ROOT = Path(__file__).resolve().parents[1]
CONFIG = [f"{ROOT}/config/{name}.yaml" for name in ("plant", "scenarios", "controllers")]
TOPICS = {
    "/clock": Clock,
    "/surge/true_speed": TwistStamped,
    "/surge/measured_speed": TwistStamped,
    "/surge/reference": TwistStamped,
    "/surge/disturbance": WrenchStamped,
    "/surge/thrust_cmd": WrenchStamped,
}
WARM_UP_S = 10.0
SAMPLE_EVERY_S = 5.0


def start(name: str, env: dict[str, str], logs: Path, **parameters: object) -> subprocess.Popen:
    """Start one node process (module surge_sil.nodes.<name>) with the config files and parameters."""
    args = [sys.executable, "-m", f"surge_sil.nodes.{name}", "--ros-args"]
    for path in CONFIG:
        args += ["--params-file", path]
    for key, value in parameters.items():
        args += ["-p", f"{key}:={value}"]
    with open(logs / f"{name}.log", "w") as log:
        return subprocess.Popen(args, env=env, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)


def rss_kib(pid: int) -> int:
    """Resident set size of a process [KiB] (0 once it has exited)."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    except FileNotFoundError:
        pass
    return 0


class Counter:
    """Independent reliable keep-all subscriber counting every message per topic."""

    def __init__(self, domain_id: int) -> None:
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = rclpy.create_node("soak_counter", context=self.context)
        self.counts = dict.fromkeys(TOPICS, 0)
        for topic, msg_type in TOPICS.items():
            self.node.create_subscription(msg_type, topic, self._counter(topic), BENCH_QOS, raw=True)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.running = True
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _counter(self, topic: str):  # noqa: ANN202 - a callback factory
        def count(_: bytes) -> None:
            self.counts[topic] += 1

        return count

    def _spin(self) -> None:
        while self.running:
            self.executor.spin_once(timeout_sec=0.05)

    def close(self) -> None:
        """Take what is still queued (until 1 s without news), then stop spinning and release DDS."""
        total = -1
        while total != sum(self.counts.values()):
            total = sum(self.counts.values())
            time.sleep(1.0)
        self.running = False
        self.thread.join(2.0)
        self.executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)


def main() -> int:
    """Run the soak and print the loss and memory tables."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=10.0, help="simulated = wall minutes (default 10)")
    parser.add_argument("--domain", type=int, default=118, help="ROS_DOMAIN_ID (default 118)")
    parser.add_argument("--controller", default="mrc", help="controller preset (default mrc)")
    parser.add_argument(
        "--measurement-timeout",
        type=float,
        default=0.1,
        help="controller watchdog [s] (default 0.1, the node's; 0 = off)",
    )
    args = parser.parse_args()
    duration = args.minutes * 60.0
    workdir = Path(tempfile.mkdtemp(prefix="surge_soak_"))
    bag = workdir / "bag"
    os.environ.update(ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", ROS_DOMAIN_ID=str(args.domain))
    python_path = os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")]))
    env = {**os.environ, "PYTHONPATH": python_path}
    counter = Counter(args.domain)
    nodes = {"recorder_node": start("recorder_node", env, workdir, bag_path=bag)}
    for name in ("wave_node", "reference_node", "sensor_node"):  # readers: next node, recorder, counter
        nodes[name] = start(name, env, workdir, scenario="noise_wave", expected_subscribers=3)
    nodes["controller_node"] = start(
        "controller_node",
        env,
        workdir,
        controller=args.controller,
        expected_subscribers=3,
        measurement_timeout=args.measurement_timeout,
    )
    report = workdir / "plant.json"
    nodes["plant_node"] = start(
        "plant_node",
        env,
        workdir,
        scenario="noise_wave",
        mode="realtime",
        duration=duration,
        expected_subscribers=3,
        expected_clock_subscribers=4,
        report_file=report,
        connect_timeout=60.0,
    )
    memory: dict[str, list[tuple[float, int]]] = {name: [] for name in nodes}
    started = time.monotonic()
    plant = nodes["plant_node"]
    try:
        while plant.poll() is None:
            time.sleep(SAMPLE_EVERY_S if time.monotonic() - started > WARM_UP_S else 1.0)
            elapsed = time.monotonic() - started
            for name, process in nodes.items():
                memory[name].append((elapsed, rss_kib(process.pid)))
        time.sleep(1.0)  # let the last messages reach the recorder and the counter
    finally:
        for process in nodes.values():
            if process.poll() is None:
                os.killpg(process.pid, signal.SIGINT)
        for process in nodes.values():
            try:
                process.wait(30)
            except subprocess.TimeoutExpired:
                os.killpg(process.pid, signal.SIGKILL)
        counter.close()
    summary = json.loads(report.read_text()) if report.exists() else {}
    samples = summary.get("published", 0)
    with Reader(bag) as reader:
        recorded = {c.topic: c.msgcount for c in reader.connections}
        command = [c for c in reader.connections if c.topic == "/surge/thrust_cmd"]
        zero_commands = sum(
            1
            for _, _, raw in reader.messages(connections=command)
            if StampedCodec.decode(bytes(raw))[1] == 0.0
        )
    print(
        f"soak: {args.minutes:g} min real time at 200 Hz, controller {args.controller}; plant "
        f"{summary.get('status', '?')}, {samples} samples, jitter p99 "
        f"{summary.get('jitter_us', {}).get('p99', float('nan')):.0f} us, {summary.get('late_steps', '?')} "
        f"steps held an older command; {zero_commands} commands were the watchdog's 0 N "
        f"(measurement_timeout {args.measurement_timeout:g} s)"
    )
    print("| topic | samples stepped | received (independent reader) | recorded | received, not recorded |")
    print("|---|---|---|---|---|")
    lost_any = False
    for topic in TOPICS:
        received, in_bag = counter.counts[topic], recorded.get(topic, 0)
        lost_any |= received > in_bag or in_bag < samples - 1
        print(f"| {topic} | {samples} | {received} | {in_bag} | {max(received - in_bag, 0)} |")
    print("| node | RSS after warm-up [MiB] | RSS at end [MiB] | growth [MiB] | ratio end/warm-up |")
    print("|---|---|---|---|---|")
    for name, series in memory.items():
        warm = next((kib for t, kib in series if t >= WARM_UP_S and kib), series[0][1] if series else 0)
        end = next((kib for _, kib in reversed(series) if kib), 0)
        ratio = end / warm if warm else float("nan")
        print(f"| {name} | {warm / 1024:.1f} | {end / 1024:.1f} | {(end - warm) / 1024:+.2f} | {ratio:.3f} |")
    print(f"logs and bag: {workdir}")
    return 1 if lost_any or summary.get("status") != "ok" else 0


if __name__ == "__main__":
    sys.exit(main())
