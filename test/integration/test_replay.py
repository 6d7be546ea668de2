"""`surge-sil replay` into a real recorder_node over loopback DDS: payloads arrive byte for byte, in order."""

from __future__ import annotations

import signal
import struct
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import run_surge_sil
from rosbags.rosbag2 import Reader

from surge_sil.analysis.synthetic import write_signal_bag
from surge_sil.bags.writer import BagWriter
from surge_sil.errors import ExitCode
from surge_sil.interface import FLOAT64

pytestmark = pytest.mark.integration
SAMPLES = 201  # 1 s at 200 Hz
TOPICS = ("/surge/reference", "/surge/true_speed", "/surge/thrust_cmd")


def raw_messages(path: Path) -> dict[str, list[tuple[int, bytes]]]:
    with Reader(path) as reader:
        out: dict[str, list[tuple[int, bytes]]] = {c.topic: [] for c in reader.connections}
        for connection, timestamp, data in reader.messages():
            out[connection.topic].append((timestamp, bytes(data)))
    return out


@pytest.fixture(scope="module")
def source_bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("replay") / "source"
    stamps = np.arange(SAMPLES, dtype=np.int64) * 5_000_000
    rng = np.random.default_rng(3)
    write_signal_bag(path, stamps, {topic: rng.standard_normal(SAMPLES) for topic in TOPICS})
    return path


def record_while(
    command: list[str], out: Path, topics: list[str], env: dict[str, str]
) -> subprocess.CompletedProcess:
    """Run ``command`` while a recorder_node records ``topics`` to ``out``; stop the recorder after it."""
    types = [
        "rosgraph_msgs/msg/Clock"
        if t == "/clock"
        else "geometry_msgs/msg/WrenchStamped"
        if t.endswith("_cmd")
        else "geometry_msgs/msg/TwistStamped"
        for t in topics
    ]
    recorder = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "surge_sil.nodes.recorder_node",
            "--ros-args",
            "-p",
            f"bag_path:={out}",
            "-p",
            f"topics:=[{','.join(topics)}]",
            "-p",
            f"topic_types:=[{','.join(types)}]",
        ],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        time.sleep(1.0)
        result = subprocess.run(command, env=env, capture_output=True, text=True, timeout=30)
        time.sleep(0.3)
    finally:
        recorder.send_signal(signal.SIGINT)
        try:
            recorder.wait(timeout=10)
        except subprocess.TimeoutExpired:
            recorder.kill()
            recorder.wait()
    assert recorder.returncode == 0, recorder.stdout.read()
    return result


@pytest.mark.timeout(60)
def test_replay_publishes_every_payload_unchanged_with_the_recorded_timing(
    source_bag: Path, tmp_path: Path, ros_env: dict[str, str]
) -> None:
    out = tmp_path / "recorded"
    start = time.monotonic()
    result = record_while(
        [sys.executable, "-m", "surge_sil.cli", "replay", str(source_bag), "--rate", "2", "--delay", "10"],
        out,
        [*TOPICS, "/clock"],
        env=ros_env,
    )
    assert result.returncode == 0, result.stderr
    assert f"replayed {3 * SAMPLES + SAMPLES} messages" in result.stderr  # /clock of the bag too
    assert time.monotonic() - start > 0.5  # 1 s of bag at rate 2
    sent, received = raw_messages(source_bag), raw_messages(out)
    for topic in [*TOPICS, "/clock"]:
        assert received[topic] == sent[topic], topic


@pytest.mark.timeout(60)
def test_replay_topics_remap_start_offset_and_clock(
    source_bag: Path, tmp_path: Path, ros_env: dict[str, str]
) -> None:
    out = tmp_path / "remapped"
    result = record_while(
        [
            sys.executable,
            "-m",
            "surge_sil.cli",
            "replay",
            str(source_bag),
            "--rate",
            "4",
            "--delay",
            "10",
            "--topics",
            "/surge/true_speed",
            "--remap",
            "/surge/true_speed:=/renamed",
            "--start-offset",
            "0.5",
            "--clock",
        ],
        out,
        ["/renamed", "/surge/reference", "/clock"],
        env=ros_env,
    )
    assert result.returncode == 0, result.stderr
    sent, received = raw_messages(source_bag), raw_messages(out)
    expected = [m for m in sent["/surge/true_speed"] if m[0] >= 500_000_000]
    assert received["/renamed"] == expected
    assert received["/surge/reference"] == []
    clock = received["/clock"]  # one /clock per bag time, stamped with it (log time = stamp)
    assert [stamp for stamp, _ in clock] == [stamp for stamp, _ in expected]


