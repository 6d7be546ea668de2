"""``surge-sil replay BAG``: play a bag into the graph, or run its recorded inputs through a controller."""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
from pathlib import Path

from surge_sil.bags.reader import open_bag_with_notes
from surge_sil.cli.arguments import add_format_argument, changed_options
from surge_sil.errors import ExitCode, exit_code_epilog
from surge_sil.interface import TOPIC_CLOCK
from surge_sil.interface.ranges import out_of_range
from surge_sil.nodes.playback import DEFAULT_DELAY_S, PlaybackOptions, ReplayError

#: How long the regression waits for the controller's answer to a sample, by default [s].
TIMEOUT_S = 10.0
#: The codes ``surge-sil replay`` can end with.
EXIT_CODES = (
    ExitCode.OK,
    ExitCode.CHECK_FAILED,
    ExitCode.USAGE,
    ExitCode.NOT_A_BAG,
    ExitCode.EMPTY,
    ExitCode.MISSING_TOPIC,
    ExitCode.OUTPUT_EXISTS,
    ExitCode.GRAPH_FAILED,
    ExitCode.CORRUPT_BAG,
    ExitCode.INTERRUPTED,
)


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``replay`` subcommand."""
    parser = subparsers.add_parser(
        "replay",
        help="play a bag with its recorded timing, or replay it through a controller (regression)",
        description="Publish a bag's messages (serialized payloads unchanged) on their topics with the "
        "recorded timing, like `ros2 bag play`. With --controller P --bag OUT: feed the recorded measured "
        "speed and reference through controller_node P in lockstep on bag time, record its commands to OUT "
        "and report max |du| against the commands recorded in BAG.",
        epilog=exit_code_epilog(EXIT_CODES),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("bag", metavar="BAG", type=Path, help="rosbag2 directory or .mcap file")
    parser.add_argument("--rate", type=float, default=1.0, help="playback speed factor (default 1)")
    parser.add_argument("--loop", action="store_true", help="play again from the start, until interrupted")
    parser.add_argument(
        "--start-offset", type=float, default=0.0, metavar="T", help="start T seconds into the bag"
    )
    parser.add_argument("--topics", nargs="+", default=(), metavar="TOPIC", help="play only these topics")
    parser.add_argument(
        "--remap",
        action="append",
        default=[],
        metavar="OLD:=NEW",
        help="publish topic OLD as NEW (repeatable)",
    )
    parser.add_argument("--clock", action="store_true", help=f"publish {TOPIC_CLOCK} from bag time")
    parser.add_argument(
        "--delay",
        type=float,
        default=DEFAULT_DELAY_S,
        metavar="T",
        help=f"wait up to T seconds for each played topic to have a subscriber (default {DEFAULT_DELAY_S:g})",
    )
    regression = parser.add_argument_group("controller-in-the-loop regression")
    regression.add_argument(
        "--controller",
        metavar="PRESET",
        help="run the bag's measured speed and reference through this controller preset",
    )
    regression.add_argument(
        "--bag",
        dest="out",
        type=Path,
        metavar="OUT",
        help="bag to record the controller's commands into (must not exist)",
    )
    regression.add_argument(
        "--discretization",
        choices=("tustin", "zoh", "matched"),
        help="controller discretisation (default: the bag's recorded one, else tustin)",
    )
    regression.add_argument("--tolerance", type=float, metavar="DU", help="exit 1 if max |du| exceeds DU [N]")
    regression.add_argument(
        "--timeout",
        type=float,
        default=TIMEOUT_S,
        metavar="S",
        help="give up if the controller does not answer a sample within S seconds",
    )
    regression.add_argument(
        "--config",
        action="append",
        type=Path,
        default=None,
        metavar="FILE",
        help="parameter file(s) for the controller node (default: the package config)",
    )
    add_format_argument(parser)
    parser.set_defaults(func=run_replay)


def _ros_arguments(remaps: list[str]) -> list[str]:
    arguments = ["--ros-args"]
    for remap in remaps:
        old, separator, new = remap.partition(":=")
        if not separator or not old or not new:
            raise ReplayError(f"--remap takes OLD:=NEW, got '{remap}'")
        arguments += ["-r", f"{old}:={new}"]
    return arguments if len(arguments) > 1 else []


#: Options of plain playback (against their defaults) and of the regression: each refused in the other mode.
PLAYBACK_DEFAULTS = {
    **{field.name: field.default for field in dataclasses.fields(PlaybackOptions)},
    "remap": [],
    "delay": DEFAULT_DELAY_S,
}
REGRESSION_DEFAULTS = {"discretization": None, "tolerance": None, "timeout": TIMEOUT_S, "config": None}


def run_replay(args: argparse.Namespace) -> int:
    """Handler of ``surge-sil replay``."""
    if args.controller or args.out:
        if not (args.controller and args.out):
            raise ReplayError("the regression needs both --controller PRESET and --bag OUT")
        if given := changed_options(args, PLAYBACK_DEFAULTS):
            raise ReplayError(
                f"{', '.join(given)}: playback options; the regression (--controller) feeds every recorded "
                "sample in turn on bag time"
            )
        from surge_sil.replay.regression import run_regression

        return run_regression(args)
    if given := changed_options(args, REGRESSION_DEFAULTS):
        raise ReplayError(f"{', '.join(given)}: options of the regression; add --controller PRESET --bag OUT")
    if reason := out_of_range("--delay", args.delay, (0.0, math.inf), unit=" s"):
        raise ReplayError(reason)
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    from surge_sil.nodes._rclpy_compat import rcl_error, rcl_message
    from surge_sil.nodes.replay_node import ReplayNode
    from surge_sil.nodes.spinning import stop_requests

    bag, notes = open_bag_with_notes(args.bag)
    for note in notes:
        print(f"surge-sil replay: warning: {note}", file=sys.stderr)
    options = PlaybackOptions(args.rate, args.loop, args.start_offset, tuple(args.topics), args.clock)
    bag.refuse_mixed_types(options.validate(bag))  # before any node: such a topic is never published
    with stop_requests() as stops:  # the loop stops before its next publish; then the context ends
        context = rclpy.Context()
        try:
            rclpy.init(
                args=["surge-sil-replay", *_ros_arguments(args.remap)],
                context=context,
                signal_handler_options=SignalHandlerOptions.NO,
            )
        except rcl_error() as error:  # a remap rule rcl cannot parse (e.g. a name with '//' or a space)
            raise ReplayError(f"--remap: {rcl_message(error)}") from None
        node = None
        try:
            node = ReplayNode(bag, options, delay=args.delay, context=context)
            sent = node.play(lambda: stops.count > 0)
        finally:
            if node is not None:
                node.destroy_node()
            rclpy.try_shutdown(context=context)
    if stops.count:
        raise KeyboardInterrupt  # "interrupted", exit 130, as for every command
    print(f"replayed {sent} messages from {bag.path}", file=sys.stderr)
    return ExitCode.OK
