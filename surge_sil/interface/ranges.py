"""Ranges of the run parameters the nodes declare: one home for their descriptors and for the CLI.

``surge-sil run`` checks its options against them so that a bad value is refused before any node starts.
"""

from __future__ import annotations

__all__ = ["DURATION_RANGE_S", "REAL_TIME_FACTOR_RANGE", "SEED_RANGE", "TIMEOUT_RANGE_S"]

#: Simulated time of a run [s]; a node's 0 stands for the scenario's own duration.
DURATION_RANGE_S = (0.0, 1e7)
#: Wall seconds the plant waits for one sample (``step_timeout``) or for the graph (``connect_timeout``).
TIMEOUT_RANGE_S = (1e-3, 3600.0)
#: Lockstep pacing, simulated s per wall s; 0 = as fast as possible.
REAL_TIME_FACTOR_RANGE = (0.0, 1e6)
#: Noise seeds: numpy.random.default_rng takes any integer >= 0, a ROS integer parameter is an int64.
SEED_RANGE = (0, 2**63 - 1)
