"""Lockstep lookahead: wave and reference publish ahead of the plant's ticks, and nothing else changes.

`surge-sil run` gives the sources LOCKSTEP_LOOKAHEAD (400 samples = 2 s, kept by the plant's sparse
ticks) in lockstep and tells the controller. Early references must never count as time passing for
the controller's watchdog: with a measurement_timeout of 20 ms, far below the lookahead, the run must
still equal the offline sampled simulation sample by sample, and the sources must stop at the run's
last sample (exact counts).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from surge_sil.bags.reader import open_bag
from surge_sil.core.config import load_config
from surge_sil.core.simulate import simulate
from surge_sil.graph.launcher import LOCKSTEP_LOOKAHEAD

pytestmark = pytest.mark.integration

PRESET, SEED, DURATION_S = "imc", 5, 3.0
TIGHT_TIMEOUT_S = 0.02


@pytest.mark.timeout(120)
def test_lookahead_keeps_the_run_equal_to_the_simulation_under_a_tight_watchdog(
    tmp_path: Path, ros_env: dict[str, str], surge_sil
) -> None:
    rate_hz = load_config().plant.rate_hz
    assert LOCKSTEP_LOOKAHEAD / rate_hz > 2 * TIGHT_TIMEOUT_S  # early references would trip it
    tight = tmp_path / "tight_watchdog.yaml"
    tight.write_text(
        yaml.safe_dump(
            {
                "/**": {"ros__parameters": {}},  # what the offline config reads (nothing here)
                "/controller_node": {"ros__parameters": {"measurement_timeout": TIGHT_TIMEOUT_S}},
            }
        )
    )
    bag = tmp_path / "bag"
    result = surge_sil(
        "run", "--scenario", "noise_wave", "--controller", PRESET, "--seed", str(SEED),
        "--duration", str(DURATION_S), "--params-file", str(tight), "--bag", str(bag), "--format", "json",
        env=ros_env, timeout=100,
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    samples = round(DURATION_S * rate_hz) + 1
    topics = {
        "y": ("/surge/true_speed", None),
        "u": ("/surge/thrust_cmd", None),
        "r": ("/surge/reference", None),
        "d": ("/surge/disturbance", None),
    }
    recorded = open_bag(bag).series(topics)
    assert {name: len(s.values) for name, s in recorded.items()} == dict.fromkeys(topics, samples)
    offline = simulate(load_config(), "noise_wave", PRESET, mode="sampled", seed=SEED, duration=DURATION_S)
    u = recorded["u"].values
    assert np.max(np.abs(u - offline.u[0])) <= 1e-9 * np.ptp(offline.u[0])
    assert np.max(np.abs(recorded["y"].values - offline.y[0])) <= 1e-9 * np.ptp(offline.y[0])
