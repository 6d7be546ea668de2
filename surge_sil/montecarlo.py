"""Monte-Carlo metrics over many seeds, cut into fixed slices that run on a ``ParallelMap``.

Shared by ``surge-sil simulate`` and ``surge-sil reproduce``; results never depend on the worker count,
because the slices are fixed (``SEED_CHUNK`` seeds each) and reassembled in seed order.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from surge_sil.core.config import SilConfig
from surge_sil.core.metrics import summarize
from surge_sil.core.simulate import simulate
from surge_sil.parallel import ParallelMap

__all__ = [
    "MAX_RUNS",
    "SEED_CHUNK",
    "MetricsJob",
    "batched_metrics",
    "monte_carlo",
    "seed_slices",
    "summarise_runs",
]

#: Seeds per work item: fixed, so results never depend on how many workers share the items.
SEED_CHUNK = 25
#: Most runs one command takes: its seeds and each run's metrics stay in memory, and a million runs of a
#: 50 s scenario already take hours.
MAX_RUNS = 1_000_000


@dataclass(frozen=True)
class MetricsJob:
    """One picklable work item: the batched metrics of one preset over a slice of seeds."""

    config: SilConfig
    scenario: str
    preset: str
    mode: str
    method: str
    seeds: tuple[int, ...]
    duration: float | None
    window: float | None

    def __call__(self) -> dict[str, np.ndarray]:
        """Simulate the slice and return its metrics arrays."""
        result = simulate(
            self.config,
            self.scenario,
            self.preset,
            mode=self.mode,
            method=self.method,
            seeds=self.seeds,
            duration=self.duration,
        )
        return result.metrics(self.window)


def _run_job(job: MetricsJob) -> dict[str, np.ndarray]:
    return job()


def batched_metrics(mapper: ParallelMap, jobs: list[MetricsJob]) -> list[dict[str, np.ndarray]]:
    """Run jobs (each already one slice) on ``mapper`` and return their metrics in order."""
    return mapper.map(_run_job, jobs)


def seed_slices(seeds: Sequence[int]) -> list[tuple[int, ...]]:
    """Cut seeds into fixed-size slices of ``SEED_CHUNK``."""
    return [tuple(seeds[i : i + SEED_CHUNK]) for i in range(0, len(seeds), SEED_CHUNK)]


def monte_carlo(
    mapper: ParallelMap,
    config: SilConfig,
    scenario: str,
    presets: Sequence[str],
    seeds: Sequence[int],
    *,
    mode: str,
    method: str = "tustin",
    duration: float | None = None,
    window: float | None = None,
) -> dict[str, dict[str, np.ndarray]]:
    """Preset -> metric -> values over ``seeds`` (in seed order), computed in fixed slices on ``mapper``."""
    jobs = [
        MetricsJob(config, scenario, preset, mode, method, piece, duration, window)
        for preset in presets
        for piece in seed_slices(seeds)
    ]
    parts = batched_metrics(mapper, jobs)
    per_preset = len(seed_slices(seeds))
    out: dict[str, dict[str, np.ndarray]] = {}
    for index, preset in enumerate(presets):
        chunk = parts[index * per_preset : (index + 1) * per_preset]
        out[preset] = {key: np.concatenate([np.atleast_1d(p[key]) for p in chunk]) for key in chunk[0]}
    return out


def summarise_runs(values: dict[str, np.ndarray]) -> dict[str, Any]:
    """One run's metrics as floats, several runs' as mean/std pairs."""
    if next(iter(values.values())).size == 1:
        return {key: float(np.asarray(value)[0]) for key, value in values.items()}
    return summarize(values)
