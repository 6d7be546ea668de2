"""MRC-R*: the paper's coarse grid lands on (3.36, 0.09); a finer grid finds less energy on the boundary."""

from __future__ import annotations

import numpy as np
import pytest

from surge_sil.core.config import ControllerSpec, load_config
from surge_sil.core.simulate import simulate
from surge_sil.tuning.errors import TuningError
from surge_sil.tuning.retune import (
    MAX_GRID_POINTS,
    explain,
    linspace_grid,
    parse_linspace,
    parse_steps,
    retune_mrc,
    step_grid,
)
from surge_sil.tuning.settings import load_settings


@pytest.fixture(scope="module")
def config():
    return load_config()


@pytest.fixture(scope="module")
def settings():
    return load_settings()


@pytest.fixture(scope="module")
def coarse(config, settings):
    return retune_mrc(config, settings, linspace_grid(2.75, 8.25, 10), step_grid(0.05, 0.15, 0.01))


def test_paper_coarse_grid_lands_on_mrc_r(coarse):
    assert coarse.best_wn == pytest.approx(3.3611, abs=1e-4)  # linspace(2.75, 8.25, 10)[1]
    assert round(coarse.best_wn, 2) == 3.36 and coarse.best_tau == 0.09
    assert coarse.best_overshoot <= 5.0
    assert coarse.u2.shape == (10, 11) and coarse.feasible.sum() > 0
    assert not coarse.feasible[0].any()  # wn = 2.75 overshoots > 5 % for every tau_f


def test_grid_optimum_matches_core_simulate(config, settings, coarse):
    spec = ControllerSpec(
        name="r", law="mrc", params={"zeta": 0.9, "wn": coarse.best_wn, "tau_f": coarse.best_tau}
    )
    metrics = simulate(config, "wave", spec, mode="continuous").metrics()
    assert float(metrics["u2"][0]) == pytest.approx(coarse.best_u2, rel=1e-9)
    assert float(metrics["overshoot_pct"][0]) == pytest.approx(coarse.best_overshoot, rel=1e-9)


def test_finer_grid_finds_less_energy_and_the_text_explains(config, settings, coarse):
    fine = retune_mrc(config, settings, linspace_grid(3.0, 3.4, 9), step_grid(0.05, 0.10, 0.005))
    assert fine.best_u2 < coarse.best_u2
    assert fine.best_overshoot <= 5.0
    assert fine.best_wn < coarse.best_wn
    text = explain(coarse, fine)
    assert "boundary" in text and f"{fine.best_wn:.4f}" in text and "0.611 rad/s" in text


def test_grid_parsing_and_refusals(config, settings):
    assert parse_linspace("2.75:8.25:10") == (2.75, 8.25, 10)
    assert step_grid(*parse_steps("0.05:0.15:0.01")).tolist() == pytest.approx(np.arange(5, 16) / 100)
    with pytest.raises(TuningError, match="three numbers"):
        parse_steps("0.05:0.15")
    with pytest.raises(TuningError, match="whole number"):
        parse_linspace("1:2:2.5")
    with pytest.raises(TuningError, match="0 < start"):
        linspace_grid(5.0, 2.0, 3)
    with pytest.raises(TuningError, match="no grid point meets OS"):
        retune_mrc(config, settings, linspace_grid(1.0, 1.5, 2), step_grid(0.14, 0.15, 0.01))


def test_grids_refuse_non_finite_numbers_and_more_points_than_the_cap(config, settings):
    for text in ("1:2:nan", "1:inf:3", "nan:2:3"):
        with pytest.raises(TuningError, match="three finite numbers"):
            parse_linspace(text)
    with pytest.raises(TuningError, match=f"<= {MAX_GRID_POINTS}"):
        parse_linspace(f"1:8:{MAX_GRID_POINTS + 1}")
    with pytest.raises(TuningError, match=f"at most {MAX_GRID_POINTS} points"):
        linspace_grid(1.0, 8.0, MAX_GRID_POINTS + 1)
    with pytest.raises(TuningError, match=f"inf points, at most {MAX_GRID_POINTS}"):
        step_grid(0.05, float("inf"), 0.01)
    with pytest.raises(TuningError, match=f"1e\\+11 points, at most {MAX_GRID_POINTS}"):
        step_grid(0.05, 0.15, 1e-12)
    with pytest.raises(TuningError, match=f"= 100001 points \\(wn × tau_f\\): at most {MAX_GRID_POINTS}"):
        retune_mrc(config, settings, linspace_grid(1.0, 8.0, 100001 // 11), step_grid(0.05, 0.15, 0.01))
