"""Sensor fault injection: a seeded, reproducible schedule of NaN bursts and dropouts (sensor_node).

The schedule draws from a generator of its own, so switching faults on leaves the noise record unchanged.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from numpy.random import default_rng

from surge_sil.core.errors import ConfigError
from surge_sil.core.safety import real_number

__all__ = ["FAULT_PARAMETERS", "SensorFaults"]

#: Sensor fault-injection parameters (sensor_node): name -> (default, description). All off by default.
FAULT_PARAMETERS: dict[str, tuple[float | int, str]] = {
    "fault_nan_rate": (0.0, "NaN bursts started per second of simulated time (0 = off)"),
    "fault_nan_length": (5, "samples per NaN burst"),
    "fault_dropout_rate": (0.0, "dropouts (samples not published) started per second (0 = off)"),
    "fault_dropout_length": (5, "samples per dropout"),
    "fault_seed": (0, "seed of the fault schedule (its own generator: the noise record is unchanged)"),
}


class SensorFaults:
    """A seeded schedule of NaN bursts and dropouts, one decision per sensor sample, reproducible."""

    def __init__(
        self,
        dt: float,
        nan_rate: float = 0.0,
        nan_length: int = 5,
        dropout_rate: float = 0.0,
        dropout_length: int = 5,
        seed: int = 0,
    ) -> None:
        for key, rate in (("fault_nan_rate", nan_rate), ("fault_dropout_rate", dropout_rate)):
            rate = real_number(rate, key)
            if not 0.0 <= rate * dt <= 1.0:
                raise ConfigError(f"must be in [0, 1/dt] = [0, {1 / dt:g}], got {rate}", key=key)
        counts = (
            ("fault_nan_length", nan_length, 1),
            ("fault_dropout_length", dropout_length, 1),
            ("fault_seed", seed, 0),
        )
        for key, count, least in counts:
            if isinstance(count, bool) or not isinstance(count, int) or count < least:
                raise ConfigError(f"must be an integer >= {least}, got {count!r}", key=key)
        self._p_nan, self._p_drop = float(nan_rate) * dt, float(dropout_rate) * dt
        self._nan_length, self._drop_length = nan_length, dropout_length
        self._rng = default_rng(seed)
        self._nan_left = self._drop_left = 0
        self.nan_samples = self.dropped_samples = 0

    @property
    def active(self) -> bool:
        """True when any fault can occur."""
        return self._p_nan > 0.0 or self._p_drop > 0.0

    def next(self) -> str:
        """Decide the fate of the next sample: '' (publish as is), 'nan' (publish NaN) or 'drop' (skip)."""
        if not self.active:
            return ""
        start_nan, start_drop = self._rng.random(2) < (self._p_nan, self._p_drop)
        if self._drop_left == 0 and start_drop:
            self._drop_left = self._drop_length
        if self._nan_left == 0 and start_nan:
            self._nan_left = self._nan_length
        if self._drop_left:
            self._drop_left -= 1
            self.dropped_samples += 1
            return "drop"
        if self._nan_left:
            self._nan_left -= 1
            self.nan_samples += 1
            return "nan"
        return ""

    @classmethod
    def from_parameters(cls, dt: float, values: Mapping[str, Any]) -> SensorFaults:
        """Build from sensor-node parameter values (missing keys take their defaults)."""
        merged = {name: default for name, (default, _) in FAULT_PARAMETERS.items()}
        merged.update({key: value for key, value in values.items() if key in FAULT_PARAMETERS})
        return cls(
            dt,
            merged["fault_nan_rate"],
            merged["fault_nan_length"],
            merged["fault_dropout_rate"],
            merged["fault_dropout_length"],
            merged["fault_seed"],
        )
