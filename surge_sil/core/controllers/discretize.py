"""Continuous controller -> discrete law at the loop rate: Tustin (default), ZOH or matched pole-zero."""

from __future__ import annotations

import numpy as np

from surge_sil.core.controllers.base import ContinuousController, DiscreteController
from surge_sil.core.errors import DesignError, UnknownNameError
from surge_sil.core.laws import DISCRETIZATION_METHODS
from surge_sil.core.lti import StateSpace, interconnect, sample_system, tf2ss

METHODS = DISCRETIZATION_METHODS
_ORIGIN = 1e-12


def discretize(
    ctrl: ContinuousController, dt: float, method: str = "tustin", *, plant: StateSpace | None = None
) -> DiscreteController:
    """Discrete-time law u_k = C_d(e_k) for sample period ``dt``; refuses an unstable result.

    With ``plant`` (the plant sampled at ``dt``) it also refuses a law whose sampled loop is unstable.
    """
    if method not in METHODS:
        raise UnknownNameError("discretization method", method, METHODS)
    if not dt > 0:
        raise DesignError(f"sample period must be > 0, got {dt}")
    integrator = ctrl.integrator_state
    if ctrl.realisation.order == 0:
        system = StateSpace(np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), ctrl.realisation.d, dt)
    elif method == "matched":
        system = _matched(ctrl, dt)
        integrator = None
    else:
        system = sample_system(ctrl.realisation, dt, method)
    if system.order:
        radius = np.abs(np.linalg.eigvals(system.a))
        if np.any(radius > 1 + 1e-9):
            raise DesignError(
                f"{ctrl.name or ctrl.law}: discrete controller is unstable at dt={dt:g} s ({method})"
            )
    if plant is not None:
        _check_sampled_loop(ctrl, system, plant, method)
    return DiscreteController(
        system, law=ctrl.law, method=method, name=ctrl.name, params=ctrl.params, integrator_state=integrator
    )


def _check_sampled_loop(ctrl: ContinuousController, law: StateSpace, plant: StateSpace, method: str) -> None:
    """Refuse a law whose loop with the sampled ``plant`` has a pole on or outside the unit circle."""
    radius = float(np.max(np.abs(np.linalg.eigvals(interconnect(plant, law).a))))
    if not radius < 1:
        raise DesignError(
            f"{ctrl.name or ctrl.law}: sampled closed loop is unstable at plant.rate_hz {1 / plant.dt:g} Hz "
            f"with {method} (poles' radius {radius:.4g}; stable needs < 1)"
        )


def _matched(ctrl: ContinuousController, dt: float) -> StateSpace:
    """Matched pole-zero mapping z = e^{sT}; zeros at infinity go to z = −1; gain matched at DC.

    Realised as the Tustin sampling of the law with poles and zeros w = (2/T)·tanh(sT/2), whose image is
    z = e^{sT} (and w = ∞ is z = −1): the Tustin law's well-conditioned form, where a companion form in z,
    with poles near z = 1, lost ~1e-8 to rounding. Roots at the origin are matched on s^k C(s) at s = 0.
    """
    zeros, poles = ctrl.zeros, ctrl.poles
    gain = ctrl.num[0] / ctrl.den[0] * np.prod(_dc_ratio(zeros, dt)) / np.prod(_dc_ratio(poles, dt))
    num, den = np.real(gain * np.poly(_warped(zeros, dt))), np.real(np.poly(_warped(poles, dt)))
    return sample_system(tf2ss(num, den), dt, "tustin")


def _warped(roots: np.ndarray, dt: float) -> np.ndarray:
    """Roots s mapped to the Tustin plane: w = (2/T)·tanh(sT/2), the w whose Tustin image is z = e^{sT}."""
    return 2.0 / dt * np.tanh(roots * dt / 2.0)


def _dc_ratio(roots: np.ndarray, dt: float) -> np.ndarray:
    """s/w for each root (1 at the origin): the factor by which (0 − s) differs from (0 − w) at DC."""
    origin = np.abs(roots) < _ORIGIN
    half = np.where(origin, 1.0, roots * dt / 2.0)
    return np.where(origin, 1.0, half / np.tanh(half))
