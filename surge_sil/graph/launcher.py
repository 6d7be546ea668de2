"""Run one scenario × preset on the node graph and return the metrics of the bag it recorded.

Every node gets the same parameter files as the offline tools (plant, scenarios, controllers, plus any
extra preset file) and one generated ``run.yaml`` with a section per node (seed, mode, expected readers,
bag path, run metadata). ``run_processes`` starts each node as its own OS process; ``run_composed``
builds the very same node classes in this process on one spin loop (what a component container does).
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import sys
import tempfile
import threading
import time
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any

import surge_sil
from surge_sil._interrupts import held_interrupts, later_interrupts_held
from surge_sil.core.config import SilConfig, default_config_dir
from surge_sil.core.errors import ConfigError, UnknownNameError
from surge_sil.core.safe_yaml import dump_parameter_yaml
from surge_sil.errors import SurgeSilError
from surge_sil.graph.errors import BagExistsError, GraphError
from surge_sil.graph.placement import LoopClaim, claim_loop_cpu, held_cpus, side_cpus
from surge_sil.graph.processes import (
    STOP_NOTICE,
    ForkServer,
    ProcessGroup,
    alive,
    group_members,
    node_command,
)
from surge_sil.graph.supervisor import EXIT_AFTER_RUN_S, Ending, LocalNodes, ProcessNodes, RunRoles, supervise
from surge_sil.interface import (
    TOPIC_CLOCK,
    TOPIC_DISTURBANCE,
    TOPIC_LOCKSTEP_TICKS,
    TOPIC_MEASURED_SPEED,
    TOPIC_REFERENCE,
    TOPIC_THRUST_CMD,
    TOPIC_TRUE_SPEED,
    TOPICS,
    message_module,
    readers_of,
)
from surge_sil.interface.ranges import READER_STALL_S
from surge_sil.interface.report import PlantReport
from surge_sil.nodes.registry import node_entry
from surge_sil.paths import creation_refused

if TYPE_CHECKING:  # the analyzer is imported once a run is under way (``_import_analyzer``), not here
    from surge_sil.analysis.analyzer import Run

MODES = ("lockstep", "realtime")
#: Wall seconds the plant waits for a step's command/disturbance, and every node for the graph to connect.
STEP_TIMEOUT_S = 5.0
CONNECT_TIMEOUT_S = 20.0
#: The graph's nodes in start order: those the fork server forks itself first, then the recorder, which its
#: twin forks once it has imported the recorder's module (a request waits for its answer, so the recorder
#: before them held the others up). Order does not matter otherwise: the plant waits until every reader,
#: the recorder's included, is matched.
NODES = ("plant_node", "controller_node", "sensor_node", "reference_node", "wave_node", "recorder_node")
#: The node that records the run's bag (the metrics come from it): without it a run has neither.
RECORDER_NODE = NODES[-1]
SOURCES = ("controller_node", "sensor_node", "reference_node", "wave_node")
#: The nodes every step passes through (plant -> sensor -> controller -> plant), in both modes.
LOOP_NODES = ("plant_node", "sensor_node", "controller_node")
#: ``auto``: once a lockstep run starts, the loop's nodes share one CPU claimed for the run, the other
#: nodes get the CPUs no run holds, else the loop's (graph/placement.py), and every node runs SCHED_BATCH
#: (real time keeps the OS's placement: its step-period jitter p50 was ~50 % higher pinned); ``off``.
CPU_AFFINITIES = ("auto", "off")
#: How often a placed run looks whether other runs took or left CPUs, to move its other nodes [s].
FOLLOW_S = 0.2
#: Topics a lockstep bag must hold exactly N samples of (what the metrics are computed from).
LOCKSTEP_COUNTED = (TOPIC_TRUE_SPEED, TOPIC_THRUST_CMD)
#: Samples the wave and reference nodes publish ahead of the latest tick in lockstep (2 s at 200 Hz): their
#: values depend on t_k only, and the plant and controller buffer by stamp, so the loop stops waiting on
#: them; the controller is told, so that early references never look like time passing to its watchdog.
LOCKSTEP_LOOKAHEAD = 400
#: In lockstep the plant ticks the package's sources every this many samples on TOPIC_LOCKSTEP_TICKS
#: instead of their reading every /clock message, which spares the plant two deliveries a step and each
#: source a wake-up a step (noise_wave 50 s, five interleaved pairs on the idle machine, 2026-12-17:
#: median 2647 -> 2989 steps/s). A tick moves a source on by this many samples in one burst, well inside
#: the 512 messages of a Fast DDS shared-memory port (a full port drops what is pushed to it); half the
#: lookahead, so a tick's worth of samples is always out before the consumer needs it.
LOCKSTEP_TICK_PERIOD = 200
#: The sources that tick (the clock readers of the topic table: wave and reference).
TICKED_SOURCES = next(topic.readers for topic in TOPICS if topic.name == TOPIC_CLOCK)
#: How multi-process runs start the package's nodes: ``fork`` (default) forks each from one fork server that
#: has imported numpy, rclpy and the node modules once (graph/forkserver.py); ``exec`` starts each node's
#: installed executable, importing everything anew. External executables (``RunSpec.executables``) are
#: always started as they are. Either way every node is its own OS process in the run's process group.
NODE_STARTS = ("fork", "exec")
#: Modules the fork server imports before it forks its twin (what every node needs). Not scipy.linalg
#: (~0.25 s of CPU): plant and controller take their sampled systems from core.sampled_cache, and only a
#: miss (a system sampled for the first time on this machine) imports it, in that node.
FORK_SERVER_SHARED = ("numpy", "rclpy", "surge_sil.nodes.base")
#: Nodes the fork server's twin imports and forks, in parallel with the server's own imports and forks.
#: Only the recorder since the server lost scipy.linalg: the other five modules are light, and the
#: recorder's imports (rosbags' rosbag2 writer, ~0.16 s of CPU) are the heaviest, so it starts as soon as
#: the twin can while the server's five are built (nominal 10 s, ten interleaved pairs, 2026-12-17:
#: start-up median 0.902 -> 0.786 s). The twin no longer imports rosbags' Jazzy typestore (~0.2 s): the
#: recorder's schemas come from the disk cache (bags.schemas), and only a miss builds the store, in the
#: recorder (nominal 10 s, ten interleaved pairs, 2026-12-17: start-up median 1.589 -> 1.442 s).
FORK_TWIN_NODES = (RECORDER_NODE,)
#: Caches the fork server fills once for all its nodes and runs (``module:function``): the entry-point
#: scan for plug-in laws (~50 ms of CPU in a controller with 150 installed distributions). With the twin's
#: message modules and numpy.random imported in the server, the six nodes' builds took 437 ms of CPU
#: instead of 518 (medians of three, forked as the server forks them, 2026-12-17); the server pays its
#: part once per command, so a campaign or ``--controller all`` saves it on every run after the first.
FORK_SERVER_WARM = ("surge_sil.core.laws:plugin_entries",)
#: Fast DDS profile (in the package's config/) the node processes get: 50 ms writer heartbeats, see the file.
FASTDDS_PROFILE = "fastdds_sil.xml"
#: Environment variables through which Fast DDS 2.x (Jazzy) and 3.x read a profile file.
FASTDDS_PROFILE_VARIABLES = ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE")
#: Default label of a controller this package did not start (a graph without controller_node), and the
#: ``law`` its bag records in place of a preset's parameters.
EXTERNAL_CONTROLLER = "external"


@dataclass(frozen=True)
class RunSpec:
    """What to run: one scenario with one preset, and how.

    Without controller_node in ``nodes`` the controller is external and ``controller`` is its label.
    """

    config: SilConfig
    config_files: tuple[Path, ...]
    scenario: str
    controller: str
    bag: Path
    seed: int = 0
    mode: str = "lockstep"
    duration: float | None = None
    discretization: str = "tustin"
    real_time_factor: float = 0.0
    step_timeout: float = STEP_TIMEOUT_S
    connect_timeout: float = CONNECT_TIMEOUT_S
    nodes: tuple[str, ...] = NODES
    log_dir: Path | None = None
    cpu_affinity: str = "auto"
    node_start: str = "fork"
    #: Node name -> command started in its place, with the same ``--ros-args`` (e.g. a user's own
    #: controller as ``controller_node``); multi-process runs only.
    executables: Mapping[str, Sequence[str]] = field(default_factory=dict)
    #: Topic -> readers outside the graph (``ros2 topic echo``, ``ros2 bag record``) its publisher waits for
    #: too before t = 0, so that they get sample 0 on (``surge-sil run --wait-for-reader``).
    outside_readers: Mapping[str, int] = field(default_factory=dict)

    @property
    def external_controller(self) -> bool:
        """Whether a controller this package did not start drives the plant (no controller_node)."""
        return "controller_node" not in self.nodes

    def foreign(self, name: str) -> bool:
        """Whether node ``name`` is not this package's here: left out, or a user's command in its place."""
        return name not in self.nodes or name in self.executables

    @property
    def samples(self) -> int:
        """N = round(T/dt) + 1."""
        duration = (
            self.duration if self.duration is not None else self.config.scenario(self.scenario).duration
        )
        return round(duration / self.config.plant.dt) + 1


@dataclass
class RunOutcome:
    """Result of one run: metrics of the recorded bag, the plant's summary, timing and the process group.

    ``wall_s`` and ``startup_s`` count from the run's start (``run``'s ``started``): the whole run, and
    until t = 0 (None when the plant never reported it).
    """

    spec: RunSpec
    metrics: dict[str, float]
    plant_report: PlantReport
    wall_s: float
    pids: list[int] = field(default_factory=list)
    pgid: int | None = None
    placement: str = ""
    startup_s: float | None = None
    #: The analysed bag the metrics come from (None without a recorder), for a caller that needs its signals.
    analysis: Run | None = field(default=None, repr=False)

    def timing(self) -> dict[str, Any]:
        """The run's timing as plain numbers (what ``surge-sil run --format json`` prints under "timing")."""
        return {
            "samples": self.plant_report.published,
            "wall_s": self.wall_s,
            "startup_s": self.startup_s,
            "t0_monotonic_s": self.plant_report.t0_monotonic_s,
            "loop_s": self.plant_report.wall_s,
            "steps_per_s": self.plant_report.steps_per_s,
        }


