"""Offline simulator: the paper's tables (SPEC §6), seeds, the lifted solver against plain stepping."""

from __future__ import annotations

import dataclasses
import re

import numpy as np
import pytest

from surge_sil.core.config import NonlinearConfig, load_config
from surge_sil.core.controllers import design, discretize
from surge_sil.core.disturbances import SensorNoise, Wave
from surge_sil.core.errors import SimulationError, UnknownNameError
from surge_sil.core.metrics import METRIC_KEYS
from surge_sil.core.paper import PAPER_NOISE_WAVE, PAPER_NOMINAL, within_paper_tolerance
from surge_sil.core.plant import Plant
from surge_sil.core.scenarios import exogenous
from surge_sil.core.simulate import simulate, stepwise_response

PRESETS = list(PAPER_NOMINAL)


@pytest.fixture(scope="module")
def config():
    return load_config()


@pytest.mark.parametrize("preset", PRESETS)
def test_continuous_mode_reproduces_the_nominal_table(config, preset):
    metrics = simulate(config, "nominal", preset, mode="continuous").metrics()
    for key in METRIC_KEYS:
        ours, paper = float(metrics[key][0]), PAPER_NOMINAL[preset][key]
        assert within_paper_tolerance(key, ours, paper), f"{preset}.{key}: {ours} vs paper {paper}"


@pytest.mark.parametrize("preset", PRESETS)
def test_sampled_mode_at_200_hz_is_within_three_percent(config, preset):
    metrics = simulate(config, "nominal", preset, mode="sampled").metrics()
    for key in METRIC_KEYS:
        ours, paper = float(metrics[key][0]), PAPER_NOMINAL[preset][key]
        if key == "overshoot_pct":
            assert abs(ours - paper) <= 0.1, f"{preset}.{key}: {ours} vs {paper}"
        else:
            assert within_paper_tolerance(key, ours, paper, relative=0.03), (
                f"{preset}.{key}: {ours} vs {paper}"
            )


def test_noise_wave_monte_carlo_matches_the_paper_statistically(config):
    """100 seeds: every mean within 6.5 % of the paper and every paper value within 3 sd (settle excluded).

    Two means sit just past 6 % (mrc overshoot +6.2 %, pid_woa ITAE +6.1 %; the README explains why).
    """
    for preset in PRESETS:
        metrics = simulate(config, "noise_wave", preset, mode="continuous", seed=0, runs=100).metrics()
        for key in METRIC_KEYS:
            if key == "settle_s":
                continue
            mean, std, paper = metrics[key].mean(), metrics[key].std(ddof=1), PAPER_NOISE_WAVE[preset][key]
            assert abs(mean - paper) <= 0.065 * abs(paper), f"{preset}.{key}: mean {mean} vs {paper}"
            assert abs(paper - mean) <= 3 * std, f"{preset}.{key}: z = {(paper - mean) / std}"


def test_noise_record_is_default_rng_of_the_seed(config):
    result = simulate(config, "noise_wave", "mrc", seed=42, runs=3)
    for row, seed in enumerate((42, 43, 44)):
        expected = 0.12 * np.random.default_rng(seed).standard_normal(10001)
        assert np.array_equal(result.n[row], expected)
    noise = SensorNoise(0.12, 42)
    assert np.array_equal([noise.next() for _ in range(100)], result.n[0, :100])
    assert np.array_equal(result.y_m, result.y + result.n)


def test_same_seed_same_record_other_seed_other_record(config):
    a = simulate(config, "noise_wave", "imc", seed=5)
    b = simulate(config, "noise_wave", "imc", seed=5)
    c = simulate(config, "noise_wave", "imc", seed=6)
    assert np.array_equal(a.u, b.u) and not np.array_equal(a.u, c.u)


def test_wave_is_the_specified_sine(config):
    scenario = config.scenario("wave")
    t = np.arange(10001) * 0.005
    assert np.allclose(Wave(scenario.wave).values(t), 8.0 * np.sin(2 * np.pi * 0.03 * t), atol=1e-12)
    assert Wave(scenario.wave).value(12.345) == pytest.approx(8.0 * np.sin(2 * np.pi * 0.03 * 12.345))
    assert Wave(None).value(3.0) == 0.0


