"""Speed of the node graph against a bare rclpy relay chain measured in the same run.

Measures, on this machine and in one go:
  1. bare rclpy relay rings (one process per hop, raw TwistStamped, the same wait-set loop the nodes use)
     of 3 hops (the lockstep critical path plant -> sensor -> controller -> plant), left to the OS's CPU
     placement (the bare baseline) and all on the one CPU `surge-sil run` gives the loop's nodes; and of
     13 hops (every delivery the graph makes per step: /clock to wave, reference and recorder;
     true_speed, measured_speed, reference, disturbance and thrust_cmd each to its consumer and to the
     recorder);
  2. `surge-sil run` of the 50 s noise+wave scenario (10,001 lockstep steps), one process per node, as a
     whole command (start-up and shutdown included) and per step inside the loop; then --compose;
  3. the real-time mode at 200 Hz: step-period jitter and sensor-to-command latency, p50/p99.
Prints the ratios against the targets: graph per-step time <= 1.5x the chain's (against each ring),
whole run >= 5x real time; and the multi-process run once more with --cpu-affinity off.

Usage: python bench/bench_graph.py [--steps N] [--runs R] [--domain D] [--skip-realtime]
       python bench/bench_graph.py --compare-executors N [--steps N] [--domain D]
(the second: only N interleaved A/B pairs of the 3-hop ring, the nodes' Spinner against EventsExecutor)
(sets ROS_DOMAIN_ID=D, default 39, and ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST for everything it starts)
"""

from __future__ import annotations

import argparse
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from surge_sil.graph.placement import plan_placement

CRITICAL_PATH_HOPS = 3
#: Deliveries per lockstep step: /clock x3 (wave, reference, recorder), five stamped topics x2 each.
GRAPH_DELIVERIES = 13
SIMULATED_S = 50.0


EXECUTORS = ("spinner", "events")


class EventsSpinner:
    """rclpy.experimental.EventsExecutor behind the Spinner's spin_until, for the A/B ring comparison."""

    def __init__(self, node: object, stops: object) -> None:
        from rclpy.experimental import EventsExecutor

        self.stops = stops
        self.executor = EventsExecutor(context=node.context)
        self.executor.add_node(node)

    def spin_until(self, done: object) -> bool:
        """Spin (one event or 50 ms at a time) until ``done()`` or a stop request."""
        while not done():
            if self.stops.count:
                return False
            self.executor.spin_once(timeout_sec=0.05)
        return True


def relay(index: int, hops: int, steps: int, executor: str = "spinner") -> None:
    """One process of a ring of ``hops``: forward every message on /bench_chain<i-1> to /bench_chain<i>."""
    import rclpy
    from geometry_msgs.msg import TwistStamped
    from rclpy.node import Node

    from surge_sil.interface import StampedCodec
    from surge_sil.nodes.spinning import Spinner, init_ros
    from surge_sil.nodes.wire import BENCH_QOS

    stops = init_ros([])
    node = Node(f"bench_chain{index}")
    publisher = node.create_publisher(TwistStamped, f"/bench_chain{index}", BENCH_QOS)
    codec = StampedCodec()
    state = {"count": 0, "started": 0.0, "elapsed": 0.0}

    def forward(payload: bytes) -> None:
        stamp, value = codec.decode(payload)
        if index == 0:
            state["count"] += 1
            if state["count"] > steps:
                state["elapsed"] = time.perf_counter() - state["started"]
                return
        publisher.publish(codec.encode(stamp, value))

    node.create_subscription(TwistStamped, f"/bench_chain{(index - 1) % hops}", forward, BENCH_QOS, raw=True)
    spinner = Spinner([node], stops) if executor == "spinner" else EventsSpinner(node, stops)
    spinner.spin_until(
        lambda: (
            publisher.get_subscription_count() >= 1
            and node.count_publishers(f"/bench_chain{(index - 1) % hops}") >= 1
        )
    )
    if index == 0:
        topics = [f"/bench_chain{i}" for i in range(hops)]
        spinner.spin_until(
            lambda: all(node.count_publishers(t) >= 1 and node.count_subscribers(t) >= 1 for t in topics)
        )
        time.sleep(0.5)  # every relay has seen its own reader and writer by now
        state["started"] = time.perf_counter()
        publisher.publish(codec.encode(0, 0.0))
        deadline = time.monotonic() + 300
        if (
            not spinner.spin_until(lambda: state["elapsed"] > 0 or time.monotonic() > deadline)
            or not state["elapsed"]
        ):
            raise SystemExit("relay chain lost a message (a relay was not matched yet); run again")
        print(f"{state['elapsed'] / steps * 1e6:.1f}", flush=True)
    else:
        spinner.spin_until(lambda: False)
    node.destroy_node()
    rclpy.try_shutdown()


def chain_step_us(
    hops: int, steps: int, env: dict[str, str], cpus: set[int] | None = None, executor: str = "spinner"
) -> float:
    """Per-step (one trip round the ring) time of a ``hops``-process relay ring [us], on ``cpus`` if given."""
    script = str(Path(__file__).resolve())
    ring = ["--hops", str(hops), "--steps", str(steps), "--executor", executor]
    place = None if cpus is None else lambda: os.sched_setaffinity(0, cpus)
    relays = [
        subprocess.Popen([sys.executable, script, "--relay", str(i), *ring], env=env, preexec_fn=place)
        for i in range(1, hops)
    ]
    try:
        head = subprocess.run(
            [sys.executable, script, "--relay", "0", *ring],
            env=env,
            capture_output=True,
            text=True,
            timeout=300,
            check=True,
            preexec_fn=place,
        )
    finally:
        for process in relays:
            process.send_signal(2)
        for process in relays:
            process.wait(timeout=10)
    return float(head.stdout.strip().splitlines()[-1])