def expected_readers(spec: RunSpec) -> dict[str, int]:
    """Matched readers each topic waits for before its publisher goes on (interface.TOPICS' readers).

    Every node of the graph is expected (a missing one is named by the plant's connection timeout);
    the recorder only when the run records.
    """
    graph = [name for name in NODES if name != RECORDER_NODE or RECORDER_NODE in spec.nodes]
    check_outside_readers(spec)
    outside = spec.outside_readers
    return {topic.name: readers_of(topic.name, graph) + outside.get(topic.name, 0) for topic in TOPICS}


def check_outside_readers(spec: RunSpec) -> None:
    """Refuse an outside reader the run cannot wait for: on no topic of the graph, or a count below 0.

    Only a node of this package can wait for one: not a topic of a node the run leaves out or replaces.
    """
    publishers = {topic.name: topic.publisher for topic in TOPICS}
    for topic, count in spec.outside_readers.items():
        if topic not in publishers:
            raise UnknownNameError("topic", topic, list(publishers))
        if spec.foreign(publishers[topic]):
            raise SurgeSilError(
                f"cannot wait for a reader of {topic}: its publisher {publishers[topic]} is not this "
                "package's in this run"
            )
        if not isinstance(count, int) or count < 0:
            raise SurgeSilError(f"readers of {topic} to wait for must be a count >= 0, got {count!r}")


