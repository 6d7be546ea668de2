"""Exogenous inputs: the wave force at the plant input and the seeded speed-sensor noise (SPEC §3)."""

from __future__ import annotations

import numpy as np
from numpy.random import default_rng  # not numpy's lazy attribute: a fork server imports it once

from surge_sil.core.config import WaveConfig

#: Extra seed word so a JONSWAP sea's phases never share a stream with the sensor noise of the same seed.
WAVE_STREAM = 0x57A7E
#: A sea of many components is summed over at most this many (time, component) pairs at a time (~128 MB
#: of phases): memory stays bounded however long the run; below it the arithmetic is one block, as it was.
WAVE_BLOCK_ELEMENTS = 2**24


class Wave:
    """Wave force d(t) [N]: A sin(2π f t + φ), or a seeded JONSWAP sum of harmonics."""

    def __init__(self, config: WaveConfig | None, seed: int = 0) -> None:
        self.config = config
        self._amplitudes = self._frequencies = self._phases = np.zeros(0)
        if config is None:
            return
        if config.model == "regular":
            self._amplitudes = np.array([config.amplitude])
            self._frequencies = np.array([config.frequency])
            self._phases = np.array([config.phase])
        else:
            self._amplitudes, self._frequencies, self._phases = jonswap_components(config, seed)

    def value(self, t: float) -> float:
        """d(t) at one time [s]."""
        return float(self.values(np.array([t]))[0])

    def values(self, t: np.ndarray) -> np.ndarray:
        """d(t) on an array of times (same arithmetic as ``value``, so node and offline agree)."""
        t = np.asarray(t, dtype=float)
        if self._amplitudes.size == 0:
            return np.zeros_like(t)
        if self._amplitudes.size == 1:
            return self._amplitudes[0] * np.sin(2 * np.pi * self._frequencies[0] * t + self._phases[0])
        rows = max(1, WAVE_BLOCK_ELEMENTS // self._amplitudes.size)
        if t.size <= rows:
            return self._harmonics(t)
        flat = t.reshape(-1)  # times x components at a time would not fit: a block of times at a time
        blocks = [self._harmonics(flat[start : start + rows]) for start in range(0, flat.size, rows)]
        return np.concatenate(blocks).reshape(t.shape)

    def _harmonics(self, t: np.ndarray) -> np.ndarray:
        phase = 2 * np.pi * np.multiply.outer(t, self._frequencies) + self._phases
        return np.sin(phase) @ self._amplitudes


def jonswap_components(config: WaveConfig, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Harmonic amplitudes, frequencies [Hz] and random phases sampling a JONSWAP spectrum.

    The spectrum shape is scaled so the force's significant amplitude (2·std) equals
    ``jonswap_hs_force``; the phases come from ``default_rng([WAVE_STREAM, seed])`` so a seed fixes the sea.
    """
    fp, gamma, n = config.jonswap_peak_frequency, config.jonswap_gamma, config.jonswap_components
    f = np.linspace(0.5 * fp, 4.0 * fp, n)
    df = f[1] - f[0]
    sigma = np.where(f <= fp, 0.07, 0.09)
    shape = f**-5 * np.exp(-1.25 * (fp / f) ** 4) * gamma ** np.exp(-((f - fp) ** 2) / (2 * sigma**2 * fp**2))
    amplitudes = np.sqrt(2 * shape * df)
    std = np.sqrt(np.sum(amplitudes**2) / 2)
    amplitudes *= (config.jonswap_hs_force / 2) / std
    phases = default_rng([WAVE_STREAM, seed]).uniform(0, 2 * np.pi, n)
    return amplitudes, f, phases


class SensorNoise:
    """White speed-sensor noise: one N(0, σ²) draw per sensor step from ``default_rng(seed)``."""

    def __init__(self, std: float, seed: int) -> None:
        self.std = std
        self.seed = seed
        self._rng = default_rng(seed)

    def next(self) -> float:
        """The next sample n_k (draws even when σ = 0, so the stream position tracks the step)."""
        return float(self.std * self._rng.standard_normal())

    @staticmethod
    def record(std: float, seed: int, samples: int) -> np.ndarray:
        """The whole record n_0 … n_{N-1} that ``samples`` calls of ``next`` would give."""
        return std * default_rng(seed).standard_normal(samples)