def surge_sil_run(args: list[str], env: dict[str, str]) -> tuple[float, str]:
    """(wall seconds of the whole command, its stderr)."""
    started = time.perf_counter()
    result = subprocess.run(
        [sys.executable, "-m", "surge_sil.cli", "run", *args],
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
        check=False,
    )
    wall = time.perf_counter() - started
    if result.returncode != 0:
        raise SystemExit(f"surge-sil run {' '.join(args)} failed: {result.stderr.strip()}")
    return wall, result.stderr


def compare_executors(pairs: int, steps: int, env: dict[str, str]) -> None:
    """Interleaved A/B of the 3-hop ring: Spinner (raw takes from one wait set) vs EventsExecutor."""
    times: dict[str, list[float]] = {name: [] for name in EXECUTORS}
    for pair in range(pairs):
        for name in EXECUTORS if pair % 2 == 0 else EXECUTORS[::-1]:
            times[name].append(chain_step_us(CRITICAL_PATH_HOPS, steps, env, executor=name))
    for name, values in times.items():
        print(f"3-hop ring, {name}: median {statistics.median(values):.0f} us/step "
              f"({', '.join(f'{v:.0f}' for v in values)})")
    ratio = statistics.median(times["events"]) / statistics.median(times["spinner"])
    print(f"EventsExecutor / Spinner per-step time: {ratio:.2f}x")


def main() -> None:
    """Run the three measurements and print the figures and ratios."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=10_001, help="relay-chain round trips (default 10,001)")
    parser.add_argument("--domain", type=int, default=39, help="ROS_DOMAIN_ID to use (default 39)")
    parser.add_argument("--runs", type=int, default=3, help="surge-sil runs per mode; medians (default 3)")
    parser.add_argument("--skip-realtime", action="store_true", help="skip the 200 Hz real-time measurement")
    parser.add_argument(
        "--compare-executors",
        type=int,
        default=0,
        metavar="N",
        help="only compare the nodes' Spinner with rclpy's EventsExecutor on the 3-hop ring, N A/B pairs",
    )
    parser.add_argument("--relay", type=int, default=None, help=argparse.SUPPRESS)
    parser.add_argument("--executor", choices=EXECUTORS, default="spinner", help=argparse.SUPPRESS)
    parser.add_argument("--hops", type=int, default=CRITICAL_PATH_HOPS, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.relay is not None:
        relay(args.relay, args.hops, args.steps, args.executor)
        return
    env = {**os.environ, "ROS_DOMAIN_ID": str(args.domain), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    if args.compare_executors:
        compare_executors(args.compare_executors, args.steps, env)
        return
    chains = {f"{CRITICAL_PATH_HOPS}-hop ring": chain_step_us(CRITICAL_PATH_HOPS, args.steps, env)}
    placement = plan_placement(os.sched_getaffinity(0), taken=set())
    if placement is not None:
        pinned = chain_step_us(CRITICAL_PATH_HOPS, args.steps, env, {placement[0]})
        chains[f"{CRITICAL_PATH_HOPS}-hop ring on CPU {placement[0]}"] = pinned
    chains[f"{GRAPH_DELIVERIES}-hop ring"] = chain_step_us(GRAPH_DELIVERIES, args.steps, env)
    for name, chain_us in chains.items():
        print(f"relay {name}: {chain_us:.0f} us/step ({1e6 / chain_us:.0f} steps/s)")
    with tempfile.TemporaryDirectory() as scratch:
        variants = (
            ("multi-process", []),
            ("multi-process, --cpu-affinity off", ["--cpu-affinity", "off"]),
            ("composed", ["--compose"]),
        )
        for variant, (label, extra) in enumerate(variants):
            walls, rates = [], []
            for run in range(args.runs):
                bag = f"{scratch}/{variant}-{run}"
                wall, stderr = surge_sil_run(
                    ["--scenario", "noise_wave", "--bag", bag, "--format", "json", *extra], env
                )
                loop = re.search(r"\((\d+) steps/s in the loop\)", stderr)
                walls.append(wall)
                rates.append(float(loop.group(1)) if loop else float("nan"))
            wall, steps_per_s = statistics.median(walls), statistics.median(rates)
            graph_us = 1e6 / steps_per_s
            ratios = ", ".join(f"{graph_us / us:.2f}x the {name}" for name, us in chains.items())
            print(
                f"surge-sil run {label} (median of {args.runs}, whole {min(walls):.2f}-{max(walls):.2f} s): "
                f"{steps_per_s:.0f} steps/s in the loop ({graph_us:.0f} us/step = {ratios}; target <= 1.5x); "
                f"whole run {wall:.2f} s = {SIMULATED_S / wall:.1f}x real time (target >= 5x)"
            )
        if not args.skip_realtime:
            _, stderr = surge_sil_run(
                [
                    "--mode",
                    "realtime",
                    "--scenario",
                    "noise_wave",
                    "--duration",
                    "10",
                    "--bag",
                    f"{scratch}/realtime",
                    "--format",
                    "json",
                ],
                env,
            )
            timing = re.search(r"step-period jitter .*", stderr)
            print(f"real time at 200 Hz (10 s): {timing.group(0) if timing else stderr.strip()}")


if __name__ == "__main__":
    main()