def node_parameters(spec: RunSpec, report_file: Path | None) -> dict[str, dict[str, Any]]:
    """Parameters of a run on top of the config files: ``**`` (every node) and one section per node.

    The one table of the graph's wiring: ``surge-sil run`` writes it to run.yaml, launch/sil.launch.py
    passes it to its nodes. Without ``report_file`` the plant writes no report.
    """
    readers = expected_readers(spec)
    scenario = spec.config.scenario(spec.scenario)
    if spec.external_controller:  # no preset: the bag records the user's label and no parameters
        controller_params = {"law": EXTERNAL_CONTROLLER}
    else:
        preset = spec.config.controller(spec.controller)
        controller_params = {"law": preset.law, **preset.params}
    shared = {
        "use_sim_time": True,
        "scenario": spec.scenario,
        "controller_names": list(spec.config.controllers),
        "scenario_names": list(spec.config.scenarios),
    }
    lookahead = LOCKSTEP_LOOKAHEAD if spec.mode == "lockstep" else 0
    # In lockstep this package's sources keep their lookahead by the plant's sparse ticks, not /clock (a
    # user's command in a source's place reads /clock as any node does).
    ticked = [name for name in TICKED_SOURCES if lookahead and not spec.foreign(name)]
    plant: dict[str, Any] = {
        "mode": spec.mode,
        "step_timeout": float(spec.step_timeout),
        "connect_timeout": float(spec.connect_timeout),
        "real_time_factor": float(spec.real_time_factor),
        "expected_subscribers": readers[TOPIC_TRUE_SPEED],
        "expected_clock_subscribers": readers[TOPIC_CLOCK] - len(ticked),
        "tick_period": LOCKSTEP_TICK_PERIOD if ticked else 0,
        "expected_tick_subscribers": len(ticked),
    }
    if report_file is not None:
        plant["report_file"] = str(report_file)
    # In lockstep our sources, sensor and controller end by themselves once they have published the last
    # sample, so no signal cuts short a reader still taking the tail (a plot, `ros2 bag record`).
    ending = self_ending_nodes(spec)
    last = {name: spec.samples - 1 if name in ending else -1 for name in SOURCES}
    source = {"lookahead": lookahead}
    tick_topic = {name: TOPIC_LOCKSTEP_TICKS if name in ticked else TOPIC_CLOCK for name in TICKED_SOURCES}
    if spec.duration is not None:
        plant["duration"] = source["duration"] = float(spec.duration)
    window = min(scenario.window, (spec.samples - 1) * spec.config.plant.dt)
    # A writer this package does not run (a node left out, or a user's command in its place) waits for no
    # reader, so in lockstep the recorder holds t = 0 (through its /clock reader) until it hears them all.
    foreign = any(spec.foreign(t.publisher) for t in TOPICS)
    recorder = {
        "bag_path": str(spec.bag.resolve()),
        "expected_samples": spec.samples if spec.mode == "lockstep" else 0,
        "wait_for_publishers": spec.mode == "lockstep" and foreign,
        "scenario": spec.scenario,
        "controller": spec.controller,
        "controller_params": json.dumps(controller_params),
        "seed": str(spec.seed),
        "dt": spec.config.plant.dt,
        "mode": spec.mode,
        "discretization": spec.discretization,
        "reference": repr(scenario.reference),
        "window": repr(window),
        "version": surge_sil.__version__,
    }
    sections = {
        "plant_node": plant,
        "wave_node": {
            "seed": spec.seed,
            **source,
            "tick_topic": tick_topic["wave_node"],
            "exit_after_sample": last["wave_node"],
            "expected_subscribers": readers[TOPIC_DISTURBANCE],
        },
        "sensor_node": {
            "seed": spec.seed,
            "expected_subscribers": readers[TOPIC_MEASURED_SPEED],
            "exit_after_sample": last["sensor_node"],
        },
        "reference_node": {
            **source,
            "tick_topic": tick_topic["reference_node"],
            "exit_after_sample": last["reference_node"],
            "expected_subscribers": readers[TOPIC_REFERENCE],
            # a controller of the user's holds the latest reference: r_0 must be there before t = 0 (ours
            # takes r_k by stamp and waits for it)
            "start_when_acked": lookahead > 0 and spec.foreign("controller_node"),
        },
        "controller_node": {
            "controller": spec.controller,
            "discretization": spec.discretization,
            "expected_subscribers": readers[TOPIC_THRUST_CMD],
            "reference_lookahead": lookahead,
            "exit_after_sample": last["controller_node"],
        },
        RECORDER_NODE: recorder,
    }
    return {"**": shared, **{name: sections[name] for name in spec.nodes}}


