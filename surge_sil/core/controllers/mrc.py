"""Model-reference control: C = M / (G (1 − M)) by exact polynomial algebra (SPEC §4).

M = ωn²/(s² + 2ζωn s + ωn²) · 1/(1 + τf s). With 1 − M = s·q(s)/den_M and
1/G = m s den_T / num_T, the integrator cancels analytically:
C = m ωn² den_T / (num_T · q(s)),  q = τf s² + (1 + 2ζωnτf) s + 2ζωn + ωn²τf.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from surge_sil.core.config import PlantConfig
from surge_sil.core.controllers.base import ContinuousController
from surge_sil.core.controllers.polynomials import controller_from_polynomials, require_minimum_phase
from surge_sil.core.errors import DesignError


def reference_model(zeta: float, wn: float, tau_f: float) -> tuple[np.ndarray, np.ndarray]:
    """M(s) as (num, den)."""
    return np.array([wn**2]), np.polymul([1.0, 2 * zeta * wn, wn**2], [tau_f, 1.0])


def design_mrc(params: Mapping[str, float], plant: PlantConfig) -> ContinuousController:
    """MRC law for the plant; biproper, 4th order for the T200 model."""
    zeta, wn, tau_f = (float(params[k]) if k in params else None for k in ("zeta", "wn", "tau_f"))
    for key, value in (("zeta", zeta), ("wn", wn), ("tau_f", tau_f)):
        if value is None:
            raise DesignError(f"mrc: missing parameter '{key}'")
        if value <= 0:
            raise DesignError(f"mrc: {key} must be > 0, got {value:g}")
    require_minimum_phase(plant, "mrc")
    q = np.array([tau_f, 1 + 2 * zeta * wn * tau_f, 2 * zeta * wn + wn**2 * tau_f])
    num = plant.mass * wn**2 * np.asarray(plant.thruster_den)
    den = np.polymul(np.asarray(plant.thruster_num), q)
    return controller_from_polynomials("mrc", {"zeta": zeta, "wn": wn, "tau_f": tau_f}, num, den)
