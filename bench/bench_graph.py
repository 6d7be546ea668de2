"""Every speed figure of the node graph in one run, against its goal, with its baselines from the same run.

Each of R rounds (--runs, default 3) measures back to back, so that a ratio compares figures taken under
the same load:
  - the bare 3-hop rclpy relay ring (one process per hop, raw TwistStamped, the nodes' wait-set loop and
    Fast DDS profile: the lockstep critical path plant -> sensor -> controller -> plant), left to the OS's
    CPU placement, then pinned to the CPU `surge-sil run` gives the loop's nodes;
  - `surge-sil run` multi-process: 50 s noise+wave (mrc), its loop's per-step time and the whole command;
    10 s nominal (pid_pso), the whole command; the start-up (command start -> t = 0) of both;
  - the 50 s run with --compose, and with --cpu-affinity off;
  - real time at 200 Hz with the recorder (10 s): the plant's step-period jitter.
Before the rounds the package's bytecode is compiled next to its sources, as a default Python does on
the first run (an editable install under PYTHONDONTWRITEBYTECODE, as on this VM, would otherwise compile
every module in every run; --no-compile measures the tree as it is), and one nominal run starts with a
new, cold sampled-system cache of the nodes (its start-up is printed; the rounds find the cache warm,
as every run after a machine's first run of a preset does); after the rounds, once, the 13-hop ring
(every delivery the graph makes per step). Each measurement is printed as soon as it is made; the table
of figures against their goals comes last (ratios: medians of the per-round ratios; times: medians).
Start-up is `t0_monotonic_s` of `surge-sil run --format json` minus the spawn
time when the run reports it, otherwise the moment the plant's report file (written at t = 0) appears.

Usage: python bench/bench_graph.py [--runs R] [--steps N] [--domain D] [--skip-realtime] [--no-compile]
       python bench/bench_graph.py --compare-executors N [--steps N] [--domain D]
(the second: only N interleaved A/B pairs of the 3-hop ring, the nodes' Spinner against EventsExecutor)
(sets ROS_DOMAIN_ID=D, default 39, and ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST for everything it starts)
"""

from __future__ import annotations

import argparse
import json
import os
import queue
import re
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import surge_sil
from surge_sil.core.disk_cache import CACHE_DIR_VARIABLE
from surge_sil.graph.launcher import fastdds_profile, node_environment
from surge_sil.graph.placement import plan_placement

CRITICAL_PATH_HOPS = 3
#: Deliveries per lockstep step: /clock x3 (wave, reference, recorder), five stamped topics x2 each.
GRAPH_DELIVERIES = 13
NOISE_WAVE_S = 50.0
NOMINAL_S = 10.0
#: The ring head gives up when the ring has not closed (every relay matched) after this long [s] ...
RING_CONNECT_S = 60.0
#: ... or when a round trip has not come back for this long once timing [s].
RING_STALL_S = 10.0
#: The head re-sends its priming message this often until one has gone all the way round [s].
RING_PRIME_PERIOD_S = 0.05
#: A `surge-sil run` that has not ended after this long is stopped (SIGINT, then SIGKILL) [s].
RUN_TIMEOUT_S = 300.0
#: Prefix of the temporary log directory of a multi-process run (graph/launcher.py's mkdtemp).
RUN_DIR_PREFIX = "surge_sil_run_"
EXECUTORS = ("spinner", "events")


class EventsSpinner:
    """rclpy.experimental.EventsExecutor behind the Spinner's spin_until, for the A/B ring comparison."""

    def __init__(self, node: object, stops: object) -> None:
        from rclpy.experimental import EventsExecutor

        self.stops = stops
        self.executor = EventsExecutor(context=node.context)
        self.executor.add_node(node)

    def spin_until(self, done: Callable[[], bool]) -> bool:
        """Spin (one event or 50 ms at a time) until ``done()`` or a stop request."""
        while not done():
            if self.stops.count:
                return False
            self.executor.spin_once(timeout_sec=0.05)
        return True


