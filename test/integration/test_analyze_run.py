"""Bags from `surge-sil run` (the real graph): analyze equals simulate --mode sampled; replay regression."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from surge_sil.core.config import load_config
from surge_sil.core.metrics import METRIC_KEYS
from surge_sil.core.simulate import simulate

pytestmark = pytest.mark.integration
PRESET, SEED, DURATION_S = "pid_woa", 3, 4.0


@pytest.fixture(scope="module")
def run_bag(tmp_path_factory: pytest.TempPathFactory, module_ros_env: dict[str, str], surge_sil) -> Path:
    bag = tmp_path_factory.mktemp("run") / PRESET
    result = surge_sil(
        "run",
        "--scenario",
        "noise_wave",
        "--controller",
        PRESET,
        "--seed",
        str(SEED),
        "--duration",
        str(DURATION_S),
        "--compose",  # one process: same bag, quicker start
        "--bag",
        str(bag),
        env=module_ros_env,
    )
    assert result.returncode == 0, result.stderr
    return bag


@pytest.mark.timeout(120)
def test_analyze_of_a_run_bag_equals_the_sampled_simulation(
    run_bag: Path, ros_env: dict[str, str], surge_sil
) -> None:
    result = surge_sil("analyze", str(run_bag), "--format", "json", env=ros_env)
    assert result.returncode == 0, result.stderr
    analysed = json.loads(result.stdout)["noise_wave"][PRESET]
    sim = simulate(load_config(), "noise_wave", PRESET, mode="sampled", seed=SEED, duration=DURATION_S)
    expected = sim.metrics(window=DURATION_S)
    for key in METRIC_KEYS:
        assert analysed[key] == pytest.approx(float(expected[key][0]), rel=1e-9, abs=1e-12), key


@pytest.mark.timeout(120)
def test_replaying_a_run_bag_through_its_controller_and_another(
    run_bag: Path, tmp_path: Path, ros_env: dict[str, str], surge_sil
) -> None:
    same = surge_sil(
        "replay",
        str(run_bag),
        "--controller",
        PRESET,
        "--bag",
        str(tmp_path / "same"),
        "--tolerance",
        "1e-9",
        "--format",
        "json",
        env=ros_env,
    )
    assert same.returncode == 0, same.stderr
    row = json.loads(same.stdout)["noise_wave"][f"{PRESET} vs {PRESET}"]
    assert row["max_abs_du"] <= 1e-9 and row["samples"] == round(DURATION_S / 0.005) + 1
    other = surge_sil(
        "replay",
        str(run_bag),
        "--controller",
        "mrc",
        "--bag",
        str(tmp_path / "other"),
        "--tolerance",
        "1e-9",
        "--format",
        "json",
        env=ros_env,
    )
    assert other.returncode == 1 and "exceeds --tolerance" in other.stderr
    assert json.loads(other.stdout)["noise_wave"][f"mrc vs {PRESET}"]["max_abs_du"] > 1.0
    again = surge_sil(
        "replay", str(run_bag), "--controller", "mrc", "--bag", str(tmp_path / "other"), env=ros_env
    )
    assert again.returncode == 6 and "exists already" in again.stderr
