"""`surge-sil run` of the 50 s noise+wave scenario: one OS process per node, and the same run composed.

One multi-process run and one composed run of the same preset and seed serve every test here: the bag's
metrics equal the offline sampled simulation's, both bags are complete (10,001 messages per topic) and
readable by rosbags and by mcap + mcap_ros2, their payloads are identical (determinism, and
compose == multi-process), and no process of the graph is left once the command returns.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest
from conftest import default_sigint, run_surge_sil
from rosbags.rosbag2 import Reader

from surge_sil.core.config import load_config
from surge_sil.core.disk_cache import CACHE_DIR_VARIABLE
from surge_sil.core.metrics import METRIC_KEYS
from surge_sil.core.simulate import simulate
from surge_sil.graph.launcher import FASTDDS_PROFILE_VARIABLES, fastdds_profile

pytestmark = pytest.mark.integration

SCENARIO, PRESET, SEED = "noise_wave", "mrc", 7
SAMPLES = 10_001
TOPICS = (
    "/surge/reference",
    "/surge/true_speed",
    "/surge/measured_speed",
    "/surge/thrust_cmd",
    "/surge/disturbance",
    "/clock",
)


def messages(bag: Path) -> dict[str, list[tuple[int, bytes]]]:
    with Reader(bag) as reader:
        out: dict[str, list[tuple[int, bytes]]] = {c.topic: [] for c in reader.connections}
        for connection, log_time, payload in reader.messages():
            out[connection.topic].append((log_time, bytes(payload)))
    return out


@pytest.fixture(scope="module")
def runs(
    tmp_path_factory: pytest.TempPathFactory,
    module_ros_env: dict[str, str],
    domain_processes,
    shm_segments,
    surge_sil,
) -> dict:
    root = tmp_path_factory.mktemp("graph_run")
    common = ["run", "--scenario", SCENARIO, "--controller", PRESET, "--seed", str(SEED), "--format", "json"]
    segments = shm_segments()
    multi = surge_sil(*common, "--bag", str(root / "multi"), env=module_ros_env)
    left = domain_processes(int(module_ros_env["ROS_DOMAIN_ID"]))
    segments_left = shm_segments() - segments
    composed = surge_sil(*common, "--bag", str(root / "composed"), "--compose", env=module_ros_env)
    return {
        "root": root,
        "multi": multi,
        "composed": composed,
        "left_after_multi": left,
        "segments_left_after_multi": segments_left,
    }


@pytest.mark.timeout(200)
def test_run_prints_the_metrics_of_its_bag_equal_to_the_sampled_simulation(runs: dict) -> None:
    result = runs["multi"]
    assert result.returncode == 0, result.stderr
    printed = json.loads(result.stdout)[SCENARIO][PRESET]
    offline = simulate(load_config(), SCENARIO, PRESET, mode="sampled", seed=SEED).metrics()
    assert set(printed) == set(METRIC_KEYS)
    for key in METRIC_KEYS:
        assert printed[key] == pytest.approx(float(offline[key][0]), rel=1e-9, abs=1e-12), key


@pytest.mark.timeout(200)
def test_multiprocess_bag_matches_the_sampled_simulation_sample_by_sample(runs: dict) -> None:
    assert runs["multi"].returncode == 0, runs["multi"].stderr
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    recorded = messages(runs["root"] / "multi")
    y = np.array(
        [
            store.deserialize_cdr(p, "geometry_msgs/msg/TwistStamped").twist.linear.x
            for _, p in recorded["/surge/true_speed"]
        ]
    )
    u = np.array(
        [
            store.deserialize_cdr(p, "geometry_msgs/msg/WrenchStamped").wrench.force.x
            for _, p in recorded["/surge/thrust_cmd"]
        ]
    )
    offline = simulate(load_config(), SCENARIO, PRESET, mode="sampled", seed=SEED)
    assert np.max(np.abs(y - offline.y[0])) <= 1e-9 * np.ptp(offline.y[0])
    assert np.max(np.abs(u - offline.u[0])) <= 1e-9 * np.ptp(offline.u[0])


@pytest.mark.timeout(200)
def test_bags_hold_every_sample_and_open_in_rosbags_and_mcap(runs: dict) -> None:
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    dt_ns = load_config().plant.dt_ns
    for name in ("multi", "composed"):
        assert runs[name].returncode == 0, runs[name].stderr
        bag = runs["root"] / name
        recorded = messages(bag)
        assert {topic: len(entries) for topic, entries in recorded.items()} == dict.fromkeys(TOPICS, SAMPLES)
        stamps = [t for t, _ in recorded["/surge/thrust_cmd"]]
        assert stamps == [k * dt_ns for k in range(SAMPLES)]
        (mcap_file,) = bag.glob("*.mcap")
        with mcap_file.open("rb") as stream:
            reader = make_reader(stream, decoder_factories=[DecoderFactory()])
            decoded = [
                (channel.topic, message.log_time, ros.header.stamp.sec, ros.header.stamp.nanosec)
                for _, channel, message, ros in reader.iter_decoded_messages(topics=["/surge/true_speed"])
            ]
            assert schema_encoding(reader) == {"ros2msg"}
        assert len(decoded) == SAMPLES
        assert decoded[-1] == ("/surge/true_speed", 50 * 10**9, 50, 0)


def schema_encoding(reader) -> set[str]:
    return {schema.encoding for schema in reader.get_summary().schemas.values()}


@pytest.mark.timeout(200)
def test_composed_and_multiprocess_runs_give_identical_payloads(runs: dict) -> None:
    assert runs["multi"].returncode == 0 and runs["composed"].returncode == 0
    multi, composed = messages(runs["root"] / "multi"), messages(runs["root"] / "composed")
    for topic in ("/surge/thrust_cmd", "/surge/true_speed"):
        assert len(multi[topic]) == SAMPLES
    assert multi == composed
    multi_out, composed_out = json.loads(runs["multi"].stdout), json.loads(runs["composed"].stdout)
    assert multi_out.pop("timing").keys() == composed_out.pop("timing").keys() == {PRESET}
    assert multi_out == composed_out  # the metrics; the timing differs by nature


@pytest.mark.timeout(200)
def test_no_process_of_the_graph_is_left_after_run_returns(runs: dict) -> None:
    assert runs["multi"].returncode == 0, runs["multi"].stderr
    assert runs["left_after_multi"] == []


@pytest.mark.timeout(200)
def test_no_shared_memory_segment_of_the_graph_outlives_it(runs: dict) -> None:
    # Each node destroys its DDS participant before its process ends (controller_node's lifecycle state
    # machine included): a leaked segment is ~0.5 MB of RAM per run, for as long as the machine is up.
    assert runs["multi"].returncode == 0, runs["multi"].stderr
    assert runs["segments_left_after_multi"] == set()


#: A composed run in a fresh interpreter; prints whether scipy.linalg got imported and the store left set.
COMPOSED_PROBE = """
import sys
from surge_sil.cli.main import main
from surge_sil.core import lti
code = main(["run", "--scenario", "nominal", "--controller", "mrc", "--compose", "--duration", "0.5",
             "--bag", sys.argv[1]])