class RingHead:
    """Relay 0 of a ring: closes the ring with priming messages, then times ``steps`` round trips.

    A message published before every relay's reader has matched its writer is lost for good (reliable,
    volatile); so the head re-sends a priming message (value -1) until one comes back, which proves every
    hop delivers, lets the copies still travelling drain, and only then sends the timed message 0. Each
    return of message s sends s + 1; anything else coming back (a late priming copy) is counted, not relayed.
    """

    def __init__(self, publish: Callable[[int, float], None], steps: int) -> None:
        self.publish = publish
        self.steps = steps
        self.primed = False
        self.expected = -1  # the timed message out (none while priming)
        self.strays = 0
        self.started = 0.0
        self.elapsed = 0.0
        self.last_return = 0.0

    def on_message(self, stamp: int, value: float) -> None:
        """A message came back round the ring."""
        if value < 0:
            self.primed = True
            return
        if stamp != self.expected:
            self.strays += 1
            return
        self.last_return = time.monotonic()
        if stamp == self.steps - 1:
            self.elapsed = time.perf_counter() - self.started
            return
        self.expected = stamp + 1
        self.publish(self.expected, 0.0)

    def run(self, spin_until: Callable[[Callable[[], bool]], bool], deadline: float) -> str | None:
        """Prime (until ``deadline``, monotonic), drain, time the round trips; None, or why it failed."""
        attempt = 0
        while not self.primed:
            if time.monotonic() > deadline:
                return f"the ring did not close in {RING_CONNECT_S:g} s (a relay never delivered)"
            self.publish(attempt, -1.0)
            attempt += 1
            resend = time.monotonic() + RING_PRIME_PERIOD_S
            if not spin_until(lambda resend=resend: self.primed or time.monotonic() > resend):
                return "stopped"
        quiet = time.monotonic() + 0.3  # priming copies still on their way come back and are dropped
        if not spin_until(lambda: time.monotonic() > quiet):
            return "stopped"
        self.strays = 0
        self.last_return = time.monotonic()
        self.expected = 0
        self.started = time.perf_counter()
        self.publish(0, 0.0)
        finished = spin_until(lambda: self.elapsed > 0 or time.monotonic() - self.last_return > RING_STALL_S)
        if not finished:
            return "stopped"
        if not self.elapsed:
            return f"round trip {self.expected} of {self.steps} did not come back in {RING_STALL_S:g} s"
        return None


def relay(index: int, hops: int, steps: int, executor: str = "spinner") -> None:
    """One process of a ring of ``hops``: forward every message on /bench_chain<i-1> to /bench_chain<i>.

    As the nodes do (BenchNode.open_when_matched), a relay subscribes to its input only once its output
    has matched its reader; the head subscribes at once. Readiness is then transitive round the ring:
    when the head's output is matched, every relay's is.
    """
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
    head = RingHead(lambda stamp, value: publisher.publish(codec.encode(stamp, value)), steps)

    def forward(payload: bytes) -> None:
        stamp, value = codec.decode(payload)
        if index == 0:
            head.on_message(stamp, value)
        else:
            publisher.publish(codec.encode(stamp, value))

    def listen() -> None:
        source = f"/bench_chain{(index - 1) % hops}"
        node.create_subscription(TwistStamped, source, forward, BENCH_QOS, raw=True)

    if index == 0:
        listen()
    deadline = time.monotonic() + RING_CONNECT_S
    while publisher.get_subscription_count() < 1 and not stops.count and time.monotonic() < deadline:
        time.sleep(0.002)
    if index != 0:
        listen()
    spinner = Spinner([node], stops) if executor == "spinner" else EventsSpinner(node, stops)
    failure = None
    if index == 0:
        failure = head.run(spinner.spin_until, deadline)
        if failure is None:
            print(f"{head.elapsed / steps * 1e6:.1f} {head.strays}", flush=True)
    else:
        spinner.spin_until(lambda: False)
    node.destroy_node()
    rclpy.try_shutdown()
    if failure:
        raise SystemExit(f"{hops}-hop ring: {failure}")


