"""wave_node: the wave force d_k at the plant input (SPEC §3), keyed on simulated time.

For every clock tick on the sample grid (``tick_topic``, /clock by default) it publishes
d_k = Wave.value(t_k) on /surge/disturbance stamped t_k (0 N when the scenario has no wave, so the plant's
lockstep protocol is the same in every scenario); with ``lookahead`` L it keeps L samples ahead of the
tick (ClockDrivenSource). Off-grid clock ticks (e.g. from a bag player) are ignored.
"""

from __future__ import annotations

import sys
from typing import Any

from geometry_msgs.msg import WrenchStamped

from surge_sil.core.disturbances import Wave
from surge_sil.interface import TOPIC_DISTURBANCE
from surge_sil.interface.ranges import SEED_RANGE
from surge_sil.nodes.base import ClockDrivenSource, run_node
from surge_sil.nodes.parameters import declare, declare_config


class WaveNode(ClockDrivenSource):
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
            integer=SEED_RANGE,
        )
        expected = declare(
            self,
            "expected_subscribers",
            1,
            f"matched readers {TOPIC_DISTURBANCE} needs before the wave listens to its ticks",
            read_only=True,
            integer=(0, 1000),
        )
        self.wave = Wave(scenario.wave, seed)
        self.start_source(config, scenario.duration, WrenchStamped, TOPIC_DISTURBANCE, expected)
        wave = scenario.wave
        self.get_logger().info("no wave" if wave is None else f"{wave.model} wave, seed {seed}")

    def value_at(self, k: int) -> float:
        """d_k = Wave.value(t_k): the core's wave on the sample grid."""
        return self.wave.value(self.grid.time(k))


def main(args: list[str] | None = None) -> int:
    """Entry point of ``wave_node``."""
    return run_node(WaveNode, args)


if __name__ == "__main__":
    sys.exit(main())
