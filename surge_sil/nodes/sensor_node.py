"""sensor_node: the speed sensor, y_m,k = y_k + n_k with seeded noise (SPEC §3).

n_k comes from the core's SensorNoise(σ, seed): exactly one draw per sample, in sample order, keyed on
the stamp of y_k (out-of-order arrivals are buffered), so a seed fixes the record exactly as in the
offline simulator. Publishes /surge/measured_speed stamped t_k.

Fault injection (off by default; ``fault_*`` parameters, surge_sil.core.faults.SensorFaults): seeded NaN
bursts (y_m,k published as NaN) and dropouts (y_m,k not published) from a generator of their own, so the
noise record is unchanged. Dropouts stall a lockstep run by design (the plant's step timeout names the
topic); use them in real time.
"""

from __future__ import annotations

import math
import sys
from typing import Any

from geometry_msgs.msg import TwistStamped

from surge_sil.core.disturbances import SensorNoise
from surge_sil.core.errors import ConfigError
from surge_sil.core.faults import FAULT_PARAMETERS, SensorFaults
from surge_sil.interface import TOPIC_MEASURED_SPEED, TOPIC_TRUE_SPEED, StampedCodec
from surge_sil.interface.ranges import SEED_RANGE
from surge_sil.nodes.base import BenchNode, SampleGrid, StampJoin, run_node
from surge_sil.nodes.parameters import StartupParameterError, declare, declare_config
from surge_sil.nodes.wire import BENCH_QOS


class SensorNode(BenchNode):
    """Adds the scenario's seeded noise to the true speed, one draw per sample in stamp order."""

    def __init__(self, **node_kwargs: Any) -> None:
        super().__init__("sensor_node", **node_kwargs)
        config = declare_config(self)
        scenario = config.scenario(
            declare(self, "scenario", "noise_wave", "scenario whose noise σ applies", read_only=True)
        )
        seed = declare(
            self,
            "seed",
            0,
            "noise seed: numpy.random.default_rng(seed)",
            read_only=True,
            integer=SEED_RANGE,
        )
        expected = declare(
            self,
            "expected_subscribers",
            1,
            f"matched readers {TOPIC_MEASURED_SPEED} needs before the sensor listens",
            read_only=True,
            integer=(0, 1000),
        )
        self.declare_exit_after_sample()
        self.noise = SensorNoise(scenario.noise_std, seed)
        faults = {
            name: declare(self, name, default, text, read_only=True)
            for name, (default, text) in FAULT_PARAMETERS.items()
        }
        try:
            self.faults = SensorFaults.from_parameters(config.plant.dt, faults)
        except ConfigError as error:
            raise StartupParameterError(f"fault injection: {error}") from None
        self.grid = SampleGrid(config)
        self.codec = StampedCodec()
        self.join = StampJoin([TOPIC_TRUE_SPEED])
        self.publisher = self.create_publisher(TwistStamped, TOPIC_MEASURED_SPEED, BENCH_QOS)
        self.open_when_matched([self.publisher], expected, self._listen)
        self.get_logger().info(f"noise σ = {scenario.noise_std:g} m/s, seed {seed}")

    def _listen(self) -> None:
        self.create_subscription(TwistStamped, TOPIC_TRUE_SPEED, self._on_speed, BENCH_QOS, raw=True)

    def _on_speed(self, payload: bytes) -> None:
        stamp, speed = self.codec.decode(payload)
        k = self.grid.index(stamp)
        if k is None or not self.join.put(TOPIC_TRUE_SPEED, k, speed):
            self.get_logger().warning(
                f"ignoring true speed stamped {stamp} ns (off the grid or repeated)",
                throttle_duration_sec=1.0,
            )
            return
        while self.join.ready():
            k, (speed,) = self.join.take()
            self.follow_time(self.grid.stamp(k))
            measured = speed + self.noise.next()
            fault = self.faults.next()
            if fault != "drop":
                value = math.nan if fault == "nan" else measured
                self.send(self.publisher, self.codec.encode(self.grid.stamp(k), value))
            self.sent_sample(k)


def main(args: list[str] | None = None) -> int:
    """Entry point of ``sensor_node``."""
    return run_node(SensorNode, args)


if __name__ == "__main__":
    sys.exit(main())
