"""Metrics on analytic signals with closed-form answers (SPEC §5)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from surge_sil.core.errors import MetricsError
from surge_sil.core.metrics import compute_metrics, summarize

DT = 1e-4
T = np.arange(0, 10 + DT / 2, DT)


def first_order(tau: float, r: float = 2.0) -> np.ndarray:
    return r * (1 - np.exp(-T / tau))


def test_first_order_step():
    tau, r = 0.5, 2.0
    m = compute_metrics(T, first_order(tau, r), np.zeros_like(T), r, window=10.0)
    assert m["rise_s"] == pytest.approx(tau * math.log(9), abs=1e-6)  # 2.197 τ
    assert m["settle_s"] == pytest.approx(tau * math.log(50), abs=DT)  # enters ±2 % at τ ln 50
    assert m["overshoot_pct"] == 0.0
    decay = math.exp(-10 / tau)
    iae = r * tau * (1 - decay)
    assert m["iae"] == pytest.approx(iae, rel=1e-6)
    assert m["mae"] == pytest.approx(iae / 10, rel=1e-6)
    assert m["itae"] == pytest.approx(r * tau**2 * (1 - (1 + 10 / tau) * decay), rel=1e-6)
    assert m["rms"] == pytest.approx(math.sqrt(r**2 * tau / 2 * (1 - decay**2) / 10), rel=1e-6)


def test_second_order_overshoot():
    zeta, wn, r = 0.3, 4.0, 2.0
    wd = wn * math.sqrt(1 - zeta**2)
    phi = math.acos(zeta)
    y = r * (1 - np.exp(-zeta * wn * T) * np.sin(wd * T + phi) / math.sqrt(1 - zeta**2))
    m = compute_metrics(T, y, np.zeros_like(T), r, window=10.0)
    assert m["overshoot_pct"] == pytest.approx(
        100 * math.exp(-zeta * math.pi / math.sqrt(1 - zeta**2)), rel=1e-6
    )


def test_effort_metrics():
    window = 4.0
    u_const = np.full_like(T, 3.0)
    y = first_order(0.2)
    assert compute_metrics(T, y, u_const, 2.0, window)["u2"] == pytest.approx(9 * window, rel=1e-9)
    assert compute_metrics(T, y, u_const, 2.0, window)["du2"] == 0.0
    ramp = 5.0 * T  # du/dt = 5: Σ (5 dt)² / dt = 25 · window
    assert compute_metrics(T, y, ramp, 2.0, window)["du2"] == pytest.approx(25 * window, rel=1e-6)


def test_window_and_step_time():
    y = first_order(0.5)
    full = compute_metrics(T, y, np.zeros_like(T), 2.0, 8.0)
    shifted_t = np.arange(0, 12 + DT / 2, DT)
    shifted_y = np.concatenate([np.zeros(20000), y])[: shifted_t.size]
    shifted = compute_metrics(shifted_t, shifted_y, np.zeros_like(shifted_t), 2.0, 8.0, step_time=2.0)
    for key in ("rise_s", "iae", "itae", "settle_s"):
        assert shifted[key] == pytest.approx(full[key], rel=1e-6, abs=2 * DT)


def test_not_settled_reports_window_end_and_never_left_band_reports_zero():
    wobble = 2.0 + 0.1 * np.sin(3 * T)
    assert compute_metrics(T, wobble, np.zeros_like(T), 2.0, 10.0)["settle_s"] == pytest.approx(10.0)
    assert compute_metrics(T, np.full_like(T, 2.0), np.zeros_like(T), 2.0, 10.0)["settle_s"] == 0.0


def test_never_reaching_the_level_gives_nan_rise():
    assert math.isnan(compute_metrics(T, np.full_like(T, 0.5), np.zeros_like(T), 2.0, 10.0)["rise_s"])


def test_batched_equals_row_by_row():
    ys = np.stack([first_order(tau) for tau in (0.3, 0.5, 0.9)])
    us = np.stack([np.cos(T * k) for k in (1, 2, 3)])
    batched = compute_metrics(T, ys, us, 2.0, 8.0)
    for i in range(3):
        single = compute_metrics(T, ys[i], us[i], 2.0, 8.0)
        for key, value in single.items():
            assert batched[key][i] == pytest.approx(value, rel=1e-12)
    summary = summarize(batched)
    assert summary["iae"]["mean"] == pytest.approx(np.mean(batched["iae"]))
    assert summary["iae"]["std"] == pytest.approx(np.std(batched["iae"], ddof=1))


@pytest.mark.parametrize(
    ("kwargs", "fragment"),
    [
        ({"y": np.full(10, np.nan)}, "NaN"),
        ({"y": np.zeros(5)}, "lengths differ"),
        ({"window": 20.0}, "window ends"),
        ({"reference": 0.0}, "reference level is 0"),
    ],
)
def test_bad_input_is_refused(kwargs, fragment):
    t = np.arange(10) * 0.1
    args = {"y": np.linspace(0, 2, 10), "u": np.zeros(10), "reference": 2.0, "window": 0.9} | kwargs
    with pytest.raises(MetricsError, match=fragment):
        compute_metrics(t, args["y"], args["u"], args["reference"], args["window"])


def test_non_uniform_grid_is_refused():
    t = np.array([0, 0.1, 0.3, 0.4])
    with pytest.raises(MetricsError, match="not uniform"):
        compute_metrics(t, np.ones(4), np.ones(4), 1.0)
