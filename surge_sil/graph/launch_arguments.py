"""The arguments of launch/sil.launch.py, checked before any node starts (no ``launch`` import: CI tests it).

``run_spec_from_arguments`` turns the launch arguments into the RunSpec ``surge-sil run`` would build,
refusing every bad one in one line that names it; ``launch_parameters`` gives each node its parameters
from the package's one table (graph.launcher.node_parameters), as the one dict launch_ros writes to a
``/**`` section.
"""

from __future__ import annotations

import math
import re
import signal
import time
from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from surge_sil.core.config import load_config
from surge_sil.core.errors import UnknownNameError
from surge_sil.errors import SurgeSilError
from surge_sil.graph.launcher import (
    EXTERNAL_CONTROLLER,
    MODES,
    NODES,
    RunSpec,
    check_outside_readers,
    fastdds_profile,
    node_environment,
    node_parameters,
)
from surge_sil.interface import TOPIC_CLOCK
from surge_sil.interface.ranges import DURATION_RANGE_S, SEED_RANGE

__all__ = [
    "LAUNCH_ARGUMENTS",
    "LaunchArgument",
    "LaunchArgumentError",
    "default_bag",
    "error_lines",
    "exit_reason",
    "launch_environment",
    "launch_parameters",
    "run_spec_from_arguments",
]

#: Terminal colour codes (emulate_tty makes rcutils colour its lines), stripped from a quoted reason.
ANSI_ESCAPE = re.compile(r"\x1b\[[0-9;]*m")


@dataclass(frozen=True)
class LaunchArgument:
    """One ``name:=value`` of the launch file: its default (text, as launch has it) and meaning."""

    name: str
    default: str
    description: str
    choices: tuple[str, ...] | None = None


LAUNCH_ARGUMENTS = (
    LaunchArgument(
        "controller",
        "mrc",
        f"controller preset: a name in config/controllers.yaml, or '{EXTERNAL_CONTROLLER}' to start no "
        "controller_node and run your own (README 'Your own controller')",
    ),
    LaunchArgument(
        "controller_label",
        EXTERNAL_CONTROLLER,
        f"with controller:={EXTERNAL_CONTROLLER}: the name the bag's metadata gives your controller",
    ),
    LaunchArgument("scenario", "noise_wave", "scenario: a name in config/scenarios.yaml"),
    LaunchArgument("seed", "0", "seed of the sensor noise (and of an irregular sea): an integer >= 0"),
    LaunchArgument(
        "mode",
        "lockstep",
        f"lockstep: simulated time on {TOPIC_CLOCK}, deterministic; "
        "realtime: the plant steps on the wall clock",
        MODES,
    ),
    LaunchArgument("duration", "", "simulated time [s], > 0 (empty: the scenario's)"),
    LaunchArgument(
        "bag", "", "bag directory to create, must not exist (empty: surge_sil_YYYYMMDD_HHMMSS in the cwd)"
    ),
    LaunchArgument(
        "wait_for_reader",
        "",
        "topics, comma-separated, each once per reader of your own (ros2 topic echo, ros2 bag record) "
        f"that t = 0 waits for, so that it gets every sample from 0 (for {TOPIC_CLOCK} a reliable one); "
        "as surge-sil run --wait-for-reader",
    ),
)


class LaunchArgumentError(SurgeSilError):
    """One or more launch arguments are invalid; the message names each with what is wrong."""


def default_bag() -> Path:
    """The bag a launch without ``bag:=`` records: a new timestamped directory in the working directory."""
    return Path(time.strftime("surge_sil_%Y%m%d_%H%M%S"))


def _seed(text: str) -> int | str:
    """The seed, or what is wrong with it."""
    try:
        seed = int(text)
    except ValueError:
        return "not an integer"
    low, high = SEED_RANGE
    return seed if low <= seed <= high else f"must be an integer >= {low} (and < 2**63)"


def _duration(text: str) -> float | None | str:
    """The duration (None: the scenario's), or what is wrong with it."""
    if not text.strip():
        return None
    try:
        duration = float(text)
    except ValueError:
        return "not a number"
    low, high = DURATION_RANGE_S
    if not math.isfinite(duration) or not low < duration <= high:
        return f"must be a number of seconds > {low:g} and <= {high:g}"
    return duration


