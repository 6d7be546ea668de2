"""reference_node: the scenario's speed reference r_k, keyed on simulated time.

For every clock tick on the sample grid (``tick_topic``, /clock by default) it publishes r_k on
/surge/reference stamped t_k: the scenario's step (reference.step, or scenarios.<name>.reference) from
t = 0, from rest; with ``lookahead`` L it keeps L samples ahead of the tick (ClockDrivenSource; give the
controller the same ``reference_lookahead``).
"""

from __future__ import annotations

import sys
from typing import Any

from geometry_msgs.msg import TwistStamped

from surge_sil.interface import TOPIC_REFERENCE
from surge_sil.nodes.base import ClockDrivenSource, run_node
from surge_sil.nodes.parameters import declare, declare_config


class ReferenceNode(ClockDrivenSource):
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
            f"matched readers {TOPIC_REFERENCE} needs before the reference listens to its ticks",
            read_only=True,
            integer=(0, 1000),
        )
        self.reference = scenario.reference
        self.start_source(config, scenario.duration, TwistStamped, TOPIC_REFERENCE, expected)
        self.get_logger().info(f"reference step {self.reference:g} m/s at t = 0")

    def value_at(self, k: int) -> float:
        """The step: the same reference at every sample from t = 0."""
        return self.reference


def main(args: list[str] | None = None) -> int:
    """Entry point of ``reference_node``."""
    return run_node(ReferenceNode, args)


if __name__ == "__main__":
    sys.exit(main())
