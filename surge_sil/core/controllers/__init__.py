"""Controller laws: the designers (pid, mrc, imc, entry points), design-time checks and discretisation.

Law names and their parameters are in ``surge_sil.core.laws`` (read by config validation without any
design code); a third-party law plugs in there by entry point. ``validate_designs`` is the design-time
check of a loaded config: callers that must refuse an undesignable preset up front call it explicitly.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping

from surge_sil.core.config import ControllerSpec, PlantConfig, SilConfig
from surge_sil.core.controllers.base import ContinuousController, DiscreteController, check_design
from surge_sil.core.controllers.discretize import METHODS, discretize
from surge_sil.core.controllers.imc import design_imc
from surge_sil.core.controllers.mrc import design_mrc
from surge_sil.core.controllers.pid import design_pid
from surge_sil.core.errors import ConfigError, DesignError, UnknownNameError
from surge_sil.core.laws import check_parameter_names, law_parameters, plugin_designer, plugin_designers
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
    "validate_designs",
    "validate_spec",
]

Designer = Callable[[Mapping[str, float], PlantConfig], ContinuousController]
_BUILTIN: dict[str, Designer] = {"pid": design_pid, "mrc": design_mrc, "imc": design_imc}


def available_laws() -> dict[str, Designer]:
    """Built-in laws plus every law registered under the ``surge_sil.controllers`` entry-point group."""
    return {**_BUILTIN, **plugin_designers()}


def _designer(law: str) -> Designer:
    if law in _BUILTIN:  # no entry-point scan on the hot path (it reads every installed distribution)
        return _BUILTIN[law]
    return plugin_designer(law)


def design_law(
    law: str, params: Mapping[str, float], plant: PlantConfig, name: str = ""
) -> ContinuousController:
    """Design a law for the plant and check controller and closed-loop stability."""
    designer = _designer(law)
    check_parameter_names(law, params, name or law)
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
    """Design-time check of a preset: the message names the file and the preset's key."""
    try:
        design(spec, plant)
    except (DesignError, UnknownNameError) as error:
        raise ConfigError(str(error), source=spec.source, key=f"controllers.{spec.name}") from None


def validate_designs(config: SilConfig) -> None:
    """Design every preset once; a preset that cannot be designed raises ConfigError naming file and key."""
    for spec in config.controllers.values():
        validate_spec(spec, config.plant)
