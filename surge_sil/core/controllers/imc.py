"""Internal model control: C = Q / ((1 − Q) G⁻), Q = 1/(λs + 1)ⁿ, by exact polynomial algebra.

G is minimum phase here, so G⁻ = G. (λs + 1)ⁿ − 1 = s·p(s) exactly, and the plant integrator
cancels: C = m den_T / (num_T · p(s)) — 4th order for n = 3 (numerical minreal leaves 7).
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from surge_sil.core.config import PlantConfig
from surge_sil.core.controllers.base import ContinuousController
from surge_sil.core.controllers.polynomials import controller_from_polynomials, require_minimum_phase
from surge_sil.core.errors import DesignError


def imc_filter(lam: float, order: int) -> tuple[np.ndarray, np.ndarray]:
    """Q(s) = 1/(λs + 1)ⁿ as (num, den)."""
    den = np.array([1.0])
    for _ in range(order):
        den = np.polymul(den, [lam, 1.0])
    return np.array([1.0]), den


def design_imc(params: Mapping[str, float], plant: PlantConfig) -> ContinuousController:
    """IMC feedback law for the plant."""
    if "lambda" not in params:
        raise DesignError("imc: missing parameter 'lambda'")
    lam = float(params["lambda"])
    order = float(params.get("order", 3))
    if lam <= 0:
        raise DesignError(f"imc: lambda must be > 0, got {lam:g}")
    if order < 1 or order != int(order):
        raise DesignError(f"imc: order must be a whole number >= 1, got {order:g}")
    require_minimum_phase(plant, "imc")
    n = int(order)
    den_q = imc_filter(lam, n)[1]
    one_minus_q = den_q.copy()
    one_minus_q[-1] -= 1.0  # (λs+1)^n − 1: constant term exactly 0
    p = one_minus_q[:-1]  # divide by s
    num = plant.mass * np.asarray(plant.thruster_den)
    den = np.polymul(np.asarray(plant.thruster_num), p)
    if num.size > den.size:
        raise DesignError(
            f"imc: order {n} makes the controller improper; need order >= "
            f"{len(plant.thruster_den) - len(plant.thruster_num) + 1}"
        )
    return controller_from_polynomials("imc", {"lambda": lam, "order": float(n)}, num, den)
