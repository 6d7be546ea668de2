"""Controller laws: a registry of designers (pid, mrc, imc, entry points), design and discretisation.

Third parties add a law by exposing, in the entry-point group ``surge_sil.controllers``, a callable
``design(params, plant) -> ContinuousController`` (optionally with a ``PARAMETERS`` dict on its module).
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from importlib.metadata import entry_points

from surge_sil.core.config import ControllerSpec, PlantConfig
from surge_sil.core.controllers.base import ContinuousController, DiscreteController, check_design
from surge_sil.core.controllers.discretize import METHODS, discretize
from surge_sil.core.controllers.imc import design_imc
from surge_sil.core.controllers.mrc import design_mrc
from surge_sil.core.controllers.pid import design_pid
from surge_sil.core.errors import ConfigError, DesignError, UnknownNameError
from surge_sil.core.plant import plant_transfer_function

__all__ = [
    "METHODS",
    "ContinuousController",
    "DiscreteController",
    "available_laws",
    "design",
    "design_law",
    "discretize",
    "law_parameters",
    "validate_spec",
]

ENTRY_POINT_GROUP = "surge_sil.controllers"
Designer = Callable[[Mapping[str, float], PlantConfig], ContinuousController]
_BUILTIN: dict[str, Designer] = {"pid": design_pid, "mrc": design_mrc, "imc": design_imc}


def available_laws() -> dict[str, Designer]:
    """Built-in laws plus every law registered under the ``surge_sil.controllers`` entry-point group."""
    laws = dict(_BUILTIN)
    for entry in entry_points(group=ENTRY_POINT_GROUP):
        if entry.name not in laws:
            laws[entry.name] = entry.load()
    return laws


def law_parameters(law: str) -> dict[str, str]:
    """Parameter names (and descriptions) a law accepts, from its module's ``PARAMETERS``; {} if unknown."""
    designer = _designer(law)
    module = importlib.import_module(designer.__module__)
    return dict(getattr(module, "PARAMETERS", {}))


def _designer(law: str) -> Designer:
    if law in _BUILTIN:  # no entry-point scan on the hot path (it reads every installed distribution)
        return _BUILTIN[law]
    laws = available_laws()
    if law not in laws:
        raise UnknownNameError("controller law", law, list(laws))
    return laws[law]


def design_law(
    law: str, params: Mapping[str, float], plant: PlantConfig, name: str = ""
) -> ContinuousController:
    """Design a law for the plant and check controller and closed-loop stability."""
    designer = _designer(law)
    accepted = law_parameters(law)
    unknown = sorted(set(params) - set(accepted)) if accepted else []
    if unknown:
        raise DesignError(
            f"{name or law}: unknown parameter(s) {', '.join(unknown)} for law '{law}'; "
            f"valid: {', '.join(accepted)}"
        )
    ctrl = designer(params, plant)
    if name:
        ctrl = ContinuousController(
            ctrl.law,
            ctrl.params,
            ctrl.num,
            ctrl.den,
            ctrl.realisation,
            ctrl.integrator_state,
            name,
            ctrl.notes,
        )
    check_design(ctrl, *plant_transfer_function(plant))
    return ctrl


def design(spec: ControllerSpec, plant: PlantConfig) -> ContinuousController:
    """Design the preset ``spec`` for ``plant``."""
    return design_law(spec.law, spec.params, plant, spec.name)


def validate_spec(spec: ControllerSpec, plant: PlantConfig) -> None:
    """Config-time check of a preset: the message names the file and the preset's key."""
    try:
        design(spec, plant)
    except (DesignError, UnknownNameError) as error:
        raise ConfigError(str(error), source=spec.source, key=f"controllers.{spec.name}") from None