def write_run_parameters(spec: RunSpec, directory: Path) -> tuple[list[str], Path]:
    """Write ``run.yaml`` into ``directory``; return the ``--ros-args`` of every node and the report path."""
    report_file = directory.resolve() / "plant_report.json"
    sections = node_parameters(spec, report_file)
    run_file = directory / "run.yaml"
    run_file.write_text(
        dump_parameter_yaml(
            {f"/{name}": {"ros__parameters": params} for name, params in sections.items()}, sort_keys=False
        )
    )
    args = ["--ros-args"]
    for path in (*spec.config_files, run_file):
        args += ["--params-file", str(path)]
    return args, report_file


def check_new_bag(bag: Path) -> None:
    """Refuse to overwrite, and a bag that could not be created: its parent is created and tried first."""
    if bag.exists():
        raise BagExistsError(
            str(bag), f"{bag}: already exists; runs never overwrite a bag, choose another --bag"
        )
    refused = creation_refused(bag.parent)
    if refused is not None:
        raise SurgeSilError(f"{bag}: {refused}")


def default_run_dir(scenario: str, controller: str, root: Path = Path("runs")) -> Path:
    """A new ``runs/<timestamp>_<scenario>_<controller>`` directory name (suffixed if taken)."""
    stem = f"{datetime.now().strftime('%Y%m%d-%H%M%S')}_{scenario}_{controller}"
    candidate, index = root / stem, 1
    while candidate.exists():
        candidate, index = root / f"{stem}-{index}", index + 1
    return candidate


