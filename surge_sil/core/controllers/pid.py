"""Parallel PID with filtered derivative: C(s) = Kp + Ki/s + Kd s/(1 + Tf s)."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from surge_sil.core.config import PlantConfig
from surge_sil.core.controllers.base import ContinuousController
from surge_sil.core.controllers.polynomials import trim_polynomial
from surge_sil.core.errors import DesignError
from surge_sil.core.lti import StateSpace


def design_pid(params: Mapping[str, float], plant: PlantConfig | None = None) -> ContinuousController:
    """PID law; the realisation is parallel form, state 0 = integrator when Ki ≠ 0."""
    del plant  # PID does not depend on the plant model
    kp, ki, kd = (float(params.get(k, 0.0)) for k in ("kp", "ki", "kd"))
    tf = float(params.get("tf", 1.0))
    for key, value in (("kp", kp), ("ki", ki), ("kd", kd)):
        if value < 0:
            raise DesignError(f"pid: {key} must be >= 0, got {value:g}")
    if tf <= 0:
        raise DesignError(f"pid: tf must be > 0, got {tf:g}")
    num, den = np.array([kp]), np.array([1.0])
    a_blocks, b_blocks, c_blocks = [], [], []
    integrator = None
    if ki != 0:
        num, den = np.polyadd(np.polymul(num, [1.0, 0.0]), np.polymul([ki], den)), np.polymul(den, [1.0, 0.0])
        a_blocks.append(0.0)
        b_blocks.append(ki)
        c_blocks.append(1.0)
        integrator = 0
    if kd != 0:
        num = np.polyadd(np.polymul(num, [tf, 1.0]), np.polymul([kd, 0.0], den))
        den = np.polymul(den, [tf, 1.0])
        a_blocks.append(-1.0 / tf)
        b_blocks.append(1.0)
        c_blocks.append(-kd / tf**2)
    n = len(a_blocks)
    realisation = StateSpace(
        a=np.diag(a_blocks) if n else np.zeros((0, 0)),
        b=np.array(b_blocks, dtype=float).reshape(n, 1),
        c=np.array(c_blocks, dtype=float).reshape(1, n),
        d=np.array([[kp + (kd / tf if kd != 0 else 0.0)]]),
    )
    return ContinuousController(
        law="pid",
        params={"kp": kp, "ki": ki, "kd": kd, "tf": tf},
        num=trim_polynomial(num),
        den=trim_polynomial(den),
        realisation=realisation,
        integrator_state=integrator,
    )
