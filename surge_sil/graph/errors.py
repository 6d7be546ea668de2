"""Errors of the graph launcher; all are SurgeSilErrors so the CLI prints them in one line."""

from __future__ import annotations

from surge_sil.core.errors import SurgeSilError


class GraphError(SurgeSilError):
    """The graph did not run to the end: a node failed, timed out or could not start (exit code 3)."""

    exit_code = 3


class BagExistsError(SurgeSilError):
    """The bag directory already exists; runs never overwrite a bag."""
