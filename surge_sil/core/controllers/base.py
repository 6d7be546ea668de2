"""Controller representations: a continuous design (exact polynomials + realisation) and its discrete form."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from surge_sil.core.errors import DesignError
from surge_sil.core.lti import StateSpace

#: Poles closer to the origin than this count as the (allowed) integrator pole of a PI/PID law.
INTEGRATOR_TOLERANCE = 1e-9


@dataclass(frozen=True)
class ContinuousController:
    """C(s) = num/den from exact polynomial algebra, with a realisation for simulation.

    ``realisation`` is a state-space form of C; for PID it is the parallel form whose state 0 is
    the integrator (``integrator_state``), so anti-windup can act on it.
    """

    law: str
    params: Mapping[str, float]
    num: np.ndarray
    den: np.ndarray
    realisation: StateSpace
    integrator_state: int | None = None
    name: str = ""
    notes: tuple[str, ...] = field(default_factory=tuple)

    def __call__(self, s: np.ndarray | complex) -> np.ndarray:
        """Frequency response C(s) evaluated on complex ``s``."""
        return np.polyval(self.num, s) / np.polyval(self.den, s)

    @property
    def poles(self) -> np.ndarray:
        """Controller poles (roots of the denominator)."""
        return np.roots(self.den) if self.den.size > 1 else np.zeros(0)

    @property
    def zeros(self) -> np.ndarray:
        """Controller zeros (roots of the numerator)."""
        return np.roots(self.num) if self.num.size > 1 else np.zeros(0)

    @property
    def high_frequency_gain(self) -> float:
        """C(∞): the direct feedthrough of a biproper law (0 for strictly proper)."""
        if self.num.size < self.den.size:
            return 0.0
        return float(self.num[0] / self.den[0])


def closed_loop_characteristic(
    ctrl: ContinuousController, plant_num: np.ndarray, plant_den: np.ndarray
) -> np.ndarray:
    """den_C·den_G + num_C·num_G: its roots are the closed-loop poles of the unity-feedback loop."""
    return np.polyadd(np.polymul(ctrl.den, plant_den), np.polymul(ctrl.num, plant_num))


def check_design(ctrl: ContinuousController, plant_num: np.ndarray, plant_den: np.ndarray) -> None:
    """Refuse an improper or unstable controller, or an unstable closed loop, with the offending poles."""
    label = ctrl.name or ctrl.law
    if ctrl.num.size > ctrl.den.size:
        raise DesignError(f"{label}: controller is improper (numerator degree > denominator degree)")
    if not (np.all(np.isfinite(ctrl.num)) and np.all(np.isfinite(ctrl.den))):
        raise DesignError(f"{label}: controller coefficients are not finite")
    poles = ctrl.poles
    unstable = [p for p in poles if p.real > 0 or (p.real == 0 and abs(p) > INTEGRATOR_TOLERANCE)]
    if np.sum(np.abs(poles) <= INTEGRATOR_TOLERANCE) > 1:
        unstable.append(0j)
    if unstable:
        raise DesignError(f"{label}: controller is unstable (poles {_format_roots(unstable)})")
    closed = np.roots(closed_loop_characteristic(ctrl, plant_num, plant_den))
    bad = [p for p in closed if not p.real < 0]
    if bad:
        raise DesignError(f"{label}: closed loop is unstable (poles {_format_roots(bad)})")


def _format_roots(roots: list[complex] | np.ndarray) -> str:
    return ", ".join(f"{complex(r).real:.4g}{complex(r).imag:+.4g}j" for r in roots)


class DiscreteController:
    """u_k = C x_k + D e_k; x_{k+1} = A x_k + B e_k — zero computational delay, one call per sample.

    ``compute`` gives u_k without touching the state; ``commit`` advances it given the command
    actually applied (the hook for limits and anti-windup); ``step`` does both.
    """

    def __init__(
        self,
        system: StateSpace,
        *,
        law: str,
        method: str,
        name: str = "",
        params: Mapping[str, float] | None = None,
        integrator_state: int | None = None,
    ) -> None:
        self.system = system
        self.law = law
        self.method = method
        self.name = name
        self.params = dict(params or {})
        self.integrator_state = integrator_state
        self.dt = float(system.dt) if system.dt is not None else math.nan
        self._a = system.a
        self._b = system.b[:, 0]
        self._c = system.c[0]
        self._d = float(system.d[0, 0])
        self.state = np.zeros(system.order)

    @property
    def feedthrough(self) -> float:
        """D: the part of u_k that responds to e_k within the same sample."""
        return self._d

    def reset(self) -> None:
        """Back to zero state."""
        self.state = np.zeros(self.system.order)

    def compute(self, error: float) -> float:
        """The command u_k for error e_k at the current state (no state change)."""
        return float(self._c @ self.state) + self._d * error

    def commit(self, error: float, applied: float | None = None, *, hold: bool = False) -> None:
        """Advance the state with e_k; ``hold`` freezes it (state-space anti-windup while saturated)."""
        del applied  # the linear law ignores what was applied; wrappers use it for anti-windup
        if not hold:
            self.state = self._a @ self.state + self._b * error

    def step(self, error: float) -> float:
        """Compute + commit: the plain linear law."""
        u = self.compute(error)
        self.commit(error, u)
        return u

    def bumpless_from(self, u_previous: float, error: float) -> None:
        """Choose the state so that ``compute(error)`` returns ``u_previous`` (bumpless switch).

        Takes the minimum-norm state on the output map, which is exactly the integrator for PI/PID.
        """
        target = u_previous - self._d * error
        norm = float(self._c @ self._c)
        if self.system.order == 0 or norm == 0.0:
            return
        if self.integrator_state is not None and self._c[self.integrator_state] != 0:
            state = np.zeros(self.system.order)
            state[self.integrator_state] = target / self._c[self.integrator_state]
            self.state = state
        else:
            self.state = self._c * (target / norm)