def bag_analysis(spec: RunSpec) -> Run:
    """The recorded bag analysed by the analyzer's own rules (its one window rule): signals and metrics."""
    from surge_sil.analysis.analyzer import AnalysisOptions, analyze_bag
    from surge_sil.bags.reader import open_bag

    if spec.mode == "lockstep":
        topics = open_bag(spec.bag).topics
        counts = {topic: topics[topic].count if topic in topics else 0 for topic in LOCKSTEP_COUNTED}
        if any(count != spec.samples for count in counts.values()):
            found = " and ".join(f"{count} on {topic}" for topic, count in counts.items())
            raise GraphError(f"{spec.bag}: expected {spec.samples} samples, the bag has {found}")
    # Real time: a sample the controller skipped is held by the plant, so its command is held here too.
    options = AnalysisOptions() if spec.mode == "lockstep" else AnalysisOptions(gaps="hold")
    return analyze_bag(spec.bag, options)


def _import_analyzer() -> None:
    """Import what ``bag_analysis`` needs (a failure is left to ``bag_analysis`` itself)."""
    with contextlib.suppress(Exception):
        import surge_sil.analysis.analyzer  # noqa: F401


def _read_report(path: Path) -> PlantReport:
    return PlantReport.read(path) or PlantReport(status="failed", mode="", samples=0, reason="no report")


def _logs(spec: RunSpec) -> tuple[Path, bool]:
    """(log directory, whether it is temporary and may be removed after a successful run)."""
    if spec.log_dir is not None:
        spec.log_dir.mkdir(parents=True, exist_ok=True)
        return spec.log_dir, False
    return Path(tempfile.mkdtemp(prefix="surge_sil_run_")), True


def node_environment(base: Mapping[str, str], profile: Path | None) -> dict[str, str]:
    """Environment of the node processes: ``base`` plus unbuffered output and the Fast DDS ``profile``.

    The profile is only added for rmw_fastrtps_cpp (the default RMW) and never over a profile the user
    has set; discovery range and domain are left exactly as they are in ``base``.
    """
    env = dict(base, PYTHONUNBUFFERED="1")
    fastrtps = env.get("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp") == "rmw_fastrtps_cpp"
    if profile is not None and fastrtps and not any(env.get(name) for name in FASTDDS_PROFILE_VARIABLES):
        env[FASTDDS_PROFILE_VARIABLES[0]] = str(profile)
    return env


def fastdds_profile(config_dir: Path | None = None) -> Path | None:
    """The package's Fast DDS profile for the graph, in ``config_dir`` (default: the package's config).

    None when the config directory lacks it.
    """
    try:
        profile = (config_dir or default_config_dir()) / FASTDDS_PROFILE
    except ConfigError:
        return None
    return profile if profile.is_file() else None