def test_replay_of_a_missing_topic_names_the_topics_of_the_bag(
    source_bag: Path, ros_env: dict[str, str]
) -> None:
    result = subprocess.run(
        [sys.executable, "-m", "surge_sil.cli", "replay", str(source_bag), "--topics", "/nope"],
        env=ros_env,
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert result.returncode == 2
    assert (
        "no topic /nope; the bag has: /surge/reference" in result.stderr and "Traceback" not in result.stderr
    )


@pytest.mark.parametrize(
    ("remap", "reason"),
    [
        ("/surge/true_speed:=bad//name", "--remap: failed to initialize rcl: Couldn't parse remap rule"),
        (
            "/surge/thrust_cmd:=/surge/true_speed",
            "/surge/true_speed (geometry_msgs/msg/TwistStamped) and /surge/thrust_cmd "
            "(geometry_msgs/msg/WrenchStamped) would both be published on /surge/true_speed",
        ),
    ],
    ids=["unparsable", "two-types-on-one-topic"],
)
def test_a_remap_ros_refuses_is_one_line_and_exit_2(
    source_bag: Path, ros_env: dict[str, str], remap: str, reason: str
) -> None:
    """A remap that rcl refuses, or one rcl takes but DDS cannot: both were RCLError tracebacks (exit 1)."""
    result = run_surge_sil("replay", str(source_bag), "--remap", remap, "--delay", "0.1", env=ros_env)
    assert result.returncode == 2 and "Traceback" not in result.stderr, result.stderr
    assert result.stderr.strip().splitlines()[-1].startswith(f"surge-sil replay: error: {reason}")


def test_a_payload_the_middleware_refuses_ends_the_replay_naming_the_message(
    tmp_path: Path, ros_env: dict[str, str]
) -> None:
    """A Float64 payload of 20 bytes (trailing junk) that rmw refuses to send was a traceback (exit 1)."""
    bag = tmp_path / "bad"
    with BagWriter(bag) as writer:
        speed = writer.add_topic("/speed", FLOAT64)
        for k in range(3):
            writer.write(speed, k * 5_000_000, b"\x00\x01\x00\x00" + struct.pack("<d", 0.5) + b"JUNKJUNK")
    result = run_surge_sil("replay", str(bag), "--delay", "0.1", env=ros_env)
    assert result.returncode == ExitCode.CORRUPT_BAG and "Traceback" not in result.stderr, result.stderr
    assert result.stderr.strip().splitlines()[-1] == (
        f"surge-sil replay: error: {bag}: /speed: the message at bag time 0 ns (20 bytes) cannot be "
        "published as std_msgs/msg/Float64 (Failed to publish: cannot publish data); its payload does not "
        "fit the type (leave the topic out with --topics)"
    )


@pytest.mark.timeout(60)
def test_replay_node_executable_with_ros_parameters_and_remapping(
    source_bag: Path, tmp_path: Path, ros_env: dict[str, str]
) -> None:
    out = tmp_path / "from_node"
    result = record_while(
        [
            sys.executable,
            "-m",
            "surge_sil.nodes.replay_node",
            "--ros-args",
            "-p",
            f"bag:={source_bag}",
            "-p",
            "rate:=4.0",
            "-p",
            "delay:=10.0",
            "-p",
            "topics:=[/surge/thrust_cmd]",
            "-r",
            "/surge/thrust_cmd:=/surge/other_cmd",
        ],
        out,
        ["/surge/other_cmd"],
        env=ros_env,
    )
    assert result.returncode == 0, result.stderr
    assert raw_messages(out)["/surge/other_cmd"] == raw_messages(source_bag)["/surge/thrust_cmd"]


def test_a_cut_short_bag_is_replayed_with_a_warning_line_not_a_python_warning(
    source_bag: Path, tmp_path: Path, ros_env: dict[str, str]
) -> None:
    """The reader's TruncatedBagWarning came out raw (``…/reader.py:561: TruncatedBagWarning: …``)."""
    [data] = source_bag.glob("*.mcap")
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data.read_bytes()[: data.stat().st_size * 2 // 3])
    result = run_surge_sil("replay", str(cut), "--rate", "100", "--delay", "0.1", env=ros_env)
    assert result.returncode == 0, result.stderr
    assert "TruncatedBagWarning" not in result.stderr
    assert result.stderr.startswith(f"surge-sil replay: warning: {cut}: MCAP file cut short"), result.stderr
