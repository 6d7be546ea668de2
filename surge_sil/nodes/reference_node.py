"""reference_node: the scenario's speed reference r_k, keyed on simulated time.

For every /clock tick on the sample grid it publishes r_k on /surge/reference stamped t_k: the
scenario's step (reference.step, or scenarios.<name>.reference) from t = 0, from rest.
"""

from __future__ import annotations

import sys
from typing import Any

from geometry_msgs.msg import TwistStamped
from rosgraph_msgs.msg import Clock

from surge_sil.nodes.common import (
    BENCH_QOS,
    TOPIC_CLOCK,
    TOPIC_REFERENCE,
    BenchNode,
    SampleGrid,
    StampedCodec,
    declare,
    declare_config,
    decode_clock,
    run_node,
)


class ReferenceNode(BenchNode):
    """Publishes the reference step on the sample grid of /clock."""

    def __init__(self, **node_kwargs: Any) -> None:
        super().__init__("reference_node", **node_kwargs)
        config = declare_config(self)
        scenario = config.scenario(
            declare(self, "scenario", "noise_wave", "scenario whose reference applies", read_only=True)
        )
        expected = declare(
            self,
            "expected_subscribers",
            1,
            "matched readers /surge/reference needs before the reference listens to /clock",
            read_only=True,
            integer=(0, 1000),
        )
        self.reference = scenario.reference
        self.grid = SampleGrid(config)
        self.codec = StampedCodec()
        self.last_sample = -1
        self.publisher = self.create_publisher(TwistStamped, TOPIC_REFERENCE, BENCH_QOS)
        self.open_when_matched([self.publisher], expected, self._listen)
        self.get_logger().info(f"reference step {self.reference:g} m/s at t = 0")

    def _listen(self) -> None:
        self.create_subscription(Clock, TOPIC_CLOCK, self._on_clock, BENCH_QOS, raw=True)

    def _on_clock(self, payload: bytes) -> None:
        stamp = decode_clock(payload)
        k = self.grid.index(stamp)
        if k is None or k <= self.last_sample:
            return
        self.last_sample = k
        self.follow_time(stamp)
        self.publisher.publish(self.codec.encode(stamp, self.reference))


def main(args: list[str] | None = None) -> int:
    """Entry point of ``reference_node``."""
    return run_node(ReferenceNode, args)


if __name__ == "__main__":
    sys.exit(main())
