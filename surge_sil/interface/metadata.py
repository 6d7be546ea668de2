"""Run metadata: what a bag says about the run that made it, as rosbag2 ``custom_data`` strings.

``surge-sil run``, the launch file, the recorder, replay regression, the analyzer and the HTML report
all read and write these keys through ``RunMetadata``; none spells a ``surge_sil.*`` key itself.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, fields
from typing import Any

__all__ = ["METADATA_PREFIX", "RunMetadata", "parse_number"]

#: Prefix of every key this package writes into a bag's custom_data.
METADATA_PREFIX = "surge_sil."


def _text(value: object) -> str:
    """A value as its custom_data string: numbers in shortest round-trip form, text as it is."""
    return value if isinstance(value, str) else repr(value)


def parse_number(text: str | None) -> float | None:
    """A finite number given as text, None when absent or not a finite number."""
    if text is None:
        return None
    try:
        value = float(text)
    except ValueError:
        return None
    return value if math.isfinite(value) else None


@dataclass(frozen=True)
class RunMetadata:
    """The run-metadata fields a bench bag carries; every field is optional (foreign bags have none)."""

    scenario: str | None = None
    controller: str | None = None
    controller_params: str | None = None  # JSON object: {"law": ..., parameter: value}
    seed: str | None = None
    dt: str | None = None
    mode: str | None = None
    discretization: str | None = None
    reference: str | None = None
    window: str | None = None
    version: str | None = None

    @classmethod
    def names(cls) -> tuple[str, ...]:
        """Field names, in the order they are written."""
        return tuple(f.name for f in fields(cls))

    @classmethod
    def key(cls, name: str) -> str:
        """The custom_data key of field ``name``."""
        if name not in cls.names():
            raise KeyError(name)
        return METADATA_PREFIX + name

    @classmethod
    def of(cls, **values: Any) -> RunMetadata:
        """Metadata from Python values (numbers kept in round-trip form); None and "" mean absent."""
        return cls(**{k: None if v is None or v == "" else _text(v) for k, v in values.items()})

    def to_custom_data(self) -> dict[str, str]:
        """The rosbag2 custom_data entries of the fields that are set."""
        return {self.key(f): value for f in self.names() if (value := getattr(self, f)) is not None}

    @classmethod
    def from_custom_data(cls, custom: dict[str, str]) -> RunMetadata:
        """Read the fields back from a bag's custom_data (other keys are ignored)."""
        return cls(**{name: custom.get(METADATA_PREFIX + name) for name in cls.names()})

    @property
    def window_s(self) -> float | None:
        """The recorded evaluation window [s], None when absent or not a number."""
        return parse_number(self.window)

    @property
    def reference_level(self) -> float | None:
        """The recorded reference step [m/s], None when absent or not a number."""
        return parse_number(self.reference)

    @property
    def dt_s(self) -> float | None:
        """The recorded sample period [s], None when absent or not a number."""
        return parse_number(self.dt)

    def parameters(self) -> dict[str, Any]:
        """The controller parameters as a dict ({} when absent or not a JSON object)."""
        try:
            value = json.loads(self.controller_params or "{}")
        except json.JSONDecodeError:
            return {}
        return value if isinstance(value, dict) else {}