class _LoopPlacement:
    """A lockstep run's CPU placement from t = 0: its loop CPU claimed, its other nodes where no run is.

    Every node also runs SCHED_BATCH from then on: a lockstep step is a chain of wake-ups, and a woken
    node that preempted the one that woke it (the OS's default) cost context switches mid-publish.

    ``follow`` (at every supervisor poll, acting every ``FOLLOW_S``) moves the other nodes when another
    run claims their CPU (onto the loop's CPU when none is left) and back when it is free again.
    """

    def __init__(self, group: ProcessGroup) -> None:
        self.group = group
        self.claim: LoopClaim | None = None
        self.line = "CPU placement pending"
        self.scheduling = "OS scheduling"
        self.moves = 0
        self._allowed = os.sched_getaffinity(0)
        self._next_follow = 0.0

    def start(self) -> None:
        """Make the running nodes SCHED_BATCH, claim a loop CPU, move them; ``summary`` says what was done."""
        try:
            self.group.set_batch_scheduling(self.group.nodes)
            self.scheduling = "SCHED_BATCH"
        except OSError as error:
            self.scheduling = f"SCHED_BATCH refused ({error.strerror})"
        if len(self._allowed) < 2:
            self.line = "one CPU: no placement"
            return
        try:
            claim = claim_loop_cpu(self._allowed)
        except OSError as error:
            self.line = f"CPU placement skipped ({error.filename}: {error.strerror})"
            return
        if claim is None:
            self.line = "every CPU holds another run's loop: placement left to the OS"
            return
        try:
            self.group.set_affinity(LOOP_NODES, {claim.loop})
            self.group.set_affinity(self._side_nodes(), claim.side)
        except OSError as error:
            claim.release()
            self.line = f"CPU placement refused ({error.strerror}): left to the OS"
            return
        self.claim = claim
        self.line = f"loop on CPU {claim.loop}, other nodes on CPU {_cpus(claim.side)}"
        self._next_follow = time.monotonic() + FOLLOW_S

    def follow(self) -> None:
        """Move the other nodes if other runs' claims changed which CPUs are free (every ``FOLLOW_S``)."""
        if self.claim is None or time.monotonic() < self._next_follow:
            return
        self._next_follow = time.monotonic() + FOLLOW_S
        side = side_cpus(self._allowed, held_cpus(self._allowed), self.claim.loop)
        if side == self.claim.side:
            return
        try:
            self.group.set_affinity(self._side_nodes(), side)
        except OSError:
            return  # a node that just exited; the next look tries again
        self.claim.side = side
        self.moves += 1

    def summary(self) -> str:
        """``line``, with how often the other nodes moved and where they ended, and the scheduling."""
        if not self.moves or self.claim is None:
            return f"{self.line}; {self.scheduling}"
        moved = f"moved {self.moves}x as other runs came and went; at the end CPU {_cpus(self.claim.side)}"
        return f"{self.line} ({moved}); {self.scheduling}"

    def release(self) -> None:
        """Give the loop CPU back."""
        if self.claim is not None:
            self.claim.release()

    def _side_nodes(self) -> list[str]:
        return [name for name in self.group.nodes if name not in LOOP_NODES]


def _cpus(cpus: set[int]) -> str:
    return ",".join(str(cpu) for cpu in sorted(cpus))


def _outcome(
    spec: RunSpec, analysis: Run | None, report: PlantReport, started: float, **more: Any
) -> RunOutcome:
    """The outcome of a run that started at monotonic time ``started`` and is over now."""
    t0 = report.t0_monotonic_s
    startup = t0 - started if t0 is not None else None
    metrics = analysis.metrics if analysis is not None else {}
    wall = time.monotonic() - started
    return RunOutcome(spec, metrics, report, wall, startup_s=startup, analysis=analysis, **more)


def start_fork_server(nodes: Sequence[str] = NODES) -> ForkServer | None:
    """A fork server for ``nodes`` with the nodes' environment (None where fork servers cannot work).

    Start it early (it imports while the caller loads its configuration) and hand it to every run.
    """
    own = [node_entry(name).module for name in nodes if name not in FORK_TWIN_NODES]
    twin = [node_entry(name).module for name in nodes if name in FORK_TWIN_NODES]
    if twin:  # and the recorder's message types, which it would import (with their type support) when built
        twin += sorted({message_module(topic.msgtype) for topic in TOPICS})
    return ForkServer.start(
        own,
        node_environment(os.environ, fastdds_profile()),
        shared=FORK_SERVER_SHARED,
        twin=twin,
        warm=FORK_SERVER_WARM,
    )


