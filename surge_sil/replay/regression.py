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
import struct
import sys
import tempfile
from pathlib import Path

import numpy as np

from surge_sil.bags.errors import CorruptBagError
from surge_sil.bags.reader import Bag, open_bag_with_notes
from surge_sil.bags.writer import BagWriter
from surge_sil.core.config import default_config_files, load_config
from surge_sil.core.controllers import validate_designs
from surge_sil.errors import OutputExistsError, SurgeSilError
from surge_sil.formatting import render_results
from surge_sil.graph.errors import GraphError
from surge_sil.graph.supervisor import Ending
from surge_sil.interface import (
    CONTROLLER_INPUTS,
    DEFAULT_FIELDS,
    TOPIC_THRUST_CMD,
    TOPIC_TYPES,
    RunMetadata,
    cdr_stamp_ns,
    decode_fixed,
)
from surge_sil.interface.ranges import TIMEOUT_RANGE_S, out_of_range

STARTUP_TIMEOUT_S = 30.0
COMMAND_TOPIC = TOPIC_THRUST_CMD


class RegressionError(SurgeSilError):
    """A regression that cannot run as asked: a bad --tolerance or --timeout."""


def _inputs_by_stamp(bag: Bag) -> dict[str, dict[int, bytes]]:
    """Recorded input payloads per topic, keyed by header stamp."""
    for topic in (*CONTROLLER_INPUTS, COMMAND_TOPIC):
        bag.require_topic(topic)
    inputs: dict[str, dict[int, bytes]] = {topic: {} for topic in CONTROLLER_INPUTS}
    for topic, log_time, payload in bag.raw_messages(CONTROLLER_INPUTS):
        try:
            inputs[topic][cdr_stamp_ns(payload)] = payload
        except (IndexError, struct.error):  # shorter than its encapsulation header and stamp
            raise CorruptBagError(
                f"{bag.path}: topic '{topic}': a message of {len(payload)} bytes (log time {log_time} ns) "
                "is too short to hold its header stamp"
            ) from None
    return inputs


def _why(ending: Ending | None) -> str:
    """The driver's own reason (it names the controller's fault)."""
    return ending.reason if ending is not None else "the regression driver did not end"


def drive(
    inputs: dict[str, dict[int, bytes]],
    out: BagWriter,
    controller_args: list[str],
    timeout_s: float,
    log_dir: Path,
) -> dict[int, bytes]:
    """Run controller_node as a process driven, sample by sample, by a node in this process (one supervisor).

    Returns the controller's commands by stamp; GraphError when it does not start or answer in time.
    """
    import rclpy

    from surge_sil.graph.processes import ProcessGroup, node_command
    from surge_sil.graph.supervisor import Graph, LocalNodes, ProcessNodes, RunRoles, supervise
    from surge_sil.nodes.spinning import Spinner
    from surge_sil.replay.driver import RegressionDriver

    group = ProcessGroup(log_dir)
    context = rclpy.Context()
    rclpy.init(args=[], context=context)
    driver = None
    try:
        group.start("controller_node", [*node_command("controller_node"), "--ros-args", *controller_args])
        driver = RegressionDriver(inputs, out, timeout_s, STARTUP_TIMEOUT_S, context=context)
        local = LocalNodes([driver], Spinner([driver]))
        roles = RunRoles(owner=driver.get_name(), sources=("controller_node",), lockstep=False)
        failure = supervise(Graph(ProcessNodes(group), local), roles, owner_failure=_why)
        local.close()
        if failure is not None:
            raise GraphError(f"{failure} (what was recorded is in {out.path})")
        return driver.commands
    finally:
        group.close()
        if driver is not None:
            driver.destroy_node()
        rclpy.try_shutdown(context=context)


def run_regression(args: argparse.Namespace) -> int:
    """Handler of ``surge-sil replay BAG --controller P --bag OUT``."""
    if args.tolerance is not None and (
        reason := out_of_range("--tolerance", args.tolerance, (0.0, math.inf), unit=" N")
    ):
        raise RegressionError(reason)
    if reason := out_of_range("--timeout", args.timeout, TIMEOUT_RANGE_S, unit=" s"):
        raise RegressionError(reason)
    if args.out.exists():
        raise OutputExistsError(f"{args.out}: exists already; refusing to overwrite it")
    config_files = args.config or default_config_files()
    config = load_config(config_files)
    validate_designs(config)
    spec = config.controller(args.controller)  # unknown preset: clear error, no process
    bag, notes = open_bag_with_notes(args.bag)
    for note in notes:
        print(f"surge-sil replay: warning: {note}", file=sys.stderr)
    inputs = _inputs_by_stamp(bag)
    recorded = bag.series({"u": (COMMAND_TOPIC, None)})["u"]
    recorded_run = RunMetadata.from_custom_data(bag.custom_data)
    method = args.discretization or recorded_run.discretization or "tustin"
    custom = dict(bag.custom_data)
    custom.update(
        RunMetadata.of(
            controller=spec.name,
            controller_params=json.dumps(spec.params),
            discretization=method,
            mode="lockstep",
        ).to_custom_data()
    )
    controller_args = [arg for path in config_files for arg in ("--params-file", str(path))]
    controller_args += ["-p", f"controller:={spec.name}", "-p", f"discretization:={method}"]
    with tempfile.TemporaryDirectory(prefix="surge_sil_regression_") as log_dir:
        with BagWriter(args.out, custom_data=custom) as out:
            commands = drive(inputs, out, controller_args, args.timeout, Path(log_dir))
    stamps = np.array(sorted(commands), dtype=np.int64)
    command_type = TOPIC_TYPES[COMMAND_TOPIC]
    _, new_u = decode_fixed(command_type, DEFAULT_FIELDS[command_type], [commands[s] for s in stamps], stamps)
    index = np.searchsorted(recorded.stamps_ns, stamps)
    matched = (index < recorded.stamps_ns.size) & (
        recorded.stamps_ns[np.minimum(index, recorded.stamps_ns.size - 1)] == stamps
    )
    delta = new_u[matched] - recorded.values[index[matched]]
    recorded_controller = recorded_run.controller or "recorded"
    max_du = float(np.max(np.abs(delta))) if delta.size else math.nan
    row = {
        "max_abs_du": max_du,
        "rms_du": float(np.sqrt(np.mean(delta**2))) if delta.size else math.nan,
        "samples": int(delta.size) if args.format == "json" else str(delta.size),  # text: no "10001.0"
    }
    scenario = recorded_run.scenario or "bag"
    print(render_results({scenario: {f"{spec.name} vs {recorded_controller}": row}}, args.format))
    print(f"commands of {spec.name} recorded to {args.out}", file=sys.stderr)
    if args.tolerance is not None and not max_du <= args.tolerance:
        print(
            f"surge-sil replay: regression: max |du| = {max_du:g} N exceeds --tolerance {args.tolerance:g}",
            file=sys.stderr,
        )
        return 1
    return 0
