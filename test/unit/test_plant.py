"""The plant: SPEC §2 poles/zeros, exact ZOH against an independent ODE solution, actuator limits."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from surge_sil.core.config import ActuatorConfig, NonlinearConfig, load_config
from surge_sil.core.plant import Actuator, Plant, plant_state_space, plant_transfer_function


@pytest.fixture(scope="module")
def plant_config():
    return load_config().plant


def test_poles_and_zeros_match_spec(plant_config):
    num, den = plant_transfer_function(plant_config)
    poles = np.sort_complex(np.roots(den))
    expected = np.sort_complex(np.array([0, -0.2467, -37.85, -48.50 + 109.88j, -48.50 - 109.88j]))
    assert np.allclose(poles, expected, atol=6e-3)
    assert np.allclose(np.sort(np.roots(num)), [-49.67, -0.3563], atol=5e-3)
    assert plant_config.thruster_num[-1] / plant_config.thruster_den[-1] == pytest.approx(0.04346, abs=1e-5)
    assert len(den) - len(num) == 3  # relative degree 3


def test_state_space_realises_transfer_function(plant_config):
    ss = plant_state_space(plant_config)
    num, den = plant_transfer_function(plant_config)
    for s in (0.3j, 2j, 40j, 1 + 5j):
        direct = np.polyval(num, s) / np.polyval(den, s)
        realised = (ss.c @ np.linalg.solve(s * np.eye(ss.order) - ss.a, ss.b) + ss.d)[0, 0]
        assert realised == pytest.approx(direct, rel=1e-10)


def test_zoh_step_is_exact_against_ode_solution(plant_config):
    """Held piecewise-constant input: the ZOH plant equals a tight ODE integration at every sample."""
    ss = plant_state_space(plant_config)
    plant = Plant(plant_config)
    inputs = np.sin(np.arange(60) * 0.37) * 20.0
    x = np.zeros(ss.order)
    for k, u in enumerate(inputs):
        plant.step(float(u))
        sol = solve_ivp(
            lambda _t, z, u=u: ss.a @ z + ss.b[:, 0] * u,
            (0, plant.dt),
            x,
            rtol=1e-12,
            atol=1e-14,
            method="DOP853",
        )
        x = sol.y[:, -1]
        assert plant.output() == pytest.approx(x[-1], rel=1e-8, abs=1e-12), f"sample {k}"


def test_reset_returns_to_rest(plant_config):
    plant = Plant(plant_config)
    for _ in range(10):
        plant.step(5.0, 1.0)
    assert plant.output() != 0
    plant.reset()
    assert plant.output() == 0 and plant.steps == 0


def test_nonlinear_model_without_drag_tracks_linear_plant(plant_config):
    linear = Plant(plant_config)
    nonlinear = Plant(dataclasses.replace(plant_config, nonlinear=NonlinearConfig(enabled=True)))
    for k in range(400):
        u = 30.0 * np.cos(0.02 * k)
        assert nonlinear.step(u) == pytest.approx(linear.step(u), rel=1e-6, abs=1e-9)


def test_drag_lowers_the_speed_reached(plant_config):
    linear = Plant(plant_config)
    dragged = Plant(dataclasses.replace(plant_config, nonlinear=NonlinearConfig(True, 1.0, 2.0, 5.0)))
    for _ in range(2000):
        linear.step(40.0)
        dragged.step(40.0)
    assert 0 < dragged.output() < linear.output()


def test_actuator_saturation_deadband_and_rate_limit():
    saturate = Actuator(ActuatorConfig(saturation_enabled=True, max_force=51.5, min_force=-39.9), 0.005)
    assert saturate.apply(100.0) == 51.5 and saturate.apply(-100.0) == -39.9 and saturate.apply(3.0) == 3.0
    deadband = Actuator(ActuatorConfig(deadband=0.5), 0.005)
    assert deadband.apply(0.4) == 0.0 and deadband.apply(-0.6) == -0.6
    rate = Actuator(ActuatorConfig(rate_limit=100.0), 0.005)  # 0.5 N per sample
    assert rate.apply(10.0) == 10.0
    assert rate.apply(20.0) == pytest.approx(10.5)
    assert rate.apply(0.0) == pytest.approx(10.0)