print(code, "scipy.linalg" in sys.modules, lti.sampled_store())
"""


@pytest.mark.timeout(120)
def test_a_composed_run_takes_its_nodes_systems_from_their_cache(
    tmp_path: Path, ros_env: dict[str, str]
) -> None:
    env = {**ros_env, CACHE_DIR_VARIABLE: str(tmp_path / "cache")}
    lines, errors = probe_lines(COMPOSED_PROBE, tmp_path, [env, env])
    # cold: sampled with scipy and stored; warm: no scipy; either way the process keeps no store after
    assert lines == ["0 True None", "0 False None"], errors


def probe_lines(probe: str, tmp_path: Path, envs: list[dict[str, str]]) -> tuple[list[str], list[str]]:
    """The last line ``probe`` prints, run once in each environment (a bag of its own), and its stderr."""
    runs = [
        subprocess.run(
            [sys.executable, "-c", probe, str(tmp_path / f"bag{n}")],
            env=env,
            capture_output=True,
            text=True,
            timeout=100,
            check=False,
        )
        for n, env in enumerate(envs)
    ]
    return [(run.stdout.strip().splitlines() or [""])[-1] for run in runs], [
        run.stderr[-2000:] for run in runs
    ]


#: A composed run in a fresh interpreter; prints the Fast DDS profile its participants were created with.
PROFILE_PROBE = """
import os, sys
from surge_sil.cli.main import main
code = main(["run", "--scenario", "nominal", "--controller", "mrc", "--compose", "--duration", "0.2",
             "--bag", sys.argv[1]])
