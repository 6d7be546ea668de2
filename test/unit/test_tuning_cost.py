"""The batched cost J equals, candidate by candidate, J from the core's own simulate() and metrics."""

from __future__ import annotations

import numpy as np
import pytest

from surge_sil.core.config import ControllerSpec, load_config
from surge_sil.core.controllers import design
from surge_sil.core.errors import DesignError
from surge_sil.core.simulate import simulate
from surge_sil.tuning.batch import pid_batch
from surge_sil.tuning.cost import COST_METRICS, Cost, scenario_cost
from surge_sil.tuning.errors import TuningError
from surge_sil.tuning.settings import PARAMETER_NAMES, load_settings

PAPER_GAINS = {
    "pid_de": [108.909, 63.386, 0.0, 571.4064],
    "pid_woa": [122.659, 0.0, 0.023, 3.5256],
    "pid_pso": [108.842, 63.386, 0.067, 670.8282],
}
# Off-paper candidates: a PD-heavy one with a short roll-off and a slow PI.
OTHER_GAINS = [[175.0, 14.3, 2.5, 0.02], [40.0, 5.0, 0.0, 1.0]]


@pytest.fixture(scope="module")
def config():
    return load_config()


@pytest.fixture(scope="module")
def settings():
    return load_settings()


def core_reference(config, settings, gains, mode):
    """J and the metrics J uses, from simulate() one scenario at a time."""
    spec = ControllerSpec(name="candidate", law="pid", params=dict(zip(PARAMETER_NAMES, gains, strict=True)))
    metrics, total = {}, 0.0
    for scenario in settings.scenarios:
        result = simulate(config, scenario, spec, mode=mode, seed=settings.noise_seed)
        values = {k: float(np.asarray(v)[0]) for k, v in result.metrics().items()}
        metrics[scenario] = values
        total += float(scenario_cost(values, settings))
    return total, metrics


@pytest.mark.parametrize("mode", ["continuous", "sampled"])
def test_batched_cost_equals_core_simulate_per_candidate(config, settings, mode):
    theta = np.array([*PAPER_GAINS.values(), *OTHER_GAINS])
    breakdown = Cost(config, settings, mode=mode).breakdown(theta)
    assert breakdown.stable.all()
    for index, gains in enumerate(theta):
        total, metrics = core_reference(config, settings, gains, mode)
        assert breakdown.total[index] == pytest.approx(total, rel=1e-9)
        for scenario, values in metrics.items():
            for key in COST_METRICS:
                assert breakdown.metrics[scenario][key][index] == pytest.approx(
                    values[key], rel=1e-9, abs=1e-12
                )


def test_batched_signals_equal_core_simulate(config, settings):
    cost = Cost(config, settings, mode="sampled")
    gains = PAPER_GAINS["pid_woa"]
    signals, stable = cost.responses(pid_batch([gains]))
    assert stable.all()
    spec = ControllerSpec(name="woa", law="pid", params=dict(zip(PARAMETER_NAMES, gains, strict=True)))
    for scenario in settings.scenarios:
        reference = simulate(config, scenario, spec, mode="sampled", seed=settings.noise_seed)
        y, u = signals[scenario]
        samples = y.shape[-1]
        np.testing.assert_allclose(
            y[0], reference.y[0, :samples], rtol=1e-9, atol=1e-9 * np.abs(reference.y).max()
        )
        np.testing.assert_allclose(
            u[0], reference.u[0, :samples], rtol=1e-9, atol=1e-9 * np.abs(reference.u).max()
        )


def test_paper_gains_give_the_documented_cost_order(config, settings):
    cost = Cost(config, settings)
    j_de, j_woa = cost(np.array([PAPER_GAINS["pid_de"], PAPER_GAINS["pid_woa"]]))
    # pid_de overshoots ~20 % in every scenario, so the soft limit dominates its J.
    assert j_de > 5 * j_woa > 0


def test_candidate_result_does_not_depend_on_its_batch(config, settings):
    rng = np.random.default_rng(7)
    theta = rng.uniform([0, 0, 0, 0.005], [300, 100, 5, 10], size=(45, 4))
    cost = Cost(config, settings)
    whole = cost(theta)
    pieces = np.concatenate([cost(theta[:1]), cost(theta[1:20]), cost(theta[20:])])
    assert np.array_equal(whole, pieces)


def test_unstable_candidate_costs_the_penalty_and_the_core_refuses_it(config, settings):
    gains = [1000.0, 1000.0, 1000.0, 0.005]
    spec = ControllerSpec(name="wild", law="pid", params=dict(zip(PARAMETER_NAMES, gains, strict=True)))
    with pytest.raises(DesignError, match="closed loop is unstable"):
        design(spec, config.plant)
    breakdown = Cost(config, settings).breakdown(np.array([gains, PAPER_GAINS["pid_woa"]]))
    assert breakdown.stable.tolist() == [False, True]
    assert breakdown.total[0] == settings.unstable_cost
    assert np.isfinite(breakdown.total[1]) and breakdown.total[1] < settings.unstable_cost


def test_scenario_subset_and_unknown_scenario(config, settings):
    nominal = Cost(config, settings, scenarios=("nominal",))
    assert list(nominal.scenarios) == ["nominal"]
    assert nominal.samples["nominal"] == round(config.scenarios["nominal"].window / config.plant.dt) + 1
    with pytest.raises(TuningError, match="unknown scenario 'calm'"):
        Cost(config, settings, scenarios=("calm",))
