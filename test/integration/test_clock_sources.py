"""wave_node driven by this test's ticks: each tick's own sample, or a lookahead up to the run's end.

A real wave_node process over loopback DDS; the test publishes /clock like the plant (or a bag player
with a sparse clock) would and records what the node publishes on /surge/disturbance.
"""

from __future__ import annotations

import subprocess
import sys
import time

import pytest
import rclpy
from geometry_msgs.msg import WrenchStamped
from rclpy.context import Context
from rclpy.event_handler import PublisherEventCallbacks
from rclpy.node import Node
from rosgraph_msgs.msg import Clock

from surge_sil.core.config import default_config_files
from surge_sil.interface import (
    TOPIC_CLOCK,
    TOPIC_DISTURBANCE,
    TOPIC_LOCKSTEP_TICKS,
    StampedCodec,
    encode_clock,
)
from surge_sil.nodes.wire import BENCH_QOS

pytestmark = pytest.mark.integration

DT_NS = 5_000_000


def spin_until(executor: rclpy.executors.Executor, done, timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if done():
            return True
        executor.spin_once(timeout_sec=0.01)
    return done()


def disturbance_stamps(
    ros_env: dict[str, str], ticks: list[int], answers: tuple[int, int], **parameters: object
) -> list[int]:
    """Start wave_node with ``parameters``, tick /clock at samples ``ticks``; the samples it published.

    ``answers`` = (n1, n): the first tick is repeated (the node ignores repeats) until n1 samples have come,
    so the node's /clock reader has surely matched before the other ticks; then up to 20 s (a loaded host)
    for all n samples, and 0.5 s more for any extra.
    """
    args = [sys.executable, "-m", "surge_sil.nodes.wave_node", "--ros-args"]
    for path in default_config_files():
        args += ["--params-file", str(path)]
    for key, value in {"scenario": "noise_wave", "use_sim_time": True, **parameters}.items():
        args += ["-p", f"{key}:={str(value).lower() if isinstance(value, bool) else value}"]
    wave = subprocess.Popen(args, env=ros_env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    context = Context()
    rclpy.init(context=context)
    try:
        node = Node("clock_source_probe", context=context)
        executor = rclpy.executors.SingleThreadedExecutor(context=context)
        executor.add_node(node)
        stamps: list[int] = []
        node.create_subscription(
            WrenchStamped, TOPIC_DISTURBANCE, lambda raw: stamps.append(StampedCodec.decode(raw)[0] // DT_NS),
            BENCH_QOS, raw=True,
        )  # fmt: skip
        matched: list[int] = []  # DDS-level matches of the /clock writer: graph discovery can come first
        events = PublisherEventCallbacks(matched=lambda status: matched.append(status.current_count))
        topic = str(parameters.get("tick_topic", TOPIC_CLOCK))
        clock = node.create_publisher(Clock, topic, BENCH_QOS, event_callbacks=events)
        assert spin_until(executor, lambda: bool(matched) and matched[-1] >= 1, 30), "wave never listened"
        first_answers, all_answers = answers
        deadline = time.monotonic() + 20
        while len(stamps) < first_answers and time.monotonic() < deadline:
            clock.publish(encode_clock(ticks[0] * DT_NS))
            spin_until(executor, lambda: len(stamps) >= first_answers, 0.05)
        for k in ticks[1:]:
            clock.publish(encode_clock(k * DT_NS))
            spin_until(executor, lambda: False, 0.05)
        spin_until(executor, lambda: len(stamps) >= all_answers, 20)
        spin_until(executor, lambda: False, 0.5)
        return stamps
    finally:
        wave.send_signal(2)
        wave.communicate(timeout=15)
        context.try_shutdown()


@pytest.mark.timeout(60)
def test_without_lookahead_each_tick_gets_its_own_sample_only(ros_env: dict[str, str]) -> None:
    """A sparse clock (a bag player's) gets just its ticks answered; repeated and older ones are ignored."""
    ticks = [0, 5, 5, 10, 3]
    assert disturbance_stamps(ros_env, ticks, answers=(1, 3)) == [0, 5, 10]


@pytest.mark.timeout(60)
@pytest.mark.parametrize("tick_topic", [TOPIC_CLOCK, TOPIC_LOCKSTEP_TICKS])
def test_lookahead_runs_ahead_of_the_ticks_and_stops_at_the_last_sample(
    ros_env: dict[str, str], tick_topic: str
) -> None:
    """Lookahead 3 in a 0.05 s run (samples 0..10): 0..3 at once, 3 ahead of each tick, never past 10.

    The same from /clock and from the plant's sparse lockstep ticks (``tick_topic``, what surge-sil run sets).
    """
    stamps = disturbance_stamps(
        ros_env, [1, 4, 9], answers=(5, 11), lookahead=3, duration=0.05, tick_topic=tick_topic
    )
    assert stamps == list(range(11))
