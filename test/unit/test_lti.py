"""core.lti needs no scipy.signal yet gives its tf2ss and cont2discrete bit for bit (the bags rely on it)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import signal

from surge_sil.core.config import load_config
from surge_sil.core.controllers import design
from surge_sil.core.lti import StateSpace, sample_system, tf2ss
from surge_sil.core.plant import plant_state_space


def _identical(ours: StateSpace, theirs: tuple) -> bool:
    return all(
        np.asarray(mine).shape == np.asarray(ref).shape and np.array_equal(mine, ref)
        for mine, ref in zip((ours.a, ours.b, ours.c, ours.d), theirs, strict=True)
    )


def _random_systems(count: int) -> list[tuple[np.ndarray, np.ndarray]]:
    rng = np.random.default_rng(7)
    systems = []
    for _ in range(count):
        order = int(rng.integers(1, 6))
        scales = 10 ** rng.uniform(-2, 5, order)
        den = np.concatenate([[rng.uniform(0.1, 3)], rng.normal(size=order) * scales])
        num = rng.normal(size=int(rng.integers(1, order + 2))) * 10 ** rng.uniform(-2, 4)
        systems.append((num, den))
    return systems


@pytest.mark.filterwarnings("ignore::scipy.signal.BadCoefficients")
def test_tf2ss_matches_scipy_bit_for_bit() -> None:
    cases = [
        *_random_systems(300),
        (np.array([0.0, 1e-15, 2.0, 1.0]), np.array([1.0, 3.0, 2.0])),
        (np.array([5.0]), np.array([2.0])),
        (np.array([1.0, 2.0]), np.array([0.0, 4.0, 1.0])),
    ]
    for num, den in cases:
        assert _identical(tf2ss(num, den), signal.tf2ss(num, den)), (num, den)


def test_an_improper_transfer_function_is_refused() -> None:
    with pytest.raises(ValueError, match="improper"):
        tf2ss(np.array([1.0, 0.0, 0.0]), np.array([1.0, 1.0]))


@pytest.mark.filterwarnings("ignore:overflow:RuntimeWarning")
@pytest.mark.parametrize("method, scipy_method", [("zoh", "zoh"), ("tustin", "bilinear")])
def test_sampling_matches_cont2discrete_bit_for_bit(method: str, scipy_method: str) -> None:
    config = load_config()
    systems = [plant_state_space(config.plant)]
    systems += [design(spec, config.plant).realisation for spec in config.controllers.values()]
    systems += [tf2ss(num, den) for num, den in _random_systems(100)]
    for system in systems:
        for dt in (config.plant.dt, 0.013):
            theirs = signal.cont2discrete((system.a, system.b, system.c, system.d), dt, method=scipy_method)
            ours = sample_system(system, dt, method)
            assert _identical(ours, theirs[:4]) and ours.dt == dt
