"""PSO, DE and WOA on known functions: they converge, stay in bounds and budget, and repeat with a seed."""

from __future__ import annotations

import numpy as np
import pytest

from surge_sil.tuning.errors import TuningError
from surge_sil.tuning.methods import minimise, population_size
from surge_sil.tuning.settings import DE_STRATEGIES, METHODS

SHIFT = np.array([0.3, -1.2, 2.0, 0.7])
# WOA's step |C·X* − X| only shrinks as a → 0, so on a shifted optimum it ends ~1e-2 away (a known
# property of the algorithm, not of this implementation); PSO and DE get much closer.
SPHERE_TOLERANCE = {"pso": (1e-3, 0.05), "de": (1e-3, 0.05), "woa": (0.1, 0.3)}


def shifted_sphere(x: np.ndarray) -> np.ndarray:
    return np.sum((x - SHIFT) ** 2, axis=-1)


def rosenbrock(x: np.ndarray) -> np.ndarray:
    return 100.0 * (x[:, 1] - x[:, 0] ** 2) ** 2 + (1.0 - x[:, 0]) ** 2


class Recorder:
    """Batched objective that records every call's shape and points."""

    def __init__(self, fn):
        self.fn = fn
        self.calls: list[np.ndarray] = []

    def __call__(self, x):
        self.calls.append(np.array(x))
        return self.fn(x)


@pytest.mark.parametrize("method", METHODS)
def test_converges_on_shifted_sphere_within_bounds_and_budget(method):
    lower, upper = np.full(4, -5.0), np.full(4, 5.0)
    objective = Recorder(shifted_sphere)
    result = minimise(method, objective, lower, upper, budget=3000, seed=3, population=20)
    worst_cost, worst_distance = SPHERE_TOLERANCE[method]
    assert result.fun < worst_cost
    np.testing.assert_allclose(result.x, SHIFT, atol=worst_distance)
    assert result.evaluations <= 3000
    assert result.evaluations == sum(len(c) for c in objective.calls)
    points = np.concatenate(objective.calls)
    assert points.min() >= -5.0 and points.max() <= 5.0
    # vectorised: one call per population, never one candidate at a time
    assert all(len(c) == population_size(method, 20, 4) for c in objective.calls)
    assert list(result.history) == sorted(result.history, reverse=True)


@pytest.mark.parametrize("method", METHODS)
def test_converges_on_rosenbrock(method):
    result = minimise(
        method, rosenbrock, np.array([-2.0, -2.0]), np.array([2.0, 2.0]), budget=6000, seed=1, population=30
    )
    assert result.fun < 0.05
    np.testing.assert_allclose(result.x, [1.0, 1.0], atol=0.25)


@pytest.mark.parametrize("method", METHODS)
def test_same_seed_same_result_other_seed_other_path(method):
    args = (method, shifted_sphere, np.full(4, -5.0), np.full(4, 5.0))
    first = minimise(*args, budget=400, seed=11, population=20)
    again = minimise(*args, budget=400, seed=11, population=20)
    other = minimise(*args, budget=400, seed=12, population=20)
    assert np.array_equal(first.x, again.x) and first.history == again.history
    assert not np.array_equal(first.x, other.x)


def test_refusals():
    lower, upper = np.zeros(4), np.ones(4)
    with pytest.raises(TuningError, match="unknown tuning method 'ga'"):
        minimise("ga", shifted_sphere, lower, upper, budget=100, seed=0)
    with pytest.raises(TuningError, match="lower < upper"):
        minimise("pso", shifted_sphere, upper, lower, budget=100, seed=0, population=10)
    with pytest.raises(TuningError, match="budget 15 is too small for de"):
        minimise("de", shifted_sphere, lower, upper, budget=15, seed=0, population=10)


def test_the_de_strategy_names_refused_against_are_scipys_own() -> None:
    """DE_STRATEGIES spells scipy's documented strategies; pinned against its solver's (private) tables."""
    from scipy.optimize._differentialevolution import DifferentialEvolutionSolver

    scipy_names = {*DifferentialEvolutionSolver._binomial, *DifferentialEvolutionSolver._exponential}
    assert set(DE_STRATEGIES) == scipy_names
