"""Errors of the tuning subpackage: all are ``SurgeSilError`` (the CLI prints one line and exits 2)."""

from __future__ import annotations

from surge_sil.core.errors import UnknownNameError
from surge_sil.errors import SurgeSilError

__all__ = ["TuningError", "TuningNameError"]


class TuningError(SurgeSilError):
    """A tuning request that cannot be carried out: bad bounds, weights, budget, grid or preset."""


class TuningNameError(TuningError, UnknownNameError):
    """An unknown method, scenario or mode name; the message lists the valid ones."""
