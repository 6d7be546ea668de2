"""Ranges of the run parameters the nodes declare, and the reader wait nodes and supervisors share.

``surge-sil run`` and ``campaign`` check their values against them (``out_of_range`` says why a value is
not in one), so that a bad value is refused before any node starts.
"""

from __future__ import annotations

import math

__all__ = [
    "DURATION_RANGE_S",
    "LAST_SAMPLE_RANGE",
    "READER_STALL_S",
    "REAL_TIME_FACTOR_RANGE",
    "SEED_RANGE",
    "TIMEOUT_RANGE_S",
    "out_of_range",
]

#: Simulated time of a run [s]; a node's 0 stands for the scenario's own duration.
DURATION_RANGE_S = (0.0, 1e7)
#: Wall seconds the plant waits for one sample (``step_timeout``) or for the graph (``connect_timeout``).
TIMEOUT_RANGE_S = (1e-3, 3600.0)
#: Lockstep pacing, simulated s per wall s; 0 = as fast as possible.
REAL_TIME_FACTOR_RANGE = (0.0, 1e6)
#: Noise seeds: numpy.random.default_rng takes any integer >= 0, a ROS integer parameter is an int64.
SEED_RANGE = (0, 2**63 - 1)
#: A node's ``exit_after_sample``: the run's last sample index, or -1 (the node runs until stopped).
LAST_SAMPLE_RANGE = (-1, 2**63 - 1)
#: Longest a node waits for a reader that is too slow or stuck: for room in a full writer queue, or for
#: the run's last samples to be taken before it exits [s]. A supervisor gives a node that long on top.
READER_STALL_S = 30.0


def out_of_range(
    name: str, value: float, bounds: tuple[float, float], *, above_low: bool = False, unit: str = ""
) -> str | None:
    """Why ``value`` is not in ``bounds`` (NaN and infinity never are), naming it and the range, else None.

    ``above_low``: the low end itself is out too (a duration of 0 s). An infinite high end is open.
    """
    low, high = bounds
    if (low < value if above_low else low <= value) and value <= high and value != math.inf:
        return None
    relation = f"{'>' if above_low else '>='} {_shown(low)}"
    if math.isfinite(high):
        relation += f" and <= {_shown(high)}"
    else:
        relation = f"a finite number {relation}"
    return f"{name} must be {relation}{unit}, got {_shown(value)}"


def _shown(number: float) -> str:
    """An integer in full (a seed's bound), any other number as %g."""
    return str(number) if isinstance(number, int) else f"{number:g}"