def _stop_all(processes: Sequence[subprocess.Popen], grace_s: float = 10.0) -> None:
    """SIGINT every process, wait up to ``grace_s`` in all, then SIGKILL whatever is left."""
    for process in processes:
        if process.poll() is None:
            process.send_signal(signal.SIGINT)
    end = time.monotonic() + grace_s
    for process in processes:
        try:
            process.wait(timeout=max(0.0, end - time.monotonic()))
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()


def ring_step_us(
    hops: int, steps: int, env: dict[str, str], cpus: set[int] | None = None, executor: str = "spinner"
) -> tuple[float | None, str]:
    """(per-step time of a ``hops``-process relay ring [us] on ``cpus`` if given, or None; a note)."""
    script = str(Path(__file__).resolve())
    ring = ["--hops", str(hops), "--steps", str(steps), "--executor", executor]
    place = None if cpus is None else lambda: os.sched_setaffinity(0, cpus)
    relays = [
        subprocess.Popen(
            [sys.executable, script, "--relay", str(i), *ring],
            env=env,
            preexec_fn=place,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        for i in range(1, hops)
    ]
    errors = tempfile.TemporaryFile("w+")
    head = subprocess.Popen(
        [sys.executable, script, "--relay", "0", *ring],
        env=env,
        preexec_fn=place,
        stdout=subprocess.PIPE,
        stderr=errors,
        text=True,
    )
    lines: queue.Queue[str] = queue.Queue()

    def read_lines() -> None:
        for line in head.stdout:
            lines.put(line)
        lines.put("")  # end of output: the head is gone

    threading.Thread(target=read_lines, daemon=True).start()
    # The head gives up by itself (RING_CONNECT_S, RING_STALL_S); this only catches a head that hangs.
    timeout = 30 + RING_CONNECT_S + RING_STALL_S + steps * 0.05
    try:
        result = lines.get(timeout=timeout).split()
    except queue.Empty:
        result = []  # no result line: the head failed (its reason is on stderr) or hangs
    finally:
        _stop_all([head])  # it has printed all it will; a process stuck in DDS teardown is killed
        _stop_all(relays)
    if len(result) != 2:
        errors.seek(0)
        reason = errors.read().strip().splitlines()
        return None, reason[-1] if reason else f"no result from the head in {timeout:.0f} s"
    per_step, strays = result
    return float(per_step), (f"{strays} late priming messages during timing" if int(strays) else "")


@dataclass
class RunFigures:
    """What one `surge-sil run` measured."""

    wall_s: float
    steps_per_s: float | None
    startup_s: float | None
    startup_source: str
    jitter_us: dict[str, float] | None
    scheduling: str


class StartWatcher(threading.Thread):
    """Notes when the plant's report file of the run writing ``bag`` appears (at t = 0), to within 2 ms.

    The fallback start-up marker while `surge-sil run` does not report t0_monotonic_s: the launcher's
    temporary log directory is new, holds run.yaml naming the bag, and gets plant_report.json at t = 0.
    """

    def __init__(self, bag: str) -> None:
        super().__init__(daemon=True)
        self.bag = bag
        self.root = Path(tempfile.gettempdir())
        self.before = {name for name in os.listdir(self.root) if name.startswith(RUN_DIR_PREFIX)}
        self.seen: float | None = None
        self.done = threading.Event()

    def run(self) -> None:
        """Poll until the report appears or ``done`` is set."""
        mine: Path | None = None
        others: set[str] = set()
        while mine is None and not self.done.wait(0.02):  # the directory comes long before t = 0
            mine = self._find(others)
        report = None if mine is None else str(mine / "plant_report.json")
        while report is not None and not self.done.wait(0.002):
            if os.path.exists(report):
                self.seen = time.monotonic()
                return

    def _find(self, others: set[str]) -> Path | None:
        """The new run directory whose run.yaml names our bag; ``others`` collects those of other runs."""
        for name in os.listdir(self.root):
            if not name.startswith(RUN_DIR_PREFIX) or name in self.before or name in others:
                continue
            try:
                text = (self.root / name / "run.yaml").read_text()
            except OSError:
                continue  # not written yet: look again
            bag = re.search(r"^ *bag_path: (.*)\n", text, re.MULTILINE)
            if bag is None:
                continue  # partly written
            if bag.group(1) == self.bag:
                return self.root / name
            others.add(name)
        return None


def surge_sil_run(args: list[str], env: dict[str, str], bag: str) -> tuple[RunFigures | None, str]:
    """Run `surge-sil run ... --bag bag --format json`; (its figures or None, a note on failure)."""
    watcher = StartWatcher(str(Path(bag).resolve()))
    watcher.start()
    started = time.monotonic()
    process = subprocess.Popen(
        [sys.executable, "-m", "surge_sil.cli", "run", *args, "--bag", bag, "--format", "json"],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        out, err = process.communicate(timeout=RUN_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        _stop_all([process], grace_s=15.0)
        return None, f"did not end in {RUN_TIMEOUT_S:g} s"
    finally:
        watcher.done.set()
        watcher.join()
    wall = time.monotonic() - started
    if process.returncode != 0:
        lines = err.strip().splitlines()
        return None, f"exit {process.returncode}: {lines[-1] if lines else ''}"
    timing: dict = {}
    try:
        timing = next(iter(json.loads(out).get("timing", {}).values()), {})
    except (ValueError, AttributeError):
        pass
    if "t0_monotonic_s" in timing:
        startup, source = timing["t0_monotonic_s"] - started, "t0_monotonic_s"
    elif watcher.seen is not None:
        startup, source = watcher.seen - started, "report file"
    else:
        startup, source = None, ""
    loop = re.search(r"\((\d+) steps/s in the loop\)", err)
    steps_per_s = timing.get("steps_per_s") or (float(loop.group(1)) if loop else None)
    jitter = re.search(r"step-period jitter p50 (\d+) us p99 (\d+) us", err)
    scheduling = re.search(r"; plant: (.*)$", err, re.MULTILINE)
    return (
        RunFigures(
            wall_s=wall,
            steps_per_s=steps_per_s,
            startup_s=startup,
            startup_source=source,
            jitter_us={"p50": float(jitter.group(1)), "p99": float(jitter.group(2))} if jitter else None,
            scheduling=scheduling.group(1) if scheduling else "",
        ),
        "",
    )


def compile_package() -> str:
    """Compile this package's bytecode next to its sources, as its first import does where Python may.

    Returns the line that says what was done.
    """
    package = Path(surge_sil.__file__).parent
    done = subprocess.run(
        [sys.executable, "-m", "compileall", "-q", str(package)], capture_output=True, text=True
    )
    if done.returncode != 0:
        why = (done.stderr or done.stdout).strip()[-200:]
        return f"bytecode: compiling {package} failed, measured as it is ({why})"
    return f"bytecode: {package} compiled (PYTHONDONTWRITEBYTECODE only stops writing it, not reading)"


def compare_executors(pairs: int, steps: int, env: dict[str, str]) -> None:
    """Interleaved A/B of the 3-hop ring: Spinner (raw takes from one wait set) vs EventsExecutor."""
    times: dict[str, list[float]] = {name: [] for name in EXECUTORS}
    for pair in range(pairs):
        for name in EXECUTORS if pair % 2 == 0 else EXECUTORS[::-1]:
            per_step, note = ring_step_us(CRITICAL_PATH_HOPS, steps, env, executor=name)
            if per_step is None:
                print(f"3-hop ring, {name}: failed ({note})", flush=True)
                continue
            times[name].append(per_step)
    for name, values in times.items():
        if values:
            print(
                f"3-hop ring, {name}: median {statistics.median(values):.0f} us/step "
                f"({', '.join(f'{v:.0f}' for v in values)})"
            )
    if times["events"] and times["spinner"]:
        ratio = statistics.median(times["events"]) / statistics.median(times["spinner"])
        print(f"EventsExecutor / Spinner per-step time: {ratio:.2f}x")


class Bench:
    """The measurements of one bench run, printed as they come, and the table of figures at the end."""

    def __init__(
        self, args: argparse.Namespace, env: dict[str, str], ring_env: dict[str, str], scratch: str
    ) -> None:
        self.args = args
        self.env = env
        self.ring_env = ring_env
        self.scratch = scratch
        placement = plan_placement(os.sched_getaffinity(0), taken=set())
        self.loop_cpu = placement[0] if placement is not None else None
        self.rings: dict[str, list[float | None]] = {"os": [], "pinned": []}
        self.runs: dict[str, list[RunFigures | None]] = {
            name: [] for name in ("cold", "noise_wave", "nominal", "compose", "affinity_off", "realtime")
        }
        self.long_ring: float | None = None
        self.bags = 0

    @staticmethod
    def say(text: str) -> None:
        """One line of progress, flushed at once (a hang later never loses what is measured)."""
        print(text, flush=True)

    def ring(self, label: str, hops: int, steps: int, cpus: set[int] | None = None) -> float | None:
        """Measure one ring and print it."""
        per_step, note = ring_step_us(hops, steps, self.ring_env, cpus)
        if per_step is None:
            self.say(f"  {label}: FAILED ({note})")
        else:
            extra = f"; {note}" if note else ""
            self.say(f"  {label}: {per_step:.0f} us/step ({steps} round trips{extra})")
        return per_step

    def run(self, key: str, label: str, args: list[str]) -> None:
        """One `surge-sil run`, printed and kept under ``key``."""
        self.bags += 1
        figures, note = surge_sil_run(args, self.env, f"{self.scratch}/{self.bags:02d}-{key}")
        self.runs[key].append(figures)
        if figures is None:
            self.say(f"  {label}: FAILED ({note})")
            return
        parts = [f"whole command {figures.wall_s:.2f} s"]
        if figures.steps_per_s and figures.jitter_us is None:  # lockstep: as fast as the loop goes
            parts.append(f"{1e6 / figures.steps_per_s:.0f} us/step in the loop")
        if figures.startup_s is not None:
            parts.append(f"start-up {figures.startup_s:.2f} s ({figures.startup_source})")
        if figures.jitter_us is not None:
            jitter = figures.jitter_us
            parts.append(f"step-period jitter p50 {jitter['p50']:.0f} us p99 {jitter['p99']:.0f} us")
        if figures.scheduling:
            parts.append(f"plant: {figures.scheduling}")
        self.say(f"  {label}: {'; '.join(parts)}")

    def measure(self) -> None:
        """Every round, then the once-only measurements."""
        args = self.args
        noise_wave = ["--scenario", "noise_wave", "--controller", "mrc"]
        nominal = ["--scenario", "nominal", "--controller", "pid_pso", "--duration", f"{NOMINAL_S:g}"]
        self.say(
            f"sampled-system cache: a new one in {self.env[CACHE_DIR_VARIABLE]} (load average "
            f"{os.getloadavg()[0]:.1f})"
        )
        # Its controller samples every preset on its miss, so the rounds' mrc runs find the cache warm too.
        self.run("cold", "surge-sil run nominal 10 s pid_pso, cache cold (a machine's first run)", nominal)
        for number in range(1, args.runs + 1):
            self.say(f"round {number} of {args.runs} (load average {os.getloadavg()[0]:.1f})")
            self.rings["os"].append(
                self.ring("bare 3-hop ring, OS placement", CRITICAL_PATH_HOPS, args.steps)
            )
            if self.loop_cpu is not None:
                self.rings["pinned"].append(
                    self.ring(
                        f"bare 3-hop ring pinned to CPU {self.loop_cpu}",
                        CRITICAL_PATH_HOPS,
                        args.steps,
                        {self.loop_cpu},
                    )
                )
            self.run("noise_wave", "surge-sil run noise_wave 50 s, multi-process", noise_wave)
            self.run("nominal", "surge-sil run nominal 10 s pid_pso, multi-process", nominal)
            self.run("compose", "surge-sil run noise_wave 50 s --compose", [*noise_wave, "--compose"])
            self.run(
                "affinity_off",
                "surge-sil run noise_wave 50 s --cpu-affinity off",
                [*noise_wave, "--cpu-affinity", "off"],
            )
            if not args.skip_realtime:
                self.run(
                    "realtime",
                    "surge-sil run --mode realtime noise_wave 10 s (200 Hz, recorder on)",
                    [*noise_wave, "--mode", "realtime", "--duration", "10"],
                )
        self.say(f"once (load average {os.getloadavg()[0]:.1f})")
        self.long_ring = self.ring(
            f"bare {GRAPH_DELIVERIES}-hop ring, OS placement", GRAPH_DELIVERIES, args.long_ring_steps
        )

    def table(self) -> None:
        """The figures against their goals."""
        per_step = [1e6 / f.steps_per_s if f and f.steps_per_s else None for f in self.runs["noise_wave"]]
        rows = [
            self._ratio_row(
                "multi-process lockstep per step / bare 3-hop ring pinned to one CPU",
                per_step,
                self.rings["pinned"],
                1.5,
            ),
            self._ratio_row(
                "multi-process lockstep per step / bare 3-hop ring, OS placement",
                per_step,
                self.rings["os"],
                0.75,
            ),
            self._real_time_row("whole run noise_wave 50 s, multi-process", "noise_wave", NOISE_WAVE_S, 12.0),
            self._wall_row("whole run nominal 10 s pid_pso, multi-process", "nominal", 1.5),
            self._startup_row(),
            self._real_time_row("--compose whole run noise_wave 50 s", "compose", NOISE_WAVE_S, 30.0),
            self._jitter_row(),
        ]
        extras = self._extra_rows(per_step)
        header = ("figure", "measured", "goal", "met?")
        widths = [max(len(str(row[i])) for row in (header, *rows, *extras)) for i in range(4)]

        def line(row: Sequence[str]) -> str:
            return "  ".join(str(cell).ljust(width) for cell, width in zip(row, widths, strict=True)).rstrip()

        print()
        print(
            f"figures of issue 15 (medians of {self.args.runs} rounds; load average "
            f"{', '.join(f'{v:.1f}' for v in os.getloadavg())})"
        )
        print(line(header))
        print(line(["-" * w for w in widths]))
        for row in rows:
            print(line(row))
        print(line(["-" * w for w in widths]))
        for row in extras:
            print(line(row))
        sys.stdout.flush()

    @staticmethod
    def _met(value: float | None, goal: float, at_most: bool) -> str:
        if value is None:
            return "not measured"
        return "yes" if (value <= goal if at_most else value >= goal) else "NO"

    @staticmethod
    def _median(values: Sequence[float | None]) -> float | None:
        kept = [v for v in values if v is not None]
        return statistics.median(kept) if kept else None

    def _ratio_row(
        self, name: str, graph: list[float | None], ring: list[float | None], goal: float
    ) -> list[str]:
        ratios = [g / r for g, r in zip(graph, ring, strict=False) if g is not None and r]
        ratio = self._median(ratios)
        if ratio is None:
            return [name, "not measured", f"<= {goal:g}x", "not measured"]
        text = f"{ratio:.2f}x ({self._median(graph):.0f} vs {self._median(ring):.0f} us/step)"
        return [name, text, f"<= {goal:g}x", self._met(ratio, goal, at_most=True)]

    def _walls(self, key: str) -> list[float | None]:
        return [f.wall_s if f else None for f in self.runs[key]]

    def _real_time_row(self, name: str, key: str, simulated_s: float, goal: float) -> list[str]:
        wall = self._median(self._walls(key))
        factor = simulated_s / wall if wall else None
        text = f"{factor:.1f}x real time ({wall:.2f} s)" if factor else "not measured"
        return [name, text, f">= {goal:g}x real time", self._met(factor, goal, at_most=False)]

    def _wall_row(self, name: str, key: str, goal: float) -> list[str]:
        wall = self._median(self._walls(key))
        text = f"{wall:.2f} s" if wall is not None else "not measured"
        return [name, text, f"<= {goal:g} s", self._met(wall, goal, at_most=True)]

    def _startup_row(self) -> list[str]:
        figures = [f for key in ("noise_wave", "nominal") for f in self.runs[key] if f and f.startup_s]
        startup = self._median([f.startup_s for f in figures])
        sources = sorted({f.startup_source for f in figures})
        text = f"{startup:.2f} s ({', '.join(sources)})" if startup else "not measured"
        return ["start-up: command start -> t = 0", text, "<= 0.8 s", self._met(startup, 0.8, at_most=True)]

    def _jitter_row(self) -> list[str]:
        figures = [f for f in self.runs["realtime"] if f and f.jitter_us]
        p99 = self._median([f.jitter_us["p99"] / 1e3 for f in figures])
        name = "real time 200 Hz with the recorder: step-period jitter p99"
        if p99 is None:
            return [name, "not measured", "<= 0.5 ms (calm machine)", "not measured"]
        schedulings = sorted({f.scheduling.split(" (")[0] for f in figures if f.scheduling})
        text = f"{p99:.2f} ms" + (f" ({', '.join(schedulings)})" if schedulings else "")
        return [name, text, "<= 0.5 ms (calm machine)", self._met(p99, 0.5, at_most=True)]

    def _extra_rows(self, per_step: list[float | None]) -> list[list[str]]:
        rows = []
        graph = self._median(per_step)
        if self.long_ring is not None:
            text = f"{self.long_ring:.0f} us/step" + (
                f"; graph {graph / self.long_ring:.2f}x" if graph else ""
            )
            name = f"bare {GRAPH_DELIVERIES}-hop ring (every delivery of a step), OS placement"
            rows.append([name, text, "-", ""])
        for key, label in (("affinity_off", "--cpu-affinity off"), ("compose", "--compose")):
            runs = [f for f in self.runs[key] if f]
            loop = self._median([1e6 / f.steps_per_s for f in runs if f.steps_per_s])
            wall = self._median([f.wall_s for f in runs])
            if wall is None:
                continue
            text = (
                (f"{loop:.0f} us/step in the loop, " if loop else "")
                + f"whole run {wall:.2f} s = "
                + (f"{NOISE_WAVE_S / wall:.1f}x real time")
            )
            rows.append([f"{label}, noise_wave 50 s", text, "-", ""])
        cold = [f for f in self.runs["cold"] if f and f.startup_s is not None]
        if cold:
            name = "start-up, sampled-system cache cold (nominal 10 s, once)"
            rows.append([name, f"{cold[0].startup_s:.2f} s (whole run {cold[0].wall_s:.2f} s)", "-", ""])
        jitter = [f.jitter_us["p50"] for f in self.runs["realtime"] if f and f.jitter_us]
        if jitter:
            rows.append(["real time: step-period jitter p50", f"{statistics.median(jitter):.0f} us", "-", ""])
        return rows


def main() -> None:
    """Run the measurements; print each as it is made, then the figures against their goals."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=10_001, help="3-hop ring round trips (default 10,001)")
    parser.add_argument(
        "--long-ring-steps", type=int, default=2_000, help="13-hop ring round trips (default 2,000)"
    )
    parser.add_argument("--domain", type=int, default=39, help="ROS_DOMAIN_ID to use (default 39)")
    parser.add_argument("--runs", type=int, default=3, help="rounds of measurements; medians (default 3)")
    parser.add_argument("--skip-realtime", action="store_true", help="skip the 200 Hz real-time runs")
    parser.add_argument(
        "--no-compile", action="store_true", help="do not compile the package's bytecode first"
    )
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
    base = {**os.environ, "ROS_DOMAIN_ID": str(args.domain), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    # The rings get exactly the environment `surge-sil run` gives its nodes (its Fast DDS profile included).
    ring_env = node_environment(base, fastdds_profile())
    if args.compare_executors:
        compare_executors(args.compare_executors, args.steps, ring_env)
        return
    started = time.monotonic()
    if not args.no_compile:
        print(compile_package(), flush=True)
    with tempfile.TemporaryDirectory() as scratch:
        # The nodes' sampled-system cache: the bench's own, cold at its first run, warm in the rounds.
        base[CACHE_DIR_VARIABLE] = f"{scratch}/sampled_cache"
        bench = Bench(args, base, ring_env, scratch)
        bench.measure()
        bench.table()
    print(f"bench: {time.monotonic() - started:.0f} s")


if __name__ == "__main__":
    main()
