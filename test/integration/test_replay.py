"""`surge-sil replay` into a real recorder_node over loopback DDS: payloads arrive byte for byte, in order."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from rosbags.rosbag2 import Reader

from surge_sil.analysis.synthetic import write_signal_bag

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
