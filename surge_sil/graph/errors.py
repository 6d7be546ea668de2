"""Errors of the graph launcher; all are SurgeSilErrors so the CLI prints them in one line."""

from __future__ import annotations

from surge_sil.bags.errors import BagExistsError
from surge_sil.errors import ExitCode, SurgeSilError

__all__ = ["BagExistsError", "GraphError"]


class GraphError(SurgeSilError):
    """The graph did not run to the end: a node failed, timed out or could not start."""

    exit_code = ExitCode.GRAPH_FAILED
