"""Controller-in-the-loop regression: a bag's recorded inputs through a real controller_node, in lockstep.

For every recorded sample k (in stamp order) the recorded /surge/reference and /surge/measured_speed
payloads are published unchanged, then we wait for the controller's /surge/thrust_cmd stamped t_k
before sending sample k+1. Inputs and new commands are written to the output bag; the new commands
are compared with the ones recorded in the source bag (max |Δu|).
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from surge_sil.bags.reader import Bag, open_bag
from surge_sil.bags.writer import BagWriter
from surge_sil.core.config import default_config_files, load_config
from surge_sil.core.controllers import validate_designs
from surge_sil.errors import OutputExistsError, SurgeSilError
from surge_sil.formatting import render_results
from surge_sil.interface import TOPIC_MEASURED_SPEED as MEASURED_SPEED_TOPIC
from surge_sil.interface import TOPIC_REFERENCE as REFERENCE_TOPIC
from surge_sil.interface import TOPIC_THRUST_CMD as COMMAND_TOPIC
from surge_sil.interface import TOPIC_TYPES, cdr_stamp_ns, decode_fixed

STARTUP_TIMEOUT_S = 30.0
INPUT_TOPICS = (REFERENCE_TOPIC, MEASURED_SPEED_TOPIC)


class RegressionError(SurgeSilError):
    """The controller node could not be started, or did not answer a sample in time."""


def _inputs_by_stamp(bag: Bag) -> dict[str, dict[int, bytes]]:
    """Recorded input payloads per topic, keyed by header stamp."""
    for topic in (*INPUT_TOPICS, COMMAND_TOPIC):
        bag.require_topic(topic)
    inputs: dict[str, dict[int, bytes]] = {topic: {} for topic in INPUT_TOPICS}
    for topic, _, payload in bag.raw_messages(INPUT_TOPICS):
        inputs[topic][cdr_stamp_ns(payload)] = payload
    return inputs


def _start_controller(preset: str, method: str, config_files: list[Path]) -> subprocess.Popen:
    command = [sys.executable, "-m", "surge_sil.nodes.controller_node", "--ros-args"]
    for path in config_files:
        command += ["--params-file", str(path)]
    command += ["-p", f"controller:={preset}", "-p", f"discretization:={method}"]
    return subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)


def _stop(process: subprocess.Popen) -> str:
    if process.poll() is None:
        process.terminate()
        try:
            process.wait(timeout=5)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()
    return process.stderr.read() if process.stderr else ""


def drive(
    inputs: dict[str, dict[int, bytes]], out: BagWriter, process: subprocess.Popen, timeout_s: float
) -> dict[int, bytes]:
    """Publish each sample's inputs, wait for its command; return the commands by stamp."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from std_msgs.msg import Header  # noqa: F401 - makes sure the message packages are importable

    from surge_sil.nodes.common import BENCH_QOS
    from surge_sil.nodes.replay_node import message_class

    stamps = sorted(set(inputs[REFERENCE_TOPIC]) & set(inputs[MEASURED_SPEED_TOPIC]))
    context = rclpy.Context()
    rclpy.init(args=[], context=context)
    node = rclpy.create_node("surge_sil_regression", context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    commands: dict[int, bytes] = {}
    try:
        publishers = {
            topic: node.create_publisher(message_class(TOPIC_TYPES[topic]), topic, BENCH_QOS)
            for topic in INPUT_TOPICS
        }
        node.create_subscription(
            message_class(TOPIC_TYPES[COMMAND_TOPIC]),
            COMMAND_TOPIC,
            lambda payload: commands.__setitem__(cdr_stamp_ns(payload), payload),
            BENCH_QOS,
            raw=True,
        )
        connections = {
            topic: out.add_topic(topic, TOPIC_TYPES[topic]) for topic in (*INPUT_TOPICS, COMMAND_TOPIC)
        }
        deadline = time.monotonic() + STARTUP_TIMEOUT_S
        while any(p.get_subscription_count() == 0 for p in publishers.values()):
            if process.poll() is not None or time.monotonic() > deadline:
                raise RegressionError(f"controller_node did not start: {_stop(process).strip()[-500:]}")
            executor.spin_once(timeout_sec=0.02)
        for stamp in stamps:
            for topic in INPUT_TOPICS:
                payload = inputs[topic][stamp]
                publishers[topic].publish(payload)
                out.write(connections[topic], stamp, payload)
            deadline = time.monotonic() + timeout_s
            while stamp not in commands:
                if time.monotonic() > deadline or process.poll() is not None:
                    raise RegressionError(
                        f"controller_node gave no command for stamp {stamp} ns within {timeout_s:g} s"
                    )
                executor.spin_once(timeout_sec=0.01)
            out.write(connections[COMMAND_TOPIC], stamp, commands[stamp])
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=context)
    return commands


def run_regression(args: argparse.Namespace) -> int:
    """Handler of ``surge-sil replay BAG --controller P --bag OUT``."""
    if args.out.exists():
        raise OutputExistsError(f"{args.out}: exists already; refusing to overwrite it")
    config_files = args.config or default_config_files()
    config = load_config(config_files)
    validate_designs(config)
    spec = config.controller(args.controller)  # unknown preset: clear error, no process
    bag = open_bag(args.bag)
    inputs = _inputs_by_stamp(bag)
    recorded = bag.series({"u": (COMMAND_TOPIC, None)})["u"]
    method = args.discretization or bag.custom_data.get("surge_sil.discretization") or "tustin"
    custom = dict(bag.custom_data)
    custom.update(
        {
            "surge_sil.controller": spec.name,
            "surge_sil.controller_params": json.dumps(spec.params),
            "surge_sil.discretization": method,
            "surge_sil.mode": "lockstep",
        }
    )
    process = _start_controller(spec.name, method, config_files)
    try:
        with BagWriter(args.out, custom_data=custom) as out:
            commands = drive(inputs, out, process, args.timeout)
    finally:
        _stop(process)
    stamps = np.array(sorted(commands), dtype=np.int64)
    _, new_u = decode_fixed(
        TOPIC_TYPES[COMMAND_TOPIC], "wrench.force.x", [commands[s] for s in stamps], stamps
    )
    index = np.searchsorted(recorded.stamps_ns, stamps)
    matched = (index < recorded.stamps_ns.size) & (
        recorded.stamps_ns[np.minimum(index, recorded.stamps_ns.size - 1)] == stamps
    )
    delta = new_u[matched] - recorded.values[index[matched]]
    recorded_controller = bag.custom_data.get("surge_sil.controller", "recorded")
    max_du = float(np.max(np.abs(delta))) if delta.size else math.nan
    row = {
        "max_abs_du": max_du,
        "rms_du": float(np.sqrt(np.mean(delta**2))) if delta.size else math.nan,
        "samples": int(delta.size) if args.format == "json" else str(delta.size),  # text: no "10001.0"
    }
    scenario = bag.custom_data.get("surge_sil.scenario", "bag")
    print(render_results({scenario: {f"{spec.name} vs {recorded_controller}": row}}, args.format))
    print(f"commands of {spec.name} recorded to {args.out}", file=sys.stderr)
    if args.tolerance is not None and not max_du <= args.tolerance:
        print(
            f"surge-sil replay: regression: max |du| = {max_du:g} N exceeds --tolerance {args.tolerance:g}",
            file=sys.stderr,
        )
        return 1
    return 0
