"""Population-based minimisers over a box: PSO, DE, WOA, each calling the cost once per population.

DE is ``scipy.optimize.differential_evolution`` (``vectorized=True``: one call per generation;
``polish=False`` because the L-BFGS-B polish evaluates one candidate at a time, outside the budget).
PSO and WOA are small implementations written here rather than taken from a library: niapy (MIT)
evaluates its population one candidate at a time through ``Task.eval``, which would throw away the
batched cost (one candidate alone costs ~2.5× more than its share of a batch of 30) and the chunking of
a population over workers; mealpy is GPL-3, incompatible with this MIT package. Both follow the original
papers:

- PSO (Kennedy & Eberhart 1995, inertia weight of Shi & Eberhart 1998): global-best topology,
  v ← w v + c₁ r₁ (p_best − x) + c₂ r₂ (g_best − x), velocity clamped to ±v_max per dimension,
  positions clipped to the box (the clipped velocity component is zeroed); the defaults
  w = 0.7298, c₁ = c₂ = 1.49618 are Clerc & Kennedy's constriction-equivalent values.
- WOA (Mirjalili & Lewis 2016): a falls linearly from 2 to 0; A = 2a r₁ − a, C = 2 r₂ per whale;
  with p < 0.5 a whale encircles the leader (|A| < 1) or a random whale (|A| ≥ 1, search; drawn per
  dimension as in the authors' reference code),
  otherwise it follows the logarithmic spiral D' e^{bl} cos(2πl) + X* with l ∈ [a₂, 1], a₂ from −1 to −2.

All three search the unit cube mapped linearly onto the bounds, draw every random number from
``numpy.random.default_rng(seed)`` in a fixed order, and so give the same result for the same seed.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.optimize import differential_evolution

from surge_sil.tuning.errors import TuningError, TuningNameError
from surge_sil.tuning.settings import METHODS

Objective = Callable[[np.ndarray], np.ndarray]
Progress = Callable[[int, float], None]


@dataclass(frozen=True)
class SearchResult:
    """Best point found, its cost, evaluations spent and the best cost after each population."""

    method: str
    x: np.ndarray
    fun: float
    evaluations: int
    seed: int
    history: tuple[float, ...] = field(default=())


class _Counted:
    """Wraps the batched objective: counts evaluations, keeps the best point, reports progress."""

    def __init__(
        self, objective: Objective, lower: np.ndarray, upper: np.ndarray, progress: Progress | None
    ) -> None:
        self.objective = objective
        self.lower = lower
        self.width = upper - lower
        self.progress = progress
        self.evaluations = 0
        self.best_x = lower.copy()
        self.best_f = math.inf
        self.history: list[float] = []

    def __call__(self, unit: np.ndarray) -> np.ndarray:
        """Cost of unit-cube points (P, D), mapped onto the box."""
        x = self.lower + np.clip(unit, 0.0, 1.0) * self.width
        values = np.asarray(self.objective(x), dtype=float)
        self.evaluations += len(values)
        index = int(np.argmin(values))
        if values[index] < self.best_f:
            self.best_f, self.best_x = float(values[index]), x[index].copy()
        self.history.append(self.best_f)
        if self.progress:
            self.progress(len(values), self.best_f)
        return values


def population_size(method: str, population: int, dimensions: int) -> int:
    """Members per generation: ``population`` for PSO/WOA; DE rounds up to a multiple of the dimension."""
    return math.ceil(population / dimensions) * dimensions if method == "de" else population


def minimise(
    method: str,
    objective: Objective,
    lower: np.ndarray,
    upper: np.ndarray,
    *,
    budget: int,
    seed: int,
    population: int = 30,
    options: Mapping[str, Any] | None = None,
    progress: Progress | None = None,
) -> SearchResult:
    """Minimise a batched ``objective`` ((P, D) → (P,)) over [lower, upper] within ``budget`` evaluations."""
    if method not in METHODS:
        raise TuningNameError("tuning method", method, METHODS)
    lower, upper = np.asarray(lower, dtype=float), np.asarray(upper, dtype=float)
    if lower.shape != upper.shape or not np.all(lower < upper):
        raise TuningError(
            f"bounds need lower < upper in every dimension, got {lower.tolist()} and {upper.tolist()}"
        )
    members = population_size(method, population, lower.size)
    if budget < 2 * members:
        raise TuningError(
            f"budget {budget} is too small for {method}: at least two populations of {members} "
            f"({2 * members} evaluations) are needed"
        )
    counted = _Counted(objective, lower, upper, progress)
    rng = np.random.default_rng(seed)
    options = dict(options or {})
    generations = budget // members
    if method == "pso":
        _pso(counted, rng, lower.size, members, generations, options)
    elif method == "woa":
        _woa(counted, rng, lower.size, members, generations, options)
    else:
        _de(counted, rng, lower.size, members, generations, options)
    return SearchResult(
        method=method,
        x=counted.best_x,
        fun=counted.best_f,
        evaluations=counted.evaluations,
        seed=seed,
        history=tuple(counted.history),
    )


def _pso(
    cost: _Counted,
    rng: np.random.Generator,
    dims: int,
    members: int,
    generations: int,
    options: Mapping[str, Any],
) -> None:
    inertia = float(options.get("inertia", 0.7298))
    cognitive = float(options.get("cognitive", 1.49618))
    social = float(options.get("social", 1.49618))
    v_max = float(options.get("max_velocity", 0.2))
    x = rng.uniform(size=(members, dims))
    v = rng.uniform(-v_max, v_max, size=(members, dims))
    f = cost(x)
    best_x, best_f = x.copy(), f.copy()
    for _ in range(generations - 1):
        leader = best_x[np.argmin(best_f)]
        r1, r2 = rng.uniform(size=(2, members, dims))
        v = inertia * v + cognitive * r1 * (best_x - x) + social * r2 * (leader - x)
        v = np.clip(v, -v_max, v_max)
        moved = x + v
        x = np.clip(moved, 0.0, 1.0)
        v = np.where(moved == x, v, 0.0)
        f = cost(x)
        better = f < best_f
        best_x[better], best_f[better] = x[better], f[better]


def _woa(
    cost: _Counted,
    rng: np.random.Generator,
    dims: int,
    members: int,
    generations: int,
    options: Mapping[str, Any],
) -> None:
    spiral = float(options.get("spiral", 1.0))
    x = rng.uniform(size=(members, dims))
    f = cost(x)
    leader, leader_f = x[np.argmin(f)].copy(), float(np.min(f))
    for iteration in range(generations - 1):
        a = 2.0 - 2.0 * iteration / (generations - 1)
        a2 = -1.0 - iteration / (generations - 1)
        r1, r2, p, u = rng.uniform(size=(4, members, 1))
        partner = x[
            rng.integers(members, size=(members, dims)), np.arange(dims)
        ]  # per dimension, as the reference code
        big_a, c = 2 * a * r1 - a, 2 * r2
        l_spiral = (a2 - 1) * u + 1
        target = np.where(np.abs(big_a) < 1, leader, partner)
        encircle = target - big_a * np.abs(c * target - x)
        spiral_move = np.abs(leader - x) * np.exp(spiral * l_spiral) * np.cos(2 * np.pi * l_spiral) + leader
        x = np.clip(np.where(p < 0.5, encircle, spiral_move), 0.0, 1.0)
        f = cost(x)
        index = int(np.argmin(f))
        if f[index] < leader_f:
            leader, leader_f = x[index].copy(), float(f[index])


def _de(
    cost: _Counted,
    rng: np.random.Generator,
    dims: int,
    members: int,
    generations: int,
    options: Mapping[str, Any],
) -> None:
    mutation = options.get("mutation", (0.5, 1.0))
    differential_evolution(
        lambda unit: cost(unit.T),
        [(0.0, 1.0)] * dims,
        strategy=str(options.get("strategy", "best1bin")),
        maxiter=generations - 1,
        popsize=members // dims,
        tol=0.0,
        atol=0.0,
        mutation=tuple(mutation) if isinstance(mutation, (list, tuple)) else float(mutation),
        recombination=float(options.get("recombination", 0.7)),
        rng=rng,
        polish=False,
        init="latinhypercube",
        updating="deferred",
        vectorized=True,
    )