def run_processes(
    spec: RunSpec, started: float | None = None, fork_server: ForkServer | None = None
) -> RunOutcome:
    """Run the graph with one OS process per node; raise GraphError naming the node/topic that failed.

    ``started``: the monotonic time the run's wall time and start-up count from (default: now).
    ``fork_server``: the server to fork the nodes from (``node_start`` fork; default: one for this run).
    """
    if spec.cpu_affinity not in CPU_AFFINITIES:
        raise GraphError(f"unknown CPU affinity '{spec.cpu_affinity}'; valid: {', '.join(CPU_AFFINITIES)}")
    if spec.node_start not in NODE_STARTS:
        raise GraphError(f"unknown node start '{spec.node_start}'; valid: {', '.join(NODE_STARTS)}")
    check_new_bag(spec.bag)
    started = time.monotonic() if started is None else started
    log_dir, temporary = _logs(spec)
    ros_args, report_file = write_run_parameters(spec, log_dir)
    group = ProcessGroup(log_dir)
    env = node_environment(os.environ, fastdds_profile())
    failure: str | None = None
    placed = _LoopPlacement(group) if spec.cpu_affinity == "auto" and spec.mode == "lockstep" else None

    def at_t0() -> None:
        if placed is not None:
            placed.start()
        if RECORDER_NODE in spec.nodes:  # the analyzer's imports (~0.08 s) while the nodes run, not after
            threading.Thread(target=_import_analyzer, name="surge-sil-analyzer", daemon=True).start()

    # a second Ctrl-C is held from the instant the first is raised, not only once close() holds it
    with later_interrupts_held(STOP_NOTICE):
        try:
            _start_nodes(spec, group, ros_args, env, fork_server)
            failure = supervise(
                ProcessNodes(group, report_file),
                _roles(spec),
                at_t0,
                lambda e: _plant_failure(e, report_file),
                placed.follow if placed else lambda: None,
                _tail_notice,
            )
        finally:
            pids = [node.process.pid for node in group.nodes.values()]
            group.close()
            if placed is not None:
                placed.release()
    if placed is not None:
        placement = placed.summary()
    else:
        placement = "CPU placement off" if spec.cpu_affinity == "off" else "real time: CPUs left to the OS"
    report = _read_report(report_file)
    if failure is not None:
        if not report.published:
            _raise_design_error(spec, log_dir if temporary else None)
        if temporary:
            failure += f" (node logs in {log_dir})"
        raise GraphError(failure)
    analysis = bag_analysis(spec) if RECORDER_NODE in spec.nodes else None
    if temporary:
        shutil.rmtree(log_dir, ignore_errors=True)
    return _outcome(spec, analysis, report, started, pids=pids, pgid=group.pgid, placement=placement)


def _start_nodes(
    spec: RunSpec, group: ProcessGroup, ros_args: list[str], env: dict[str, str], server: ForkServer | None
) -> None:
    """Start every node of ``spec``: forked from a fork server (``node_start`` fork) or from executables."""
    forked = [name for name in spec.nodes if name not in spec.executables and spec.node_start == "fork"]
    own = None
    if forked and (server is None or server.env != env):
        server = own = start_fork_server(forked)
    try:
        for name in spec.nodes:
            command = spec.executables.get(name) or node_command(name)
            if name in forked and server is not None:
                group.fork(name, node_entry(name).module, [*command, *ros_args], server)
            else:
                group.start(name, [*command, *ros_args], env=env)
    finally:
        if own is not None:
            own.close()


def self_ending_nodes(spec: RunSpec) -> tuple[str, ...]:
    """The sources that end by themselves after the last sample (``exit_after_sample``): ours, in lockstep."""
    return tuple(name for name in SOURCES if spec.mode == "lockstep" and not spec.foreign(name))


def _roles(spec: RunSpec) -> RunRoles:
    """The plant owns the loop; the recorder records; our sources end by themselves in lockstep."""
    return RunRoles(
        owner="plant_node",
        sources=SOURCES,
        recorder=RECORDER_NODE,
        lockstep=spec.mode == "lockstep",
        self_ending=self_ending_nodes(spec),
    )


def _tail_notice(names: list[str]) -> None:
    """Say why a complete run has not returned yet: its nodes wait for a reader outside the graph."""
    print(
        f"surge-sil: the run is complete; {', '.join(names)} {'waits' if len(names) == 1 else 'wait'} up "
        f"to {READER_STALL_S:g} s for a slow reader outside the graph to take the last samples (Ctrl-C "
        "stops the wait)",
        file=sys.stderr,
    )


def _raise_design_error(spec: RunSpec, log_dir: Path | None) -> None:
    """A run that failed before t = 0: if a preset cannot be designed, raise that as ``load_config`` would.

    The presets are designed here only after such a failure (the controller node designs them at its
    start and exits on a bad one): designing them before every run would put scipy.signal's ~1 s import
    in front of the nodes' start. The run's bag (created by this run; without a controller it holds at
    most sample 0 and the sources' lookahead) and its temporary logs are removed then.
    """
    from surge_sil.core.controllers import validate_designs  # scipy: only after a failure

    try:
        validate_designs(spec.config)
    except ConfigError:
        shutil.rmtree(spec.bag, ignore_errors=True)
        if log_dir is not None:
            shutil.rmtree(log_dir, ignore_errors=True)
        raise


def _plant_failure(ending: Ending | None, report_file: Path) -> str:
    """Why the plant ended badly: the reason in its report, else its last log line."""
    if ending is None:
        return f"plant_node did not exit within {EXIT_AFTER_RUN_S:g} s of the end of the run"
    report = PlantReport.read(report_file)
    return f"plant_node failed: {(report.reason if report is not None else '') or ending.reason}"


