"""The study's metrics (SPEC §5) on a uniform grid, batched over any leading axes.

Errors are e = r − y on the true speed (or the measured one); integrals are trapezoids over the
evaluation window [0, Tw]; ``du2`` = Σ (u_{k+1} − u_k)² / dt scales as 1/dt² under noise.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from surge_sil.core.errors import MetricsError

METRIC_KEYS = ("rise_s", "settle_s", "overshoot_pct", "rms", "mae", "iae", "itae", "u2", "du2")
METRIC_LABELS = {
    "rise_s": "rise [s]",
    "settle_s": "settle [s]",
    "overshoot_pct": "OS [%]",
    "rms": "RMS",
    "mae": "MAE",
    "iae": "IAE",
    "itae": "ITAE",
    "u2": "∫u²dt",
    "du2": "∫(Δu)²dt",
}
#: Half-width of the settling band as a fraction of the reference.
SETTLING_BAND = 0.02
_TIME_SLACK = 1e-9


def _trapezoid(values: np.ndarray, dt: float) -> np.ndarray:
    """Trapezoid integral on a uniform grid, in one pass (no shifted copies)."""
    return dt * (values.sum(axis=-1) - 0.5 * (values[..., 0] + values[..., -1]))


def _crossing_time(y: np.ndarray, t: np.ndarray, level: np.ndarray) -> np.ndarray:
    """First time y reaches ``level`` (rising), linearly interpolated between samples; NaN if never."""
    reached = y >= level[..., None]
    index = reached.argmax(axis=-1)
    ever = reached.any(axis=-1)
    prev = np.maximum(index - 1, 0)
    y0 = np.take_along_axis(y, prev[..., None], -1)[..., 0]
    y1 = np.take_along_axis(y, index[..., None], -1)[..., 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        fraction = np.where(y1 != y0, (level - y0) / (y1 - y0), 0.0)
    crossing = np.where(index == 0, t[0], t[prev] + fraction * (t[index] - t[prev]))
    return np.where(ever, crossing, np.nan)


def compute_metrics(
    t: np.ndarray,
    y: np.ndarray,
    u: np.ndarray,
    reference: float | np.ndarray,
    window: float | None = None,
    *,
    step_time: float = 0.0,
) -> dict[str, np.ndarray | float]:
    """All SPEC §5 metrics of y (…, N) and u (…, N) on grid t (N,), over [step_time, step_time + window].

    ``reference`` is the step level (scalar) or a reference signal (…, N) whose final value is the level.
    Returns floats for 1-D input, arrays shaped like the leading axes otherwise. A run that never
    leaves the ±2 % band has settle 0; one still outside it at the window's end has settle = Tw.
    """
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    u = np.asarray(u, dtype=float)
    if t.ndim != 1 or t.size < 2:
        raise MetricsError(f"need a 1-D time grid of at least 2 samples, got shape {t.shape}")
    if y.shape[-1] != t.size or u.shape[-1] != t.size:
        raise MetricsError(
            f"signal lengths differ from the time grid: t {t.size}, y {y.shape[-1]}, u {u.shape[-1]}"
        )
    steps = np.diff(t)
    dt = float(steps.mean())
    if not np.allclose(steps, dt, rtol=1e-6, atol=1e-12):
        raise MetricsError("the time grid is not uniform; resample before computing metrics")
    start = int(np.searchsorted(t, step_time - _TIME_SLACK))
    end_time = t[-1] if window is None else step_time + window
    if end_time > t[-1] + _TIME_SLACK + dt / 2:
        raise MetricsError(f"evaluation window ends at {end_time:g} s but the signals end at {t[-1]:g} s")
    stop = int(np.searchsorted(t, end_time + _TIME_SLACK, side="right"))
    if stop - start < 2:
        raise MetricsError("evaluation window holds fewer than 2 samples")
    tw = t[start:stop] - t[start]
    y, u = y[..., start:stop], u[..., start:stop]
    r = np.asarray(reference, dtype=float)
    r = r[..., start:stop] if r.ndim and r.shape[-1] == t.size else r[..., None] if r.ndim else r
    level = np.broadcast_to(r, y.shape)[..., -1]
    if not (np.all(np.isfinite(y)) and np.all(np.isfinite(u))):
        raise MetricsError("signals contain NaN or inf")
    if np.any(level == 0):
        raise MetricsError("reference level is 0: rise, settle and overshoot are undefined")
    error = r - y
    span = tw[-1]
    abs_error = np.abs(error)
    normalised = y / level[..., None]
    rise = _crossing_time(normalised, tw, np.full(level.shape, 0.9)) - _crossing_time(
        normalised, tw, np.full(level.shape, 0.1)
    )
    outside = np.abs(y - level[..., None]) > SETTLING_BAND * np.abs(level[..., None])
    last = outside.shape[-1] - 1 - outside[..., ::-1].argmax(axis=-1)
    settle = np.where(outside.any(axis=-1), tw[np.minimum(last + 1, tw.size - 1)], 0.0)
    settle = np.where(outside[..., -1], span, settle)
    result = {
        "rise_s": rise,
        "settle_s": settle,
        "overshoot_pct": np.maximum(0.0, (normalised.max(axis=-1) - 1.0)) * 100.0,
        "rms": np.sqrt(_trapezoid(error**2, dt) / span),
        "mae": _trapezoid(abs_error, dt) / span,
        "iae": _trapezoid(abs_error, dt),
        "itae": _trapezoid(tw * abs_error, dt),
        "u2": _trapezoid(u**2, dt),
        "du2": (np.diff(u, axis=-1) ** 2).sum(axis=-1) / dt,
    }
    if y.ndim == 1:
        return {key: float(value) for key, value in result.items()}
    return result


def summarize(batched: Mapping[str, np.ndarray]) -> dict[str, dict[str, float]]:
    """Monte-Carlo summary of batched metrics: mean and sample std (ddof=1) of each key."""
    out = {}
    for key, values in batched.items():
        values = np.asarray(values, dtype=float).ravel()
        out[key] = {
            "mean": float(np.mean(values)),
            "std": float(np.std(values, ddof=1)) if values.size > 1 else 0.0,
        }
    return out
