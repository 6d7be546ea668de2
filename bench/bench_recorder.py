"""Recorder throughput: recorder_node against a bare raw subscriber (the baseline), same publisher, same run.

A publisher process sends SAMPLES samples on the six bench topics at a paced rate (``--rate`` samples/s,
6 messages each; 0 = as fast as it can). The receiver (bare counting subscriber on the events executor, or
recorder_node with ``expected_samples``) stops at the final sample. Printed: messages/s from the
publisher's first message to the receiver having everything, and the recorder/bare time ratio.

    PYTHONPATH=. ROS_DOMAIN_ID=58 ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST python bench/bench_recorder.py
"""

from __future__ import annotations

import argparse
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

TOPICS = (
    "/surge/reference",
    "/surge/true_speed",
    "/surge/measured_speed",
    "/surge/thrust_cmd",
    "/surge/disturbance",
    "/clock",
)
DT_NS = 5_000_000


def _types() -> dict[str, type]:
    from geometry_msgs.msg import TwistStamped, WrenchStamped
    from rosgraph_msgs.msg import Clock

    special = {"/clock": Clock, "/surge/thrust_cmd": WrenchStamped, "/surge/disturbance": WrenchStamped}
    return {topic: special.get(topic, TwistStamped) for topic in TOPICS}


def _qos() -> object:
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(history=HistoryPolicy.KEEP_ALL, depth=10_000, reliability=ReliabilityPolicy.RELIABLE)


def publish(samples: int, rate: float) -> None:
    """Publisher process: pre-serialized payloads, paced at ``rate`` samples/s; prints its start time."""
    import rclpy
    from rclpy.impl.implementation_singleton import rclpy_implementation
    from rclpy.serialization import serialize_message

    rclpy.init()
    node = rclpy.create_node("bench_recorder_publisher")
    types = _types()
    publishers = [node.create_publisher(types[topic], topic, _qos()) for topic in TOPICS]
    rows = []
    for k in range(samples):
        row = []
        for topic, publisher in zip(TOPICS, publishers, strict=True):
            message = types[topic]()
            stamp = message.clock if topic == "/clock" else message.header.stamp
            stamp.sec, stamp.nanosec = divmod(k * DT_NS, 1_000_000_000)
            row.append((publisher, serialize_message(message)))
        rows.append(row)
    while any(publisher.get_subscription_count() < 1 for publisher in publishers):
        time.sleep(0.01)
    time.sleep(0.2)
    start = time.monotonic()
    print(f"start {start}", flush=True)
    for k, row in enumerate(rows):
        for publisher, data in row:
            while True:  # a keep-all writer refuses samples while its history is full of unacknowledged ones
                try:
                    publisher.publish(data)
                    break
                except rclpy_implementation.RCLError:
                    time.sleep(0.001)
        if rate > 0:
            time.sleep(max(0.0, start + (k + 1) / rate - time.monotonic()))
    time.sleep(30)  # stay alive for DDS repairs; the bench kills this process


def bare(samples: int) -> None:
    """Baseline receiver: raw subscriptions on the events executor, counting only; prints its end time."""
    import rclpy
    from rclpy.experimental import EventsExecutor

    rclpy.init()
    node = rclpy.create_node("bench_recorder_bare")
    final = (samples - 1) * DT_NS
    done: set[str] = set()

    def subscriber(topic: str) -> object:
        def on_message(payload: bytes) -> None:
            if (
                int.from_bytes(payload[4:8], "little") * 1_000_000_000
                + int.from_bytes(payload[8:12], "little")
                >= final
            ):
                done.add(topic)

        return on_message

    types = _types()
    for topic in TOPICS:
        node.create_subscription(types[topic], topic, subscriber(topic), _qos(), raw=True)
    executor = EventsExecutor()
    executor.add_node(node)
    while len(done) < len(TOPICS):
        executor.spin_once(timeout_sec=0.05)
    print(f"end {time.monotonic()}", flush=True)


def _run(receiver: list[str], samples: int, rate: float, env: dict[str, str]) -> tuple[float, float]:
    """Seconds from the publisher's first message to the receiver having all; the receiver's CPU seconds."""
    receiving = subprocess.Popen(
        receiver, env=env, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True
    )
    publishing = subprocess.Popen(
        [sys.executable, __file__, "--publish", "--samples", str(samples), "--rate", str(rate)],
        env=env,
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        start = float(publishing.stdout.readline().split()[1])
        cpu_before = _children_cpu()
        out = receiving.communicate(timeout=120)[0]
        cpu = _children_cpu() - cpu_before  # the receiver is the only child reaped in between
        end_lines = [line for line in out.splitlines() if line.startswith("end ")]
        end = float(end_lines[0].split()[1]) if end_lines else time.monotonic()  # recorder: its exit
        return end - start, cpu
    finally:
        for process in (publishing, receiving):
            process.kill()
            process.wait()


def _children_cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def main() -> None:
    """Run the baseline and the recorder on the same bursts and print the comparison."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=10_001)
    parser.add_argument("--rate", type=float, default=0.0, help="samples/s (x6 messages); 0 = unpaced")
    parser.add_argument("--publish", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--bare", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.publish:
        return publish(args.samples, args.rate)
    if args.bare:
        return bare(args.samples)
    env = {**os.environ, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    env.setdefault("ROS_DOMAIN_ID", "58")
    env["PYTHONPATH"] = os.pathsep.join(
        filter(None, [str(Path(__file__).resolve().parents[1]), env.get("PYTHONPATH")])
    )
    messages = args.samples * len(TOPICS)
    baseline, baseline_cpu = _run(
        [sys.executable, __file__, "--bare", "--samples", str(args.samples)], args.samples, args.rate, env
    )
    workdir = Path(tempfile.mkdtemp(prefix="bench_recorder_"))
    try:
        recorder_command = [
            sys.executable,
            "-m",
            "surge_sil.nodes.recorder_node",
            "--ros-args",
            "-p",
            f"bag_path:={workdir / 'bag'}",
            "-p",
            f"expected_samples:={args.samples}",
            "-p",
            "dt:=0.005",
        ]
        recorded, recorded_cpu = _run(recorder_command, args.samples, args.rate, env)
    finally:
        shutil.rmtree(workdir)
    pace = f"{args.rate * len(TOPICS):.0f} msgs/s paced" if args.rate else "unpaced"
    print(f"{messages} messages, publisher {pace}")
    print(
        f"bare raw subscriber: {baseline:.2f} s = {messages / baseline:,.0f} msgs/s, CPU {baseline_cpu:.2f} s"
    )
    print(
        f"recorder_node:       {recorded:.2f} s = {messages / recorded:,.0f} msgs/s, CPU {recorded_cpu:.2f} s"
    )
    print(f"ratio recorder/bare: wall {recorded / baseline:.2f}, CPU {recorded_cpu / baseline_cpu:.2f}")
    print(f"recorder capacity:   >= {messages / recorded_cpu:,.0f} msgs per CPU-s (start-up, close included)")


if __name__ == "__main__":
    main()
