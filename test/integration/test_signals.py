"""Ctrl-C of every executable: each node and each long-running ``surge-sil`` subcommand, a real SIGINT.

Each one is started as a real process (in a session of its own, SIGINT at default as in a terminal),
observed until it really works (its node in the ROS graph and built, messages in its bag, CPU spent
computing), then SIGINTed: nodes end with 0, subcommands with 130, within 2 s, without a traceback,
outputs finalised (bags with metadata.yaml that rosbags reads). The processes start together in a module
fixture, so the whole file costs about one start-up and one lockstep run's first seconds.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import pytest
import rclpy
from conftest import default_sigint, next_domain_id, processes_in_domain
from rosbags.rosbag2 import Reader

pytestmark = pytest.mark.integration
ROOT = Path(__file__).resolve().parents[2]
CONFIG = [
    arg
    for name in ("plant", "scenarios", "controllers")
    for arg in ("--params-file", str(ROOT / "config" / f"{name}.yaml"))
]
BAG = ROOT / "bags" / "mrc"
GRACE_S = 2.0
LOOP_NODES = ("plant_node", "wave_node", "sensor_node", "reference_node", "controller_node")


@dataclass
class Started:
    """One executable under test: its process, log, and what says it works and what it leaves behind."""

    name: str
    process: subprocess.Popen
    log: Path
    expected_code: int
    domain: int | None = None  # ROS domain: ready once a node of this name is in its graph
    node: str = ""
    built: bool = False  # ready once the node has logged (a bench node logs when it is built)
    bag: Path | None = None  # ready once messages are in it; finalised after the signal
    settle_s: float = 0.0  # then this long more (playback under way)
    cpu_s: float = 0.0  # ready once its process tree has used this much CPU (imports done, computing)
    started: float = field(default_factory=time.monotonic)


def _default_sigint_niced() -> None:
    """For the CPU burners (tune, reproduce, simulate): they run beside the nodes whose stop is timed."""
    default_sigint()
    os.nice(10)


class Graph:
    """A node of our own per domain that lists the node names there."""

    def __init__(self) -> None:
        self.nodes: dict[int, tuple[rclpy.Context, object]] = {}

    def names(self, domain: int) -> set[str]:
        if domain not in self.nodes:
            context = rclpy.Context()
            rclpy.init(context=context, domain_id=domain)
            self.nodes[domain] = (context, rclpy.create_node("signal_test_observer", context=context))
        return set(self.nodes[domain][1].get_node_names())

    def close(self) -> None:
        for context, node in self.nodes.values():
            node.destroy_node()
            rclpy.try_shutdown(context=context)


def start(
    command: list[str], domain: int, log: Path, preexec: Callable[[], None], cwd: Path
) -> subprocess.Popen:
    """Start ``command`` as a terminal job (own session), on loopback in ``domain``, logging to ``log``."""
    env = {**os.environ, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "ROS_DOMAIN_ID": str(domain)}
    with log.open("w") as out:
        return subprocess.Popen(
            command,
            env=env,
            stdout=out,
            stderr=subprocess.STDOUT,
            cwd=cwd,
            start_new_session=True,
            preexec_fn=preexec,
        )


@pytest.fixture(scope="module")
def started(tmp_path_factory: pytest.TempPathFactory) -> Iterator[dict[str, Started]]:
    """Every executable of the table, started at once, each in the ROS domain it needs.

    The graphs are paced at real time and the CPU burners niced: each stop is timed for its own sake, not
    against two lockstep graphs and three Monte Carlo pools saturating both cores (a CI run saw 2.1 s).
    """
    work = tmp_path_factory.mktemp("signals")
    loop, playback, run, replay, campaign = (next_domain_id() for _ in range(5))
    python = [sys.executable, "-m"]
    table: list[tuple[str, list[str], int, dict]] = [
        *(
            (
                name,
                [*python, f"surge_sil.nodes.{name}", "--ros-args", *CONFIG],
                loop,
                {"node": name, "built": True},
            )
            for name in LOOP_NODES
        ),
        (
            "recorder_node",
            [
                *python,
                "surge_sil.nodes.recorder_node",
                "--ros-args",
                *CONFIG,
                "-p",
                f"bag_path:={work / 'recorded'}",
            ],
            playback,
            {"node": "recorder_node", "built": True, "bag": work / "recorded"},
        ),
        (
            "replay_node",
            [
                *python,
                "surge_sil.nodes.replay_node",
                "--ros-args",
                "-p",
                f"bag:={BAG}",
                "-p",
                "rate:=0.2",
                "-p",
                "delay:=0.0",
            ],
            playback,
            {"node": "replay_node", "settle_s": 1.0},
        ),
        (
            "surge-sil run",
            [
                *python,
                "surge_sil.cli",
                "run",
                "--scenario",
                "nominal",
                "--controller",
                "mrc",
                "--real-time-factor",
                "1",
                "--bag",
                str(work / "run"),
            ],
            run,
            {"bag": work / "run", "settle_s": 1.0},
        ),
        (
            "surge-sil replay",
            [*python, "surge_sil.cli", "replay", str(BAG), "--rate", "0.2", "--delay", "0"],
            replay,
            {"node": "replay_node", "settle_s": 1.0},
        ),
        (
            "surge-sil campaign",
            [
                *python,
                "surge_sil.cli",
                "campaign",
                "--controller",
                "mrc",
                "--scenario",
                "nominal",
                "--seeds",
                "0:10",
                "--jobs",
                "1",
                "--real-time-factor",
                "1",
                "--domains",
                f"{campaign}-{campaign}",
                "--out",
                str(work / "campaign"),
                "--progress",
                "lines",
            ],
            None,
            {"bag": work / "campaign" / "nominal" / "mrc" / "seed0"},
        ),
        (
            "surge-sil tune",
            [*python, "surge_sil.cli", "tune", "--method", "pso", "--budget", "100000"],
            None,
            {"cpu_s": 4.0},
        ),
        (
            "surge-sil reproduce",
            [*python, "surge_sil.cli", "reproduce", "--runs", "1000", "--workers", "2"],
            None,
            {"cpu_s": 6.0},
        ),
        (
            "surge-sil simulate",
            [*python, "surge_sil.cli", "simulate", "--runs", "3000", "--workers", "2"],
            None,
            {"cpu_s": 6.0},
        ),
    ]
    processes: dict[str, Started] = {}
    for name, command, domain, options in table:
        log = work / f"{name.replace(' ', '_')}.log"
        preexec = _default_sigint_niced if options.get("cpu_s") else default_sigint
        process = start(command, domain if domain is not None else next_domain_id(), log, preexec, work)
        code = 130 if name.startswith("surge-sil") else 0
        domain = domain if options.get("node") else None
        processes[name] = Started(name, process, log, code, domain, **options)
    try:
        yield processes
    finally:
        for entry in processes.values():
            if entry.process.poll() is None:
                os.killpg(entry.process.pid, signal.SIGKILL)
            entry.process.wait(timeout=10)


@pytest.fixture(scope="module")
def graph() -> Iterator[Graph]:
    observer = Graph()
    yield observer
    observer.close()


def _recorded_bytes(bag: Path) -> int:
    return sum(path.stat().st_size for path in bag.glob("*.mcap")) if bag.is_dir() else 0


def _tree_cpu_s(pid: int) -> float:
    """CPU time [s] used so far by ``pid`` and its live descendants (from /proc)."""
    parents: dict[int, int] = {}
    cpu: dict[int, float] = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            parents[int(entry.name)] = int(fields[1])
            cpu[int(entry.name)] = (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    tree, frontier = {pid}, [pid]
    while frontier:
        children = [child for child, parent in parents.items() if parent in frontier and child not in tree]
        tree.update(children)
        frontier = children
    return sum(cpu.get(member, 0.0) for member in tree)


def wait_until(condition: Callable[[], bool], timeout_s: float) -> bool:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if condition():
            return True
        time.sleep(0.05)
    return condition()


# replay_node before recorder_node: the recorder, like a run's, is stopped after what it records has ended
# (with a live stream it drains the reliable tail up to drain_timeout, 4 s; a second Ctrl-C skips that).
@pytest.mark.parametrize(
    "name",
    [
        *LOOP_NODES,
        "replay_node",
        "recorder_node",
        "surge-sil run",
        "surge-sil replay",
        "surge-sil campaign",
        "surge-sil tune",
        "surge-sil reproduce",
        "surge-sil simulate",
    ],
)
def test_sigint_ends_it_cleanly_within_two_seconds(
    name: str, started: dict[str, Started], graph: Graph
) -> None:
    entry = started[name]
    process = entry.process
    if entry.domain is not None:
        assert wait_until(lambda: entry.node in graph.names(entry.domain), 30), entry.log.read_text()
    if entry.built:
        assert wait_until(lambda: f"[{entry.node}]" in entry.log.read_text(), 30), entry.log.read_text()
    if entry.bag is not None and entry.name != "recorder_node":  # the recorder's fills with the replay's
        assert wait_until(lambda: _recorded_bytes(entry.bag) > 20_000, 60), entry.log.read_text()
    if entry.cpu_s:
        assert wait_until(lambda: _tree_cpu_s(process.pid) >= entry.cpu_s, 60), entry.log.read_text()
    time.sleep(max(0.0, entry.started + entry.settle_s - time.monotonic()))
    assert process.poll() is None, f"{name} ended before the signal: {entry.log.read_text()}"

    sent = time.monotonic()
    os.killpg(process.pid, signal.SIGINT)  # what Ctrl-C in a terminal does: the whole process group
    try:
        code = process.wait(timeout=10)
    except subprocess.TimeoutExpired:
        pytest.fail(f"{name} still runs 10 s after SIGINT")
    took = time.monotonic() - sent
    output = entry.log.read_text()
    assert code == entry.expected_code, output
    assert took < GRACE_S, f"{name} took {took:.2f} s"
    assert "Traceback" not in output, output
    if entry.bag is not None:
        assert (entry.bag / "metadata.yaml").exists(), output
        with Reader(entry.bag) as reader:  # an independent reader opens the finalised bag
            assert reader.duration >= 0


@pytest.mark.parametrize("presses", [1, 2])
@pytest.mark.parametrize("compose", [True, False], ids=["composed", "multi-process"])
def test_ctrl_c_stops_a_lockstep_run_at_once_and_leaves_a_whole_bag(
    compose: bool, presses: int, tmp_path: Path
) -> None:
    """A run's Ctrl-C: once, it ends within the grace; twice, the bag is finalised when the command returns.

    Composed, a lockstep loop goes on by itself in memory: the stop played it on for 2 s (or to its end),
    and a second Ctrl-C during that stop left the bag without its summary and metadata.yaml. Multi-process,
    a second Ctrl-C ended the command while the recorder, its own process, was still finalising the bag.
    """
    bag, log = tmp_path / "bag", tmp_path / "run.log"
    command = [sys.executable, "-m", "surge_sil.cli", "run", "--scenario", "nominal", "--controller", "mrc"]
    command += [*(["--compose"] if compose else []), "--duration", "3600", "--bag", str(bag)]
    domain = next_domain_id()
    process = start(command, domain, log, default_sigint, tmp_path)
    try:
        assert wait_until(lambda: _recorded_bytes(bag) > 20_000, 60), log.read_text()
        sent = time.monotonic()
        for _ in range(presses):
            os.killpg(process.pid, signal.SIGINT)
            time.sleep(0.01)
        code = process.wait(timeout=20)
        took = time.monotonic() - sent
        left = processes_in_domain(domain)  # the run's nodes (and fork server), when the command returned
    finally:
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGKILL)
            process.wait(timeout=10)
    output = log.read_text()
    assert code == 130 and "Traceback" not in output, output
    assert took < GRACE_S, f"took {took:.2f} s"
    assert not left and (bag / "metadata.yaml").exists(), (left, output)
    with Reader(bag) as reader:  # an independent reader opens the finalised bag
        counts = {connection.topic: connection.msgcount for connection in reader.connections}
    loop = [counts[topic] for topic in ("/surge/true_speed", "/surge/measured_speed", "/surge/thrust_cmd")]
    assert 0 < min(loop) and max(loop) < 720_001, counts  # stopped, long before the run's end
    if presses == 1:  # every message sent before the stop is in: the loop's topics end together
        assert max(loop) - min(loop) <= 1, counts
