"""Controller law names and the parameters each accepts, apart from their design code.

Config validation and the nodes' parameter declarations read this table; ``surge_sil.core.controllers``
holds the designers. A third-party law registers a callable ``design(params, plant) -> ContinuousController``
in the entry-point group ``surge_sil.controllers``, optionally with a ``PARAMETERS`` dict (name ->
description) on its module; a built-in name wins over an entry point of the same name.
"""

from __future__ import annotations

import importlib
import os
import sys
from collections.abc import Callable, Iterable
from functools import cache
from typing import TYPE_CHECKING, Any

from surge_sil.core.errors import DesignError, UnknownNameError

if TYPE_CHECKING:
    from importlib.metadata import EntryPoint

__all__ = [
    "BUILTIN_LAWS",
    "DISCRETIZATION_METHODS",
    "DISCRETIZATION_NAMES",
    "ENTRY_POINT_GROUP",
    "check_parameter_names",
    "law_parameters",
    "plugin_designer",
    "plugin_designers",
    "plugin_entries",
]

ENTRY_POINT_GROUP = "surge_sil.controllers"
#: Continuous -> discrete mappings of a controller (core.controllers.discretize); here, without numpy, for
#: the command lines that offer them as choices, with the names a report prints.
DISCRETIZATION_NAMES = {"tustin": "Tustin", "zoh": "ZOH", "matched": "matched pole-zero"}
DISCRETIZATION_METHODS = tuple(DISCRETIZATION_NAMES)

#: The built-in laws: name -> {parameter name: description}.
BUILTIN_LAWS: dict[str, dict[str, str]] = {
    "pid": {
        "kp": "proportional gain",
        "ki": "integral gain [1/s]",
        "kd": "derivative gain [s]",
        "tf": "derivative filter time constant [s] (> 0)",
    },
    "mrc": {
        "zeta": "reference-model damping ratio (> 0)",
        "wn": "reference-model natural frequency [rad/s] (> 0)",
        "tau_f": "properness roll-off time constant [s] (> 0)",
    },
    "imc": {
        "lambda": "IMC filter time constant [s] (> 0)",
        "order": "IMC filter order n (whole number >= 1)",
    },
}


def plugin_entries() -> tuple[EntryPoint, ...]:
    """The entry points of the group, read once per state of ``sys.path`` (its entries and their mtimes).

    Reading them opens every installed distribution (~50 ms with 150 of them). An install or removal
    changes its directory's mtime, as ``importlib.metadata``'s own lookup cache assumes, so it shows.
    """
    return _entries(_path_state())


def _path_state() -> tuple[tuple[str, int], ...]:
    """Each ``sys.path`` entry with its mtime (-1: missing), the key of the entry-point cache."""
    state = []
    for entry in sys.path:
        try:
            state.append((entry, os.stat(entry or ".").st_mtime_ns))
        except OSError:
            state.append((entry, -1))
    return tuple(state)


@cache
def _entries(path_state: tuple[tuple[str, int], ...]) -> tuple[EntryPoint, ...]:
    from importlib.metadata import entry_points  # lazy: ~25 ms of imports that built-in laws never need

    return tuple(entry_points(group=ENTRY_POINT_GROUP))


def plugin_designers() -> dict[str, Callable[..., Any]]:
    """Designers registered in the entry-point group by law name (built-in names left out, first one wins)."""
    designers: dict[str, Callable[..., Any]] = {}
    for entry in plugin_entries():
        if entry.name not in BUILTIN_LAWS and entry.name not in designers:
            designers[entry.name] = entry.load()
    return designers


def plugin_designer(law: str) -> Callable[..., Any]:
    """The entry-point designer of ``law``; an unknown name lists every valid one."""
    designers = plugin_designers()  # reads every installed distribution: built-in laws never come here
    if law not in designers:
        raise UnknownNameError("controller law", law, [*BUILTIN_LAWS, *designers])
    return designers[law]


def law_parameters(law: str) -> dict[str, str]:
    """Parameter names (and descriptions) a law accepts; {} for a plug-in without ``PARAMETERS``."""
    if law in BUILTIN_LAWS:
        return dict(BUILTIN_LAWS[law])
    module = importlib.import_module(plugin_designer(law).__module__)
    return dict(getattr(module, "PARAMETERS", {}))


def check_parameter_names(law: str, names: Iterable[str], label: str) -> None:
    """Refuse a parameter the law does not accept (DesignError listing the valid ones); unknown law too."""
    accepted = law_parameters(law)
    unknown = sorted(set(names) - set(accepted)) if accepted else []
    if unknown:
        raise DesignError(
            f"{label}: unknown parameter(s) {', '.join(unknown)} for law '{law}'; "
            f"valid: {', '.join(accepted)}"
        )
