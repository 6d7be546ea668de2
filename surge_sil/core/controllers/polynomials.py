"""Exact polynomial algebra shared by the plant-inverting laws (mrc, imc) and pid.

Polynomials are numpy arrays, highest power first (the ``np.polymul``/``np.polyval`` convention).
"""

from __future__ import annotations

import numpy as np

from surge_sil.core.config import PlantConfig
from surge_sil.core.controllers.base import ContinuousController
from surge_sil.core.errors import DesignError
from surge_sil.core.lti import tf2ss

__all__ = ["controller_from_polynomials", "require_minimum_phase", "trim_polynomial"]


def trim_polynomial(p: np.ndarray) -> np.ndarray:
    """Drop exact leading zeros of a polynomial (highest power first)."""
    p = np.atleast_1d(np.asarray(p, dtype=float))
    nonzero = np.flatnonzero(p)
    return p[nonzero[0] :] if nonzero.size else np.zeros(1)


def require_minimum_phase(plant: PlantConfig, law: str) -> None:
    """Plant inversion needs num_T with all zeros in the open left half-plane."""
    zeros = np.roots(plant.thruster_num) if len(plant.thruster_num) > 1 else np.zeros(0)
    if np.any(zeros.real >= 0):
        raise DesignError(
            f"{law}: the plant has zeros {zeros} not in the left half-plane; it cannot be inverted"
        )


def controller_from_polynomials(
    law: str, params: dict[str, float], num: np.ndarray, den: np.ndarray
) -> ContinuousController:
    """C(s) = num/den, leading zeros trimmed, with a controllable-canonical realisation; refuses improper."""
    num, den = trim_polynomial(num), trim_polynomial(den)
    if num.size > den.size:
        raise DesignError(f"{law}: controller is improper")
    return ContinuousController(law=law, params=params, num=num, den=den, realisation=tf2ss(num, den))
