"""``surge-sil run``: the scenario on the ROS 2 node graph, recorded to a bag, with the bag's metrics."""

from __future__ import annotations

import argparse
import sys
from collections import Counter
from pathlib import Path
from typing import Any

from surge_sil.cli.arguments import add_config_arguments, add_format_argument, check_range, load_from_args
from surge_sil.core.config import CONFIG_FILES, default_config_files
from surge_sil.errors import ExitCode, SurgeSilError, exit_code_epilog
from surge_sil.formatting import render_results, to_json
from surge_sil.graph.launcher import (
    CONNECT_TIMEOUT_S,
    CPU_AFFINITIES,
    EXTERNAL_CONTROLLER,
    MODES,
    NODE_STARTS,
    NODES,
    RECORDER_NODE,
    STEP_TIMEOUT_S,
    RunOutcome,
    RunSpec,
    check_new_bag,
    check_outside_readers,
    default_run_dir,
    presets_to_run,
    run,
    start_fork_server,
)
from surge_sil.graph.processes import ForkServer, process_start_monotonic
from surge_sil.interface import TOPIC_CLOCK
from surge_sil.interface.ranges import DURATION_RANGE_S, REAL_TIME_FACTOR_RANGE, SEED_RANGE, TIMEOUT_RANGE_S
from surge_sil.interface.report import LATENCY_UNMEASURED
from surge_sil.paths import name_refused

