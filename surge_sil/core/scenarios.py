"""A scenario's exogenous signals on the sample grid: reference r_k, wave d_k, noise n_k (SPEC §3)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from surge_sil.core.config import ScenarioConfig
from surge_sil.core.disturbances import SensorNoise, Wave
from surge_sil.core.errors import SimulationError

#: Samples (runs × samples per run) one offline batch holds: every sample of every signal is in memory, about
#: 120 bytes a sample with the simulation's states and outputs, so ~1.2 GB (one run: 14 h at the study's
#: 200 Hz). The nodes stream and are bound only by MAX_DURATION_S (1e7 s would be 2e9 samples).
MAX_BATCH_SAMPLES = 10_000_000


@dataclass(frozen=True)
class Exogenous:
    """Inputs of one batch of runs: ``t`` (N,), ``r`` (N,), ``d`` and ``n`` (runs, N)."""

    t: np.ndarray
    r: np.ndarray
    d: np.ndarray
    n: np.ndarray


def time_grid(samples: int, dt: float) -> np.ndarray:
    """t_k = k·dt, computed the way the nodes compute stamps (integer sample index times dt)."""
    return np.arange(samples) * dt


def exogenous(
    scenario: ScenarioConfig, dt: float, seeds: Sequence[int], samples: int | None = None
) -> Exogenous:
    """Reference step, wave force and sensor noise for each seed (noise n = σ·default_rng(seed) draws)."""
    samples = samples if samples is not None else scenario.samples(dt)
    if len(seeds) * samples > MAX_BATCH_SAMPLES:
        runs = f" × {len(seeds)} runs" if len(seeds) > 1 else ""
        raise SimulationError(
            f"scenario '{scenario.name}': {samples} samples (duration / dt + 1){runs} is more than an "
            f"offline run holds (at most {MAX_BATCH_SAMPLES}); shorten the duration or lower plant.rate_hz"
        )
    t = time_grid(samples, dt)
    r = np.full(samples, scenario.reference)
    d = np.stack([Wave(scenario.wave, seed).values(t) for seed in seeds])
    if scenario.noise_std > 0:
        n = np.stack([SensorNoise.record(scenario.noise_std, seed, samples) for seed in seeds])
    else:
        n = np.zeros((len(seeds), samples))
    return Exogenous(t=t, r=r, d=d, n=n)