def leftover_processes(outcome: RunOutcome) -> list[int]:
    """PIDs of the run's processes still alive (there should be none once a run has returned)."""
    running = [pid for pid in outcome.pids if alive(pid)]
    if outcome.pgid is not None:
        running += [pid for pid in group_members(outcome.pgid) if pid not in running]
    return running


@contextlib.contextmanager
def _nodes_sampled_cache() -> Iterator[None]:
    """Composed nodes' sampled systems from the nodes' disk cache, as in their own processes (run_node).

    A warm cache spares the run scipy's import; whatever this process ran before keeps its own store.
    """
    from surge_sil.core.lti import sampled_store, use_sampled_cache
    from surge_sil.core.sampled_cache import SampledCache

    previous = sampled_store()
    use_sampled_cache(SampledCache.from_environment())
    try:
        yield
    finally:
        use_sampled_cache(previous)


def run_composed(spec: RunSpec, started: float | None = None) -> RunOutcome:
    """Run the same node classes in this process on one spin loop; the bag equals the multi-process one."""
    import importlib

    import rclpy
    from rclpy.context import Context

    from surge_sil.core.controllers import validate_designs
    from surge_sil.nodes.registry import node_entry
    from surge_sil.nodes.spinning import Spinner

    if spec.executables:
        raise GraphError("a composed run cannot start external executables; run it multi-process")
    check_new_bag(spec.bag)
    started = time.monotonic() if started is None else started
    nodes: list[Any] = []
    failure: str | None = None
    with _nodes_sampled_cache():
        validate_designs(spec.config)
        log_dir, temporary = _logs(spec)
        ros_args, report_file = write_run_parameters(spec, log_dir)
        _use_fastdds_profile()
        context = Context()
        rclpy.init(
            args=ros_args, context=context, signal_handler_options=rclpy.signals.SignalHandlerOptions.NO
        )
        try:
            for name in spec.nodes:
                entry = node_entry(name)
                nodes.append(
                    getattr(importlib.import_module(entry.module), entry.node_class)(context=context)
                )
            roles = _roles(spec)
            # A Ctrl-C raised inside a callback would lose a message handed over in memory half-way
            # (recorded by some readers, not others): it is raised between spin passes instead.
            with held_interrupts() as interrupts:
                for node in nodes:
                    if hasattr(node, "stop_requested"):  # a publish waiting for a stuck reader gives up
                        node.stop_requested = lambda: interrupts.count > 0
                spinner = Spinner(nodes, intra_process=True)
                local = LocalNodes(
                    nodes, spinner, last=[roles.recorder], interruptions=interrupts.raise_if_held
                )
                try:
                    failure = supervise(local, roles)
                finally:
                    local.close()
            interrupts.raise_if_held()  # one that came while the nodes were stopped
        finally:
            for node in nodes:
                node.destroy_node()
            context.try_shutdown()
    report = _read_report(report_file)
    if temporary:  # composed nodes log to this process's stderr: nothing worth keeping here
        shutil.rmtree(log_dir, ignore_errors=True)
    if failure is not None:
        raise GraphError(failure)
    analysis = bag_analysis(spec) if RECORDER_NODE in spec.nodes else None
    return _outcome(spec, analysis, report, started, pids=[os.getpid()])


def _use_fastdds_profile() -> None:
    """Give this process's DDS participants the node processes' Fast DDS profile (node_environment).

    Fast DDS reads it at the process's first participant: a composed graph then has the same 50 ms
    heartbeats and 250 ms announcements as a multi-process one (a reader outside the process matches as
    soon); a profile the user set is kept.
    """
    environment = node_environment(os.environ, fastdds_profile())
    for name in FASTDDS_PROFILE_VARIABLES:
        if name in environment and name not in os.environ:
            os.environ[name] = environment[name]


def run(
    spec: RunSpec,
    *,
    compose: bool = False,
    started: float | None = None,
    fork_server: ForkServer | None = None,
) -> RunOutcome:
    """Run one scenario × preset, multi-process or composed (``started``, ``fork_server``: run_processes)."""
    if spec.mode not in MODES:
        raise GraphError(f"unknown mode '{spec.mode}'; valid: {', '.join(MODES)}")
    return run_composed(spec, started) if compose else run_processes(spec, started, fork_server)


def presets_to_run(config: SilConfig, controller: str) -> Sequence[str]:
    """``all`` or one preset name (refusing unknown names with the valid ones)."""
    if controller == "all":
        return list(config.controllers)
    config.controller(controller)
    return [controller]
