"""Errors raised by the offline core; every user-facing failure is a ``SurgeSilError`` (exit code 2)."""

from __future__ import annotations

from surge_sil.errors import SurgeSilError

__all__ = [
    "ConfigError",
    "DesignError",
    "MetricsError",
    "SimulationError",
    "SurgeSilError",
    "UnknownNameError",
]


class ConfigError(SurgeSilError):
    """A configuration file or value is missing, malformed or physically impossible."""

    def __init__(self, message: str, *, source: str | None = None, key: str | None = None) -> None:
        where = ", ".join(part for part in (source, f"key '{key}'" if key else None) if part)
        super().__init__(f"{where}: {message}" if where else message)
        self.source = source
        self.key = key


class UnknownNameError(SurgeSilError):
    """A preset, scenario, law or method name that does not exist; the message lists the valid ones."""

    def __init__(self, kind: str, name: str, valid: list[str] | tuple[str, ...]) -> None:
        super().__init__(f"unknown {kind} '{name}'; valid: {', '.join(sorted(valid))}")
        self.kind = kind
        self.name = name
        self.valid = tuple(valid)


class DesignError(SurgeSilError):
    """A controller design is improper, or it or its closed loop is unstable."""


class SimulationError(SurgeSilError):
    """A simulation request cannot be carried out (bad mode, window beyond the run, non-finite result)."""


class MetricsError(SurgeSilError):
    """Signals handed to the metrics cannot be evaluated (empty, mismatched or non-finite)."""
