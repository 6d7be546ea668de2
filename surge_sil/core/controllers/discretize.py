"""Continuous controller -> discrete law at the loop rate: Tustin (default), ZOH or matched pole-zero."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from surge_sil.core.controllers.base import ContinuousController, DiscreteController
from surge_sil.core.errors import DesignError, UnknownNameError
from surge_sil.core.laws import DISCRETIZATION_METHODS
from surge_sil.core.lti import StateSpace, sample_system, tf2ss

METHODS = DISCRETIZATION_METHODS
_ORIGIN = 1e-12


def discretize(ctrl: ContinuousController, dt: float, method: str = "tustin") -> DiscreteController:
    """Discrete-time law u_k = C_d(e_k) for sample period ``dt``; refuses an unstable result."""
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
    return DiscreteController(
        system, law=ctrl.law, method=method, name=ctrl.name, params=ctrl.params, integrator_state=integrator
    )


def _matched(ctrl: ContinuousController, dt: float) -> StateSpace:
    """Matched pole-zero mapping z = e^{sT}; zeros at infinity go to z = −1; gain matched at DC.

    Poles (zeros) at the origin are matched on s^k C(s) against ((z − 1)/T)^k C_d(z) at z = 1.
    """
    zeros, poles = ctrl.zeros, ctrl.poles
    k = int(np.sum(np.abs(poles) < _ORIGIN) - np.sum(np.abs(zeros) < _ORIGIN))
    zd = np.concatenate([np.exp(zeros * dt), -np.ones(poles.size - zeros.size)])
    num_d, den_d = np.real(np.poly(zd)), np.real(np.poly(np.exp(poles * dt)))
    c_num, c_den, d_num, d_den = ctrl.num, ctrl.den, num_d, den_d
    for _ in range(abs(k)):  # strip s^k and ((z − 1)/T)^k so both gains are finite at DC
        if k > 0:
            c_den, d_den = np.polydiv(c_den, [1.0, 0.0])[0], np.polydiv(d_den, [1.0, -1.0])[0] * dt
        else:
            c_num, d_num = np.polydiv(c_num, [1.0, 0.0])[0], np.polydiv(d_num, [1.0, -1.0])[0] * dt
    gain = (np.polyval(c_num, 0.0) / np.polyval(c_den, 0.0)) / (
        np.polyval(d_num, 1.0) / np.polyval(d_den, 1.0)
    )
    return replace(tf2ss(gain * num_d, den_d), dt=dt)
