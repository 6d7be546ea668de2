"""MRC-R*: re-select (ωn, τf) of the MRC law on a grid, minimising ∫u² on the wave case s.t. OS ≤ 5 %.

Every grid point is designed by the core (``surge_sil.core.controllers.design``) and all of them are
simulated as one batch; ∫u² and OS come from ``compute_metrics`` exactly as ``simulate`` reports them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from surge_sil.core.config import ControllerSpec, SilConfig
from surge_sil.core.controllers import design
from surge_sil.core.errors import DesignError
from surge_sil.tuning.batch import stack
from surge_sil.tuning.cost import Cost
from surge_sil.tuning.errors import TuningError
from surge_sil.tuning.settings import TuningSettings

#: Most (ωn, τf) points one grid search designs and simulates, per axis and in all: every point is one design
#: and one column of the batch (the paper's fine grid has 111 × 21 = 2331).
MAX_GRID_POINTS = 100_000


@dataclass(frozen=True)
class GridResult:
    """∫u² and OS on a (ωn, τf) grid (NaN where the design is refused) and the constrained optimum."""

    wn: np.ndarray
    tau: np.ndarray
    u2: np.ndarray
    overshoot: np.ndarray
    best_wn: float
    best_tau: float
    best_u2: float
    best_overshoot: float
    overshoot_max: float

    @property
    def feasible(self) -> np.ndarray:
        """Grid points whose design is accepted and that meet the overshoot cap."""
        return np.isfinite(self.u2) & (self.overshoot <= self.overshoot_max)


def parse_linspace(text: str) -> tuple[float, float, int]:
    """'a:b:n' → (a, b, n) for numpy.linspace (ωn grids)."""
    parts = _split(text, "a:b:n")
    count = parts[2]
    if count != int(count) or not 1 <= count <= MAX_GRID_POINTS:
        raise TuningError(f"grid '{text}': the count n must be a whole number >= 1 and <= {MAX_GRID_POINTS}")
    return parts[0], parts[1], int(count)


def parse_steps(text: str) -> tuple[float, float, float]:
    """'a:b:step' → (a, b, step), both ends included (τf grids)."""
    return _split(text, "a:b:step")


def _split(text: str, shape: str) -> tuple[float, float, float]:
    try:
        a, b, c = (float(part) for part in text.split(":"))
    except ValueError:
        raise TuningError(f"grid '{text}': expected {shape} with three numbers") from None
    if not all(math.isfinite(part) for part in (a, b, c)):
        raise TuningError(f"grid '{text}': expected {shape} with three finite numbers")
    return a, b, c


def linspace_grid(start: float, stop: float, count: int) -> np.ndarray:
    """numpy.linspace(start, stop, count) after checking the range."""
    if count < 1 or not 0 < start <= stop or (count > 1 and start == stop):
        raise TuningError(f"grid {start:g}:{stop:g}:{count}: need 0 < start < stop and count >= 1")
    if count > MAX_GRID_POINTS:
        raise TuningError(f"grid {start:g}:{stop:g}:{count}: at most {MAX_GRID_POINTS} points")
    return np.linspace(start, stop, count)


def step_grid(start: float, stop: float, step: float) -> np.ndarray:
    """start, start + step, … up to stop inclusive (rounded to 12 decimals so 0.09 is 0.09)."""
    if not (0 < start <= stop and step > 0):
        raise TuningError(f"grid {start:g}:{stop:g}:{step:g}: need 0 < start <= stop and step > 0")
    points = np.floor((stop - start) / step + 1e-9) + 1
    if not points <= MAX_GRID_POINTS:  # also an infinite stop
        raise TuningError(f"grid {start:g}:{stop:g}:{step:g}: {points:g} points, at most {MAX_GRID_POINTS}")
    return np.round(start + step * np.arange(int(points)), 12)


def retune_mrc(
    config: SilConfig, settings: TuningSettings, wn: np.ndarray, tau: np.ndarray, *, mode: str = "continuous"
) -> GridResult:
    """Grid search of (ωn, τf) with ζ from the settings; refuses a grid with no feasible point."""
    retune = settings.retune
    if wn.size * tau.size > MAX_GRID_POINTS:
        raise TuningError(
            f"grid of {wn.size} × {tau.size} = {wn.size * tau.size} points (wn × tau_f): "
            f"at most {MAX_GRID_POINTS}"
        )
    cost = Cost(config, settings, mode=mode, scenarios=(retune.scenario,))
    pairs = [(w, t) for w in wn for t in tau]
    u2 = np.full(len(pairs), np.nan)
    overshoot = np.full(len(pairs), np.nan)
    designed: list[tuple[int, object]] = []
    for index, (w, t) in enumerate(pairs):
        spec = ControllerSpec(
            name="mrc_retune", law="mrc", params={"zeta": retune.zeta, "wn": float(w), "tau_f": float(t)}
        )
        try:
            designed.append((index, design(spec, config.plant).realisation))
        except DesignError:
            continue
    if designed:
        breakdown = cost.for_controllers(stack([system for _, system in designed]))
        metrics = breakdown.metrics[retune.scenario]
        rows = np.array([index for index, _ in designed])
        u2[rows] = np.where(breakdown.stable, metrics["u2"], np.nan)
        overshoot[rows] = np.where(breakdown.stable, metrics["overshoot_pct"], np.nan)
    u2 = u2.reshape(len(wn), len(tau))
    overshoot = overshoot.reshape(len(wn), len(tau))
    feasible = np.isfinite(u2) & (overshoot <= retune.overshoot_max)
    if not feasible.any():
        raise TuningError(
            f"no grid point meets OS <= {retune.overshoot_max:g} % on '{retune.scenario}'; widen the grid"
        )
    i, j = np.unravel_index(np.argmin(np.where(feasible, u2, np.inf)), u2.shape)
    return GridResult(
        wn=np.asarray(wn),
        tau=np.asarray(tau),
        u2=u2,
        overshoot=overshoot,
        best_wn=float(wn[i]),
        best_tau=float(tau[j]),
        best_u2=float(u2[i, j]),
        best_overshoot=float(overshoot[i, j]),
        overshoot_max=retune.overshoot_max,
    )


def explain(coarse: GridResult, fine: GridResult) -> str:
    """Why the fine-grid optimum differs from the coarse (paper) one, from the grids themselves."""
    spacing = float(np.diff(coarse.wn).mean()) if coarse.wn.size > 1 else float("nan")
    saving = 100.0 * (1.0 - fine.best_u2 / coarse.best_u2)
    first_feasible = coarse.wn[np.argmax(coarse.feasible.any(axis=1))]
    edge = " and at the lower tau_f edge of the grid" if np.isclose(fine.best_tau, fine.tau.min()) else ""
    return (
        "∫u² falls as wn falls and as tau_f grows, while the overshoot grows with both changes, so the "
        f"optimum sits on the OS = {coarse.overshoot_max:g} % boundary. The coarse grid steps wn by "
        f"{spacing:.3f} rad/s and its first column with a feasible point is wn = {first_feasible:.4f}; its "
        f"optimum (wn, tau_f) = ({coarse.best_wn:.4f}, {coarse.best_tau:g}) is its feasible point next "
        f"to the boundary. The fine grid follows the boundary to wn = {fine.best_wn:.4f}, tau_f = "
        f"{fine.best_tau:g}{edge}, with {saving:.1f} % less ∫u²: ({coarse.best_wn:.2f}, {coarse.best_tau:g}) "
        "is what the coarse grid can resolve, not the optimum of the stated problem."
    )
