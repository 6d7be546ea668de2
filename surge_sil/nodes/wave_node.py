"""wave_node: the wave force d_k at the plant input (SPEC §3), keyed on simulated time.

For every /clock tick on the sample grid it publishes d_k = Wave.value(t_k) on /surge/disturbance
stamped t_k (0 N when the scenario has no wave, so the plant's lockstep protocol is the same in every
scenario). Off-grid clock ticks (e.g. from a bag player) are ignored.
"""

from __future__ import annotations

import sys
from typing import Any

from geometry_msgs.msg import WrenchStamped
from rosgraph_msgs.msg import Clock

from surge_sil.core.disturbances import Wave
from surge_sil.nodes.common import (
    BENCH_QOS,
    TOPIC_CLOCK,
    TOPIC_DISTURBANCE,
    BenchNode,
    SampleGrid,
    StampedCodec,
    declare,
    declare_config,
    decode_clock,
    run_node,
)


class WaveNode(BenchNode):
    """Publishes the scenario's wave force on the sample grid of /clock."""

    def __init__(self, **node_kwargs: Any) -> None:
        super().__init__("wave_node", **node_kwargs)
        config = declare_config(self)
        scenario = config.scenario(
            declare(self, "scenario", "noise_wave", "scenario whose wave applies", read_only=True)
        )
        seed = declare(
            self,
            "seed",
            0,
            "seed of an irregular (JONSWAP) sea's phases",
            read_only=True,
            integer=(0, 2**63 - 1),
        )
        expected = declare(
            self,
            "expected_subscribers",
            1,
            "matched readers /surge/disturbance needs before the wave listens to /clock",
            read_only=True,
            integer=(0, 1000),
        )
        self.wave = Wave(scenario.wave, seed)
        self.grid = SampleGrid(config)
        self.codec = StampedCodec()
        self.last_sample = -1
        self.publisher = self.create_publisher(WrenchStamped, TOPIC_DISTURBANCE, BENCH_QOS)
        self.open_when_matched([self.publisher], expected, self._listen)
        wave = scenario.wave
        self.get_logger().info("no wave" if wave is None else f"{wave.model} wave, seed {seed}")

    def _listen(self) -> None:
        self.create_subscription(Clock, TOPIC_CLOCK, self._on_clock, BENCH_QOS, raw=True)

    def _on_clock(self, payload: bytes) -> None:
        stamp = decode_clock(payload)
        k = self.grid.index(stamp)
        if k is None or k <= self.last_sample:
            return
        self.last_sample = k
        self.follow_time(stamp)
        self.publisher.publish(self.codec.encode(stamp, self.wave.value(self.grid.time(k))))


def main(args: list[str] | None = None) -> int:
    """Entry point of ``wave_node``."""
    return run_node(WaveNode, args)


if __name__ == "__main__":
    sys.exit(main())