#: Top-level key of ``--format json``'s output that holds each run's timing (every other key is a scenario):
#: ``{preset: {"samples", "wall_s", "startup_s", "t0_monotonic_s", "loop_s", "steps_per_s"}}``.
TIMING_KEY = "timing"
#: The codes ``surge-sil run`` can end with.
EXIT_CODES = (
    ExitCode.OK,
    ExitCode.USAGE,
    ExitCode.OUTPUT_EXISTS,
    ExitCode.GRAPH_FAILED,
    ExitCode.INTERRUPTED,
)


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``run`` subcommand."""
    parser = subparsers.add_parser(
        "run",
        help="run a scenario on the ROS 2 node graph, record a bag, print its metrics",
        description="Start plant, wave, sensor, reference, controller and recorder nodes (one OS process "
        "each, or --compose for one process), run the scenario in lockstep or real time, "
        "stop every process, and print the metrics of the bag written.",
        epilog=exit_code_epilog(EXIT_CODES),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--scenario", default="noise_wave", help="scenario name (default: noise_wave)")
    parser.add_argument("--controller", default="mrc", help="preset name or 'all' (one run per preset)")
    parser.add_argument("--seed", type=int, default=0, help="noise seed: numpy.random.default_rng(seed)")
    parser.add_argument(
        "--mode",
        choices=MODES,
        default="lockstep",
        help="lockstep (deterministic, default) or realtime (wall-clock plant)",
    )
    parser.add_argument(
        "--duration", type=float, default=None, help="simulated time [s] (default: the scenario's)"
    )
    parser.add_argument(
        "--bag",
        type=Path,
        default=None,
        help="bag directory to create (default: runs/<timestamp>_<scenario>_<controller>/<preset>)",
    )
    parser.add_argument(
        "--compose",
        action="store_true",
        help="run all nodes in this process on one executor (same bag, faster start)",
    )
    parser.add_argument(
        "--real-time-factor",
        type=float,
        default=0.0,
        help="lockstep pacing: simulated s per wall s (0 = as fast as possible)",
    )
    parser.add_argument(
        "--step-timeout",
        type=float,
        default=STEP_TIMEOUT_S,
        help="wall seconds the plant waits for a command/disturbance before failing (not while a node "
        "of the graph says its publish waits for a slow reader)",
    )
    parser.add_argument(
        "--connect-timeout",
        type=float,
        default=CONNECT_TIMEOUT_S,
        help="wall seconds to wait for every node to connect before t = 0",
    )
    parser.add_argument(
        "--no-node",
        action="append",
        default=[],
        choices=NODES,
        metavar="NODE",
        help="do not start NODE (e.g. run your own controller in controller_node's place); repeatable",
    )
    parser.add_argument(
        "--wait-for-reader",
        action="append",
        default=[],
        metavar="TOPIC",
        help="before t = 0, wait for one more reader of TOPIC than the graph's own (a `ros2 topic echo` or "
        f"`ros2 bag record` started beside the run then gets every sample from 0; for {TOPIC_CLOCK} a "
        "reliable one); repeatable, once per reader",
    )
    parser.add_argument(
        "--controller-label",
        default=EXTERNAL_CONTROLLER,
        metavar="LABEL",
        help="with --no-node controller_node: the name the bag's metadata and the table give the controller "
        f"you run (default: {EXTERNAL_CONTROLLER}); --controller is then not used",
    )
    parser.add_argument(
        "--cpu-affinity",
        choices=CPU_AFFINITIES,
        default="auto",
        help="auto (default): from t = 0 of a multi-process lockstep run, plant, sensor and controller "
        "share one CPU claimed for the run, the other nodes use the CPUs no other run holds, else the "
        "loop's (two or more CPUs; runs side by side never share a loop CPU), and every node runs "
        "SCHED_BATCH (a woken node does not preempt the one that woke it); off: leave CPUs and scheduling "
        "to the OS",
    )
    parser.add_argument(
        "--node-start",
        choices=NODE_STARTS,
        default="fork",
        help="fork (default): fork each node from one process that has imported numpy, rclpy and the nodes "
        "once (each node still its own process, log and exit code); exec: start each node's installed "
        "executable, as ros2 run does",
    )
    add_config_arguments(parser)
    add_format_argument(parser)
    parser.set_defaults(func=handle)


def _config_files(args: argparse.Namespace) -> tuple[Path, ...]:
    base = [args.config_dir / name for name in CONFIG_FILES] if args.config_dir else default_config_files()
    return tuple(Path(p).resolve() for p in (*base, *args.params_file))


def _bags(args: argparse.Namespace, presets: list[str]) -> tuple[dict[str, Path], Path | None]:
    """Bag directory per preset, and the run directory the node logs go into (None: temporary logs)."""
    if args.bag is not None:
        if len(presets) == 1:
            return {presets[0]: args.bag}, None
        return {preset: args.bag / preset for preset in presets}, None
    run_dir = default_run_dir(args.scenario, args.controller)
    return {preset: run_dir / preset for preset in presets}, run_dir


def _timing_line(outcome: RunOutcome) -> str:
    report = outcome.plant_report
    startup = f", start-up {outcome.startup_s:.2f} s" if outcome.startup_s is not None else ""
    recorded = RECORDER_NODE in outcome.spec.nodes
    bag = f"bag {outcome.spec.bag}" if recorded else f"no bag (--no-node {RECORDER_NODE})"
    line = (
        f"{outcome.spec.controller}: {report.published} samples, {outcome.wall_s:.2f} s wall{startup} "
        f"({report.steps_per_s:.0f} steps/s in the loop), {bag}"
    )
    if outcome.placement:
        line += f"; {outcome.placement}"
    if report.jitter_us is not None:
        jitter, latency = report.jitter_us, report.latency_us
        line += f"; step-period jitter p50 {jitter['p50']:.0f} us p99 {jitter['p99']:.0f} us; "
        line += (
            f"sensor-to-command latency p50 {latency['p50']:.0f} us p99 {latency['p99']:.0f} us"
            if latency is not None
            else f"sensor-to-command latency not measured ({LATENCY_UNMEASURED})"
        )
        if report.scheduling:
            line += f"; plant: {report.scheduling}"
    return line


def _check_values(args: argparse.Namespace) -> None:
    """Refuse a value the nodes would refuse, before any process starts or any bag directory is made."""
    check_range("--seed", args.seed, SEED_RANGE)
    if args.duration is not None:
        check_range("--duration", args.duration, DURATION_RANGE_S, above_low=True, unit=" s")
    check_range("--step-timeout", args.step_timeout, TIMEOUT_RANGE_S, unit=" s")
    check_range("--connect-timeout", args.connect_timeout, TIMEOUT_RANGE_S, unit=" s")
    check_range("--real-time-factor", args.real_time_factor, REAL_TIME_FACTOR_RANGE)


def handle(args: argparse.Namespace) -> int:
    """Run every requested preset on the graph and print the metrics of each bag."""
    _check_values(args)
    # The fork server imports the nodes' modules while this process loads the configuration; it serves
    # every run of the command.
    server = start_fork_server() if args.node_start == "fork" and not args.compose else None
    try:
        return _run_all(args, server)
    finally:
        if server is not None:
            server.close()


def _run_all(args: argparse.Namespace, server: ForkServer | None) -> int:
    # The presets are designed by the controller node, or by the launcher after a run that failed early
    # (launcher._raise_design_error), not before every run.
    config = load_from_args(args, validate_controllers=False)
    config.scenario(args.scenario)
    external = "controller_node" in args.no_node
    if not external:  # a value the node refuses at start, refused before any process or directory
        from surge_sil.core.safety import check_safety_files  # numpy: after the fork server started

        check_safety_files(_config_files(args), "controller_node", "so the run would fail")
    if external and (reason := name_refused(args.controller_label, "--controller-label")):
        raise SurgeSilError(reason)
    presets = [args.controller_label] if external else list(presets_to_run(config, args.controller))
    bags, run_dir = _bags(args, presets)
    specs = [
        RunSpec(
            config=config,
            config_files=_config_files(args),
            scenario=args.scenario,
            controller=preset,
            bag=bags[preset],
            seed=args.seed,
            mode=args.mode,
            duration=args.duration,
            discretization=args.discretization,
            real_time_factor=args.real_time_factor,
            step_timeout=args.step_timeout,
            connect_timeout=args.connect_timeout,
            nodes=tuple(name for name in NODES if name not in args.no_node),
            log_dir=run_dir / "logs" / preset if run_dir is not None else None,
            cpu_affinity=args.cpu_affinity,
            node_start=args.node_start,
            outside_readers=Counter(args.wait_for_reader),
        )
        for preset in presets
    ]
    for spec in specs:  # refused before any directory is made or any run starts
        check_outside_readers(spec)
    for spec in specs:
        check_new_bag(spec.bag)
    results: dict[str, dict[str, Any]] = {args.scenario: {}}
    timing: dict[str, dict[str, Any]] = {}
    # The first run counts from this process's start (interpreter and imports included), the others
    # from the end of the run before.
    started = process_start_monotonic()
    for spec in specs:
        outcome = run(spec, compose=args.compose, started=started, fork_server=server)
        started = None
        results[args.scenario][spec.controller] = outcome.metrics
        timing[spec.controller] = outcome.timing()
        print(_timing_line(outcome), file=sys.stderr)
    window = config.scenario(args.scenario).window
    if args.duration is not None and args.duration < window and RECORDER_NODE not in args.no_node:
        print(
            f"surge-sil run: note: the metrics cover the {args.duration:g} s run, not the scenario's "
            f"{window:g} s window (--duration)",
            file=sys.stderr,
        )
    if args.format == "json":  # the timing of each run beside the metrics (a machine wants both)
        print(to_json({**results, TIMING_KEY: timing}))
    elif RECORDER_NODE in args.no_node:  # no bag, no metrics: an empty table would look like a failure
        print(f"surge-sil run: no metrics: nothing was recorded (--no-node {RECORDER_NODE})", file=sys.stderr)
    else:
        print(render_results(results, args.format))
    return ExitCode.OK
