"""Parity, the central test: a lockstep graph run and the offline `sampled` simulation agree sample by sample.

All six presets run in one `surge-sil run --controller all --compose` process: composing changes how
messages travel, not what the nodes compute, and test_graph_run shows a composed bag identical to the
multi-process one (and the multi-process bag in parity), so six multi-process runs would only add
minutes of start-up to the 4-minute budget without testing anything more. A second, 2 s run does the
same with the matched pole-zero laws (Tustin and ZOH laws are the same realisation sampled two ways).

The run uses the committed example bags' scenario and seed, so it also checks that every message of
every preset (topic, log time, publish time, payload bytes) is still what bags/ holds: a refactoring of
the shell may change structure, never one byte the graph publishes (on another CPU family than bags/'s,
a value may differ in its last bits, see FOREIGN_CPU_REL).
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_typestore

from surge_sil.core.config import load_config
from surge_sil.core.simulate import simulate

pytestmark = pytest.mark.integration

SCENARIO, SEED = "noise_wave", 0  # the committed bags/ were recorded with these
COMMITTED_BAGS = Path(__file__).resolve().parents[2] / "bags"
PRESETS = tuple(load_config().controllers)
STORE = get_typestore(Stores.ROS2_JAZZY)


def series(bag: Path) -> dict[str, np.ndarray]:
    """Every recorded value by topic, deserialized with rosbags (independent of the package's reader)."""
    fields = {
        "/surge/true_speed": lambda m: m.twist.linear.x,
        "/surge/thrust_cmd": lambda m: m.wrench.force.x,
        "/surge/measured_speed": lambda m: m.twist.linear.x,
        "/surge/disturbance": lambda m: m.wrench.force.x,
    }
    values: dict[str, list[float]] = {topic: [] for topic in fields}
    with Reader(bag) as reader:
        connections = [c for c in reader.connections if c.topic in fields]
        for connection, _, payload in reader.messages(connections=connections):
            values[connection.topic].append(
                fields[connection.topic](STORE.deserialize_cdr(payload, connection.msgtype))
            )
    return {topic: np.array(v) for topic, v in values.items()}


#: The matched pole-zero laws run for this long [s]: parity is sample by sample from the first sample, and
#: 2 s of all six presets add ~3 s to the suite (the noise and wave are those of the full run's first 2 s).
MATCHED_DURATION = 2.0


def run_graph(root: Path, env: dict[str, str], *options: str) -> dict:
    """``surge-sil run --controller all --compose`` of SCENARIO, SEED into ``root``; its printed metrics."""
    result = subprocess.run(
        [
            sys.executable,
            "-m",
            "surge_sil.cli",
            "run",
            "--scenario",
            SCENARIO,
            "--controller",
            "all",
            "--compose",
            "--seed",
            str(SEED),
            "--bag",
            str(root),
            "--format",
            "json",
            *options,
        ],
        env=env,
        capture_output=True,
        text=True,
        timeout=170,
        check=False,
    )
    assert result.returncode == 0, result.stderr
    return json.loads(result.stdout)


@pytest.fixture(scope="module")
def composed_run(
    tmp_path_factory: pytest.TempPathFactory, module_ros_env: dict[str, str]
) -> tuple[Path, dict]:
    root = tmp_path_factory.mktemp("parity") / "bags"
    return root, run_graph(root, module_ros_env)


@pytest.fixture(scope="module")
def matched_run(
    tmp_path_factory: pytest.TempPathFactory, module_ros_env: dict[str, str]
) -> tuple[Path, dict]:
    root = tmp_path_factory.mktemp("parity_matched") / "bags"
    options = ("--duration", str(MATCHED_DURATION), "--discretization", "matched")
    return root, run_graph(root, module_ros_env, *options)


def assert_parity(root: Path, printed: dict, preset: str, method: str, duration: float | None) -> None:
    """The bag of ``preset`` and the metrics printed equal ``simulate(..., mode="sampled")``'s."""
    recorded = series(root / preset)
    offline = simulate(
        load_config(), SCENARIO, preset, mode="sampled", seed=SEED, method=method, duration=duration
    )
    for topic, expected in (
        ("/surge/true_speed", offline.y[0]),
        ("/surge/thrust_cmd", offline.u[0]),
        ("/surge/measured_speed", offline.y_m[0]),
        ("/surge/disturbance", offline.d[0]),
    ):
        assert recorded[topic].shape == expected.shape, topic
        assert np.max(np.abs(recorded[topic] - expected)) <= 1e-9 * np.ptp(expected), topic
    metrics = offline.metrics(None if duration is None else min(offline.scenario.window, duration))
    for key, value in printed[SCENARIO][preset].items():
        assert value == pytest.approx(float(metrics[key][0]), rel=1e-9, abs=1e-12), key


@pytest.mark.timeout(200)
@pytest.mark.parametrize("preset", PRESETS)
def test_lockstep_graph_matches_sampled_simulation(composed_run: tuple[Path, dict], preset: str) -> None:
    assert_parity(*composed_run, preset, "tustin", None)


@pytest.mark.timeout(60)
@pytest.mark.parametrize("preset", PRESETS)
def test_matched_graph_matches_sampled_simulation(matched_run: tuple[Path, dict], preset: str) -> None:
    assert_parity(*matched_run, preset, "matched", MATCHED_DURATION)


def raw_messages(bag: Path) -> list[tuple[str, int, int, bytes]]:
    """(topic, log time, publish time, payload) of every message, read with the mcap package."""
    (path,) = bag.glob("*.mcap")
    with path.open("rb") as stream:
        found = [
            (channel.topic, message.log_time, message.publish_time, bytes(message.data))
            for _, channel, message in make_reader(stream).iter_messages(log_time_order=False)
        ]
    return sorted(found, key=lambda item: (item[0], item[1]))


#: Where a payload is not the committed one byte for byte, its x value (the first of the six float64 that
#: end every stamped bench message) may differ by this much of the topic's range, and nothing else may.
#: OpenBLAS picks its kernels by CPU, so the designs and steps differ in the last bits between CPU
#: families: bags/ was recorded where AVX-512 kernels ran; on an AVX2 AMD EPYC (2026-12-17) 19-27 k of
#: each preset's 60,006 payloads differed, by at most 1.4e-14 of the range. A real change moves ~1e-6.
FOREIGN_CPU_REL = 1e-12
X_FIELD = slice(-48, -40)


def x_value(payload: bytes) -> float:
    """linear.x / force.x of a stamped bench message (the first of its last six float64)."""
    return float(np.frombuffer(payload[X_FIELD], "<f8")[0])


@pytest.mark.parametrize("preset", PRESETS)
def test_lockstep_bag_equals_committed_bag(composed_run: tuple[Path, dict], preset: str) -> None:
    root, _ = composed_run
    recorded, committed = raw_messages(root / preset), raw_messages(COMMITTED_BAGS / preset)
    assert len(recorded) == len(committed) == 60_006
    mismatches = [(a[:3], b[:3]) for a, b in zip(recorded, committed, strict=True) if a[:3] != b[:3]]
    assert not mismatches, f"{len(mismatches)} messages differ from bags/{preset}, first: {mismatches[0]}"
    ranges: dict[str, float] = {}
    for topic in {m[0] for m in committed if m[0] != "/clock"}:
        ranges[topic] = float(np.ptp([x_value(m[3]) for m in committed if m[0] == topic])) or 1.0
    for (topic, log_time, _, ours), (_, _, _, theirs) in zip(recorded, committed, strict=True):
        if ours == theirs:
            continue
        where = f"bags/{preset} {topic} at {log_time} ns"
        assert topic in ranges, f"{where}: payload differs"
        outside_x = (ours[: X_FIELD.start], ours[X_FIELD.stop :])
        assert outside_x == (theirs[: X_FIELD.start], theirs[X_FIELD.stop :]), f"{where}: payload differs"
        error = abs(x_value(ours) - x_value(theirs)) / ranges[topic]
        assert error <= FOREIGN_CPU_REL, f"{where}: x differs by {error:.2e} of the range"