def test_jonswap_sea_is_seeded_and_scaled(config):
    jonswap = dataclasses.replace(config.scenario("wave").wave, model="jonswap")
    t = np.arange(0, 2000, 0.05)
    a, b, c = Wave(jonswap, 1).values(t), Wave(jonswap, 1).values(t), Wave(jonswap, 2).values(t)
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    assert 2 * a.std() == pytest.approx(jonswap.jonswap_hs_force, rel=0.15)


def test_a_long_sea_of_many_components_is_summed_in_bounded_memory(config, monkeypatch):
    """Times x components at once was 61 GiB for 1024 components over 40,000 s (a MemoryError)."""
    import tracemalloc

    from surge_sil.core import disturbances

    jonswap = dataclasses.replace(config.scenario("wave").wave, model="jonswap", jonswap_components=64)
    t = np.arange(200_001) * 0.005
    whole = Wave(jonswap, 1).values(t)  # 12.8 M pairs: below the block size, one block as before
    monkeypatch.setattr(disturbances, "WAVE_BLOCK_ELEMENTS", 2**18)
    tracemalloc.start()
    blocked = Wave(jonswap, 1).values(t)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert peak < 16 * 2**20, peak  # whole, the phases and their sines alone take 2 x 102 MB
    assert np.allclose(blocked, whole, rtol=0, atol=1e-12) and blocked.shape == whole.shape
    grid = t[:2000].reshape(2, 1000)  # a batch of runs keeps its shape
    assert Wave(jonswap, 1).values(grid).shape == (2, 1000)


@pytest.mark.parametrize("preset", PRESETS)
def test_lifted_solver_equals_sample_by_sample_stepping(config, preset):
    result = simulate(config, "noise_wave", preset, mode="sampled", seed=11)
    ex = exogenous(config.scenario("noise_wave"), config.plant.dt, [11])
    law = discretize(design(config.controller(preset), config.plant), config.plant.dt)
    y, u = stepwise_response(Plant(config.plant), law, ex)
    assert np.max(np.abs(y - result.y[0])) <= 1e-11 * np.ptp(y)
    assert np.max(np.abs(u - result.u[0])) <= 1e-11 * np.ptp(u)


def test_grid_has_n_plus_one_samples(config):
    result = simulate(config, "noise_wave", "mrc")
    assert result.t.size == 10001 and result.t[-1] == pytest.approx(50.0)
    assert result.y[0, 0] == 0.0  # from rest


def test_nonlinear_plant_runs_stepwise_and_refuses_continuous(config):
    plant = dataclasses.replace(config.plant, nonlinear=NonlinearConfig(True, 0.5, 1.0, 2.0))
    nonlinear = dataclasses.replace(config, plant=plant)
    mrc = simulate(nonlinear, "nominal", "mrc", mode="sampled", duration=40.0)
    pid = simulate(nonlinear, "nominal", "pid_de", mode="sampled", duration=40.0)
    # MRC/IMC put their integrator in the plant model: with drag they keep a steady-state error,
    # while the PI law's own integrator removes it.
    assert np.all(np.isfinite(mrc.y)) and 0.5 < mrc.y[0, -1] < 1.9
    assert pid.y[0, -1] == pytest.approx(2.0, rel=1e-3)
    with pytest.raises(SimulationError, match="continuous mode needs the linear plant"):
        simulate(nonlinear, "nominal", "mrc", mode="continuous")


def test_bad_requests(config):
    with pytest.raises(UnknownNameError, match="valid: continuous, sampled"):
        simulate(config, "nominal", "mrc", mode="euler")
    with pytest.raises(UnknownNameError, match="valid: .*noise_wave"):
        simulate(config, "storm", "mrc")
    with pytest.raises(SimulationError, match="runs must be >= 1"):
        simulate(config, "nominal", "mrc", runs=0)


@pytest.mark.parametrize(
    ("duration", "runs", "message"),
    [
        (float("inf"), 1, "duration must be a finite number of seconds > 0, got inf"),
        (float("nan"), 1, "duration must be a finite number of seconds > 0, got nan"),
        (-1.0, 1, "duration must be a finite number of seconds > 0, got -1"),
        (1e7, 1, "duration must be <= 49999.995 s, got 1e+07"),
        (2000.0, 25, "duration must be <= 1999.995 s, got 2000"),
    ],
)
def test_simulate_refuses_a_duration_not_finite_positive_or_too_long_to_hold(config, duration, runs, message):
    with pytest.raises(SimulationError, match=re.escape(message)):
        simulate(config, "nominal", "mrc", duration=duration, runs=runs)