print(code, os.environ.get("FASTRTPS_DEFAULT_PROFILES_FILE"))
"""


@pytest.mark.timeout(120)
def test_a_composed_run_gives_its_nodes_the_package_fastdds_profile_unless_the_user_set_one(
    tmp_path: Path, ros_env: dict[str, str]
) -> None:
    package = fastdds_profile()
    assert package is not None
    own = tmp_path / "mine.xml"
    own.write_bytes(package.read_bytes())
    env = {name: value for name, value in ros_env.items() if name not in FASTDDS_PROFILE_VARIABLES}
    lines, errors = probe_lines(
        PROFILE_PROBE, tmp_path, [env, {**env, FASTDDS_PROFILE_VARIABLES[0]: str(own)}]
    )
    assert lines == [f"0 {package}", f"0 {own}"], errors


#: A reader outside the graph's process (another DDS participant): reliable, keep-all, as `ros2 bag record`
#: subscribes; once it has the last sample, or nothing came for 3 s (argv: seconds to wait, last index, dt
#: in ns, seconds to take nothing after the first sample), prints the sample indices it got of
#: /surge/true_speed.
OUTSIDE_READER = """
import sys, time, rclpy
from geometry_msgs.msg import TwistStamped
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from surge_sil.interface.codecs import StampedCodec
rclpy.init()
node = rclpy.create_node("outside_reader")
got = []
qos = QoSProfile(history=HistoryPolicy.KEEP_ALL, depth=1, reliability=ReliabilityPolicy.RELIABLE)
node.create_subscription(TwistStamped, "/surge/true_speed",
                         lambda b: got.append(StampedCodec.decode(b)[0] // int(sys.argv[3])), qos, raw=True)
print("ready", flush=True)
end = time.monotonic() + float(sys.argv[1])
while not got and time.monotonic() < end:
    rclpy.spin_once(node, timeout_sec=0.1)
time.sleep(float(sys.argv[4]))  # a stalled reader: its queue and the writer's fill up meanwhile
last_news = time.monotonic()
while time.monotonic() < end and int(sys.argv[2]) not in got and time.monotonic() - last_news < 3:
    count = len(got)
    rclpy.spin_once(node, timeout_sec=0.1)
    last_news = time.monotonic() if len(got) != count else last_news
print(*got)
"""


def run_then_outside_reader(
    tmp_path: Path, ros_env: dict[str, str], last: int, *options: str, stall_s: float = 0.0
) -> list[int]:
    """The sample indices an outside reader got of a noise_wave run told to wait for it, started 2 s after."""
    plant = load_config().plant
    duration, dt_ns = str(last * plant.dt), plant.dt_ns
    command = [sys.executable, "-m", "surge_sil.cli", "run", "--scenario", "noise_wave", *options]
    command += ["--duration", duration, "--wait-for-reader", "/surge/true_speed"]
    command += ["--bag", str(tmp_path / "bag")]
    run = subprocess.Popen(command, env=ros_env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        time.sleep(2.0)  # the graph is up by now, and would have run some of its samples without the wait
        reader = subprocess.run(
            [sys.executable, "-c", OUTSIDE_READER, "60", str(last), str(dt_ns), str(stall_s)],
            env=ros_env,
            capture_output=True,
            text=True,
            timeout=90,
            check=False,
        )
        _, errors = run.communicate(timeout=90)
    finally:
        run.kill()
        run.wait()
    assert run.returncode == 0, errors
    assert reader.stdout.startswith("ready"), reader.stderr
    return [int(k) for k in reader.stdout.split()[1:]]


@pytest.mark.timeout(240)
@pytest.mark.parametrize("compose", [False, True], ids=["multi-process", "composed"])
def test_a_reader_outside_the_graph_that_the_run_waits_for_gets_each_sample_once_in_order(
    tmp_path: Path, ros_env: dict[str, str], compose: bool
) -> None:
    # The graph waits for no outside reader unless told (--wait-for-reader): DDS discovered one 1-2 s after
    # t = 0 in about one run of four, which then got only a tail. Told, the plant holds t = 0 until the
    # reader is matched. Composed nodes hand messages over in memory; a route reads DDS's match count
    # before each message it would hand over (it re-read it only every 50 ms, and a reader the plant had
    # waited for missed the first 74-201 samples), so every message goes through DDS to the outside
    # reader from sample 0 on, each once, in order, up to the last one.
    last = 2000  # 10 s at 200 Hz
    got = run_then_outside_reader(tmp_path, ros_env, last, *(["--compose"] if compose else []))
    assert got == list(range(last + 1)), f"{len(got)} samples, from {got[:1]}"


@pytest.mark.timeout(240)
def test_a_stalled_outside_reader_slows_a_lockstep_run_down_instead_of_killing_its_plant(
    tmp_path: Path, ros_env: dict[str, str]
) -> None:
    """A reader taking nothing for 6 s holds the run back; every sample is recorded, its own have no gap.

    Once its queue and the writer's were full (more than 14,000 samples here) rmw_fastrtps failed the
    plant's publish after 100 ms: the run ended with exit 7 and "cannot publish data". Now the plant
    waits for room, and at the end for the reader to take the tail.
    """
    last = 20_000  # 100 s at 200 Hz: more than both queues hold (70 s is not)
    started = time.monotonic()
    got = run_then_outside_reader(tmp_path, ros_env, last, stall_s=6.0)
    assert time.monotonic() - started > 8.0  # the reader's stall held the run (2 s before it, 6 s of it)
    assert got == list(range(last + 1)), f"{len(got)} samples, from {got[:1]}"
    counts = {topic: len(stamps) for topic, stamps in messages(tmp_path / "bag").items()}
    assert counts == dict.fromkeys(TOPICS, last + 1)


@contextmanager
def stuck_reader_beside_a_run(
    ros_env: dict[str, str], bag: Path, duration_s: int, compose: bool
) -> Iterator[subprocess.Popen[str]]:
    """A run told to wait for a reader of /surge/true_speed that takes nothing after its first sample.

    The run is in a session of its own, with SIGINT as a terminal leaves it (``interrupt``); stderr piped.
    Both are killed at the end of the block.
    """
    last = str(round(duration_s / load_config().plant.dt))
    reader = subprocess.Popen(
        [sys.executable, "-c", OUTSIDE_READER, "90", last, str(load_config().plant.dt_ns), "90"],
        env=ros_env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    command = [sys.executable, "-m", "surge_sil.cli", "run", "--scenario", "noise_wave"]
    command += ["--duration", str(duration_s), "--wait-for-reader", "/surge/true_speed", "--bag", str(bag)]
    command += ["--compose"] if compose else []
    run = subprocess.Popen(
        command, env=ros_env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
        start_new_session=True, preexec_fn=default_sigint,
    )  # fmt: skip
    try:
        yield run
    finally:
        run.kill()
        run.wait()
        reader.kill()
        reader.wait()


def interrupt(run: subprocess.Popen[str]) -> tuple[str, float]:
    """Ctrl-C the run's session: (its stderr from now on, seconds from the signal to its exit)."""
    signalled = time.monotonic()
    os.killpg(run.pid, signal.SIGINT)
    _, errors = run.communicate(timeout=30)
    return errors, time.monotonic() - signalled


@pytest.mark.timeout(120)
@pytest.mark.parametrize("compose", [False, True], ids=["multi-process", "composed"])
def test_a_ctrl_c_while_the_run_waits_for_a_stuck_reader_ends_it_at_once(
    tmp_path: Path, ros_env: dict[str, str], compose: bool
) -> None:
    """A publish waiting for room gives up on a stop request: exit 130 within 2 s, the bag finalised.

    Composed, the wait ran out its 30 s first (the Ctrl-C is held until the spin pass ends).
    """
    bag = tmp_path / "bag"
    with stuck_reader_beside_a_run(ros_env, bag, 100, compose) as run:
        time.sleep(12.0)  # the queues fill within ~7 s of t = 0: the plant is waiting for room by now
        assert run.poll() is None, run.communicate()[1]
        errors, stopped_s = interrupt(run)
    assert run.returncode == 130, errors
    assert stopped_s < 2.0 and errors.strip().endswith("surge-sil run: interrupted"), (stopped_s, errors)
    assert (bag / "metadata.yaml").is_file()


#: A reader outside the graph that falls behind a lockstep run: reliable, keep-all (argv: dt in ns, last
#: index, seconds it takes nothing after its first sample, its topics); once each topic has the last
#: sample, or nothing came for 3 s, prints a line per topic: its name, then the indices it got.
BEHIND_READER = """
import sys, time, rclpy
from surge_sil.interface.codecs import cdr_stamp_ns
from surge_sil.interface.topics import TOPIC_TYPES
from surge_sil.nodes.wire import message_class
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
rclpy.init()
node = rclpy.create_node("behind_reader")
dt_ns, last = int(sys.argv[1]), int(sys.argv[2])
qos = QoSProfile(history=HistoryPolicy.KEEP_ALL, depth=1, reliability=ReliabilityPolicy.RELIABLE)
got = {topic: [] for topic in sys.argv[4:]}
for topic in got:
    node.create_subscription(message_class(TOPIC_TYPES[topic]), topic,
                             lambda payload, got=got[topic]: got.append(cdr_stamp_ns(payload) // dt_ns),
                             qos, raw=True)
print("ready", flush=True)
end = time.monotonic() + 60
while not any(got.values()) and time.monotonic() < end:
    rclpy.spin_once(node, timeout_sec=0.1)
time.sleep(float(sys.argv[3]))  # busy elsewhere: the run ends meanwhile, its last samples not yet taken
last_news = time.monotonic()
while time.monotonic() - last_news < 3 and any(last not in indices for indices in got.values()):
    count = sum(map(len, got.values()))
    rclpy.spin_once(node, timeout_sec=0.1)
    last_news = time.monotonic() if sum(map(len, got.values())) != count else last_news
for topic, indices in got.items():
    print(topic, *indices)
"""


@pytest.mark.timeout(180)
@pytest.mark.parametrize(
    ("compose", "topics"),
    [
        # each kind of writer in one of the two (the plant, the controller, the sensor, a source)
        (False, ["/surge/true_speed", "/surge/thrust_cmd", "/surge/disturbance"]),
        (True, ["/surge/measured_speed", "/surge/reference"]),
    ],
    ids=["multi-process", "composed"],
)
def test_a_reader_behind_at_the_end_of_a_lockstep_run_still_gets_its_last_samples(
    tmp_path: Path, ros_env: dict[str, str], compose: bool, topics: list[str]
) -> None:
    """Every node waits for its readers to take the tail before it exits: a reader behind has every sample.

    A reader's queue holds ~5000 samples here; the rest wait in the writer, and went with it: the sources
    were stopped by the supervisor's SIGINT and waited 0.5 s for their readers, the plant 2 s (on that
    code this reader got 5828 of 10001 samples of a topic multi-process, 6296 composed).
    """
    last = 10_000  # 50 s at 200 Hz: more than a reader's queue holds, less than holds the run back
    run_beside_a_behind_reader(tmp_path / "bag", ros_env, last, topics, 3.0, *(["--compose"] * compose))


def run_beside_a_behind_reader(
    bag: Path, ros_env: dict[str, str], last: int, topics: list[str], stall_s: float, *options: str
) -> None:
    """A noise_wave run up to sample ``last`` waiting for BEHIND_READER (``stall_s``) of ``topics``.

    Asserts that the run exits 0 and that the reader got every sample of each topic once, in order.
    """
    dt_ns = load_config().plant.dt_ns
    reader = subprocess.Popen(
        [sys.executable, "-c", BEHIND_READER, str(dt_ns), str(last), str(stall_s), *topics],
        env=ros_env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        assert reader.stdout is not None and reader.stdout.readline() == "ready\n"
        run = run_surge_sil(
            *("run", "--scenario", "noise_wave", "--duration", str(last * dt_ns / 1e9), "--bag", str(bag)),
            *(option for topic in topics for option in ("--wait-for-reader", topic)),
            *options,
            env=ros_env,
        )
        lines, errors = reader.communicate(timeout=120)
    finally:
        reader.kill()
        reader.wait()
    assert run.returncode == 0, run.stderr
    got = {topic: [int(k) for k in indices] for topic, *indices in map(str.split, lines.splitlines())}
    assert {topic: len(indices) for topic, indices in got.items()} == dict.fromkeys(topics, last + 1), errors
    assert all(indices == list(range(last + 1)) for indices in got.values())


@pytest.mark.timeout(180)
@pytest.mark.parametrize(
    ("compose", "topic"),
    [(False, "/surge/measured_speed"), (True, "/surge/thrust_cmd")],
    ids=["multi-process", "composed"],
)
def test_a_node_waiting_for_a_stuck_reader_holds_the_plants_step_timeout_off(
    tmp_path: Path, ros_env: dict[str, str], compose: bool, topic: str
) -> None:
    """The sensor's (or controller's) publish waits for room for seconds: the plant waits with it.

    The node says so on TOPIC_WRITER_STALLS. Before, the plant's step timeout (2 s here) ended the run
    (exit 7) while the node was still waiting for the reader, which then lost the rest of the run.
    """
    last = 20_000  # 100 s at 200 Hz: the reader's queue and the writer's are full ~4 s into its stall
    options = ("--step-timeout", "2", *(["--compose"] * compose))
    run_beside_a_behind_reader(tmp_path / "bag", ros_env, last, [topic], 8.0, *options)
    counts = {name: len(stamps) for name, stamps in messages(tmp_path / "bag").items()}
    assert counts == dict.fromkeys(TOPICS, last + 1)


@pytest.mark.timeout(120)
@pytest.mark.parametrize("compose", [False, True], ids=["multi-process", "composed"])
def test_a_ctrl_c_while_a_complete_run_waits_for_a_stuck_readers_tail_ends_it_at_once(
    tmp_path: Path, ros_env: dict[str, str], compose: bool
) -> None:
    """A complete run whose reader takes nothing more says it waits for it, and a Ctrl-C ends the wait."""
    bag = tmp_path / "bag"
    with stuck_reader_beside_a_run(ros_env, bag, 50, compose) as run:
        assert run.stderr is not None
        lines = []  # until the run says it is complete and waits (the reader is stuck after its first sample)
        while not lines or ("the run is complete" not in lines[-1] and lines[-1]):
            lines.append(run.stderr.readline())
        assert (bag / "metadata.yaml").is_file(), lines  # the recorder has it all: the bag is finalised
        errors, stopped_s = interrupt(run)
    assert "/surge/true_speed" in lines[-1] if compose else "plant_node" in lines[-1], lines
    assert run.returncode == 130 and stopped_s < 2.0, (run.returncode, stopped_s, errors)


def test_a_controller_label_that_is_not_a_plain_name_is_refused_before_anything_is_made(
    tmp_path: Path, ros_env: dict[str, str]
) -> None:
    """It names the run's log directory: '../../x' put the logs outside the run directory."""
    result = run_surge_sil(
        *("run", "--scenario", "nominal", "--no-node", "controller_node", "--controller-label", "../../x"),
        env=ros_env,
        cwd=tmp_path,
    )
    assert result.returncode == 2 and list(tmp_path.iterdir()) == [], result.stderr
    assert result.stderr.splitlines() == [
        "surge-sil run: error: --controller-label '../../x': use letters, digits, '_', '.', '-' only, "
        "not '.' or '..' (it names a directory)"
    ]


def test_a_run_without_the_recorder_says_there_is_no_bag_and_no_metrics(
    tmp_path: Path, ros_env: dict[str, str]
) -> None:
    """It printed an empty metrics row and named a bag that was never made."""
    result = run_surge_sil(
        *("run", "--scenario", "nominal", "--duration", "1", "--no-node", "recorder_node"),
        env=ros_env,
        cwd=tmp_path,
    )
    assert result.returncode == 0 and result.stdout == "", result.stderr
    assert "steps/s in the loop), no bag (--no-node recorder_node)" in result.stderr
    assert (
        result.stderr.splitlines()[-1]
        == "surge-sil run: no metrics: nothing was recorded (--no-node recorder_node)"
    )


def test_a_run_shorter_than_its_scenarios_window_says_the_metrics_cover_the_run(
    tmp_path: Path, ros_env: dict[str, str]
) -> None:
    """``simulate`` refuses a window longer than the run; ``run`` scores the run, and now says so."""
    result = run_surge_sil(
        *("run", "--scenario", "nominal", "--duration", "1", "--bag", str(tmp_path / "bag")), env=ros_env
    )
    assert result.returncode == 0, result.stderr
    assert result.stderr.splitlines()[-1] == (  # after the run: a run that fails says only why
        "surge-sil run: note: the metrics cover the 1 s run, not the scenario's 8 s window (--duration)"
    )


def test_a_reader_is_waited_for_only_on_a_topic_of_this_packages_nodes(
    tmp_path: Path, ros_env: dict[str, str]
) -> None:
    """Refused before anything is made: each refusal used to leave an empty runs/<timestamp>_… behind."""
    unknown = run_surge_sil(
        "run", "--scenario", "nominal", "--wait-for-reader", "/nope", env=ros_env, cwd=tmp_path
    )
    foreign = run_surge_sil(
        *("run", "--scenario", "nominal", "--no-node", "controller_node"),
        *("--wait-for-reader", "/surge/thrust_cmd"),
        env=ros_env,
        cwd=tmp_path,
    )
    assert unknown.returncode == foreign.returncode == 2, (unknown.stderr, foreign.stderr)
    assert list(tmp_path.iterdir()) == []
    assert unknown.stderr.strip().splitlines() == [
        "surge-sil run: error: unknown topic '/nope'; valid: /clock, /surge/disturbance, "
        "/surge/measured_speed, /surge/reference, /surge/thrust_cmd, /surge/true_speed"
    ]
    assert foreign.stderr.strip().splitlines() == [
        "surge-sil run: error: cannot wait for a reader of /surge/thrust_cmd: its publisher controller_node "
        "is not this package's in this run"
    ]