def run_spec_from_arguments(values: Mapping[str, str], config_files: Sequence[Path]) -> RunSpec:
    """The run the arguments ask for; LaunchArgumentError naming every bad argument (all in one line)."""
    given = {argument.name: values.get(argument.name, argument.default) for argument in LAUNCH_ARGUMENTS}
    config = load_config(config_files)  # a bad config file: its own one-line ConfigError
    problems = []
    controller = given["controller"]
    external = controller == EXTERNAL_CONTROLLER
    if external:
        controller = given["controller_label"].strip()
        if not controller:
            problems.append("controller_label:=: must not be empty")
    elif controller not in config.controllers:
        problems.append(
            f"controller:={controller}: unknown controller; valid: "
            + ", ".join([*config.controllers, EXTERNAL_CONTROLLER])
        )
    try:
        config.scenario(given["scenario"])
    except UnknownNameError as error:
        problems.append(f"scenario:={given['scenario']}: {error}")
    seed = _seed(given["seed"])
    if isinstance(seed, str):
        problems.append(f"seed:={given['seed']}: {seed}")
    if given["mode"] not in MODES:
        problems.append(f"mode:={given['mode']}: valid: {', '.join(MODES)}")
    duration = _duration(given["duration"])
    if isinstance(duration, str):
        problems.append(f"duration:={given['duration']}: {duration}")
    bag = Path(given["bag"]) if given["bag"].strip() else default_bag()
    if bag.exists():
        problems.append(f"bag:={bag}: exists already (a run never overwrites a bag; choose a new directory)")
    if problems:
        raise LaunchArgumentError("invalid launch arguments: " + "; ".join(problems))
    spec = RunSpec(
        config=config,
        config_files=tuple(config_files),
        scenario=given["scenario"],
        controller=controller,
        bag=bag,
        seed=int(seed),
        mode=given["mode"],
        duration=duration if isinstance(duration, float) else None,
        nodes=tuple(name for name in NODES if not (external and name == "controller_node")),
        outside_readers=Counter(
            topic.strip() for topic in given["wait_for_reader"].split(",") if topic.strip()
        ),
    )
    try:
        check_outside_readers(spec)
    except SurgeSilError as error:
        raise LaunchArgumentError(
            f"invalid launch arguments: wait_for_reader:={given['wait_for_reader']}: {error}"
        ) from None
    return spec


def launch_parameters(spec: RunSpec) -> dict[str, dict[str, Any]]:
    """Each node's run parameters from the one table: the sections for every node, then its own."""
    sections = node_parameters(spec, report_file=None)
    shared: dict[str, Any] = {}
    for key, section in sections.items():
        if key not in NODES:  # a wildcard section: applies to every node
            shared.update(section)
    return {name: {**shared, **sections[name]} for name in spec.nodes}


def launch_environment(environ: Mapping[str, str], config_dir: Path) -> dict[str, str]:
    """The variables the launch adds to its nodes' environment, as ``surge-sil run`` gives its nodes.

    That is the package's Fast DDS profile (50 ms writer heartbeats, 250 ms participant announcements),
    unless the user has set a profile or another RMW, and unbuffered output; nothing else changes.
    """
    env = node_environment(environ, fastdds_profile(config_dir))
    return {name: value for name, value in env.items() if environ.get(name) != value}


def error_lines(text: str) -> list[str]:
    """The lines of a node's stderr output that report an error (colour codes stripped)."""
    lines = ANSI_ESCAPE.sub("", text).splitlines()
    return [line.strip() for line in lines if "error" in line.lower() or "[FATAL]" in line]


def exit_reason(returncode: int, error_line: str | None) -> str:
    """Why a node ended non-zero: its last error line on stderr, else the signal that killed it."""
    if error_line:
        return error_line
    if returncode < 0:
        try:
            return f"killed by {signal.Signals(-returncode).name}"
        except ValueError:
            return f"killed by signal {-returncode}"
    return "no error line on stderr"
