"""The paper's two tables beside our continuous and sampled results (``surge-sil reproduce`` prints them).

Relative differences, Monte-Carlo z-scores for noise+wave, and the inconsistencies the numbers expose.
"""

from __future__ import annotations

import math
from typing import Any

from surge_sil.core.config import SilConfig
from surge_sil.core.metrics import METRIC_KEYS, summarize
from surge_sil.core.paper import (
    PAPER_FIGURE_INITIAL_SPEED,
    PAPER_NOISE_WAVE,
    PAPER_NOMINAL,
    within_paper_tolerance,
)
from surge_sil.core.simulate import simulate
from surge_sil.formatting import format_number
from surge_sil.montecarlo import monte_carlo
from surge_sil.parallel import ParallelMap

__all__ = ["NOISE_WAVE_TOLERANCE", "findings", "noise_wave_rows", "nominal_rows", "relative"]

#: The noise+wave means are compared at this relative tolerance (SPEC §6: "expect means within ~6 %").
NOISE_WAVE_TOLERANCE = 0.06


def relative(ours: float, paper: float) -> float:
    """Relative difference (ours − paper)/|paper|; NaN when the paper value is 0."""
    return (ours - paper) / abs(paper) if paper else math.nan


def nominal_rows(config: SilConfig, seed: int, *, method: str) -> dict[str, dict[str, dict[str, Any]]]:
    """Preset -> metric -> {paper, continuous, sampled, rel_continuous, rel_sampled, ok_continuous}.

    ``method`` discretises the controller of the sampled rows (at the plant's rate).
    """
    table: dict[str, dict[str, dict[str, Any]]] = {}
    for preset, paper in PAPER_NOMINAL.items():
        ours = {
            mode: simulate(config, "nominal", preset, mode=mode, seed=seed, method=method).metrics()
            for mode in ("continuous", "sampled")
        }
        table[preset] = {}
        for key in METRIC_KEYS:
            c, s = float(ours["continuous"][key][0]), float(ours["sampled"][key][0])
            table[preset][key] = {
                "paper": paper[key],
                "continuous": c,
                "sampled": s,
                "rel_continuous": relative(c, paper[key]),
                "rel_sampled": relative(s, paper[key]),
                "ok_continuous": within_paper_tolerance(key, c, paper[key]),
            }
    return table


def noise_wave_rows(
    config: SilConfig, seed: int, runs: int, mapper: ParallelMap, *, method: str
) -> dict[str, dict[str, dict[str, Any]]]:
    """Preset -> metric -> {paper, mean, std, z, rel, sampled_mean} over seeds seed … seed+runs−1.

    ``sampled_mean`` is that of the sampled mode, its controller discretised by ``method``.
    """
    seeds = list(range(seed, seed + runs))
    presets = list(PAPER_NOISE_WAVE)
    continuous = monte_carlo(mapper, config, "noise_wave", presets, seeds, mode="continuous")
    sampled = monte_carlo(mapper, config, "noise_wave", presets, seeds, mode="sampled", method=method)
    table: dict[str, dict[str, dict[str, Any]]] = {}
    for preset, paper in PAPER_NOISE_WAVE.items():
        cont, samp = summarize(continuous[preset]), summarize(sampled[preset])
        table[preset] = {}
        for key in METRIC_KEYS:
            mean, std = cont[key]["mean"], cont[key]["std"]
            table[preset][key] = {
                "paper": paper[key],
                "mean": mean,
                "std": std,
                "z": (paper[key] - mean) / std if std > 0 else math.nan,
                "rel": relative(mean, paper[key]),
                "sampled_mean": samp[key]["mean"],
            }
    return table


def findings(config: SilConfig, nominal: dict, noise_wave: dict) -> list[str]:
    """The paper's inconsistencies, each backed by a number computed in this run."""
    pso, de = nominal["pid_pso"], nominal["pid_de"]
    differing = [
        k
        for k in METRIC_KEYS
        if abs(pso[k]["continuous"] - de[k]["continuous"]) > 1e-9 * abs(de[k]["continuous"])
    ]
    ratios = [PAPER_NOMINAL[p]["iae"] / PAPER_NOMINAL[p]["mae"] for p in PAPER_NOMINAL]
    wave = {
        p: float(simulate(config, "wave", p, mode="continuous").metrics()["itae"][0])
        for p in ("mrc", "pid_woa")
    }
    out_of_band = [
        f"{p}.{k} {100 * v['rel']:+.1f} % (z = {v['z']:+.2f})"
        for p, row in noise_wave.items()
        for k, v in row.items()
        if k != "settle_s" and abs(v["rel"]) > NOISE_WAVE_TOLERANCE
    ]
    settle = [
        f"{p} {row['settle_s']['mean']:.1f} ± {row['settle_s']['std']:.1f} s" for p, row in noise_wave.items()
    ]
    lines = [
        "The PSO rows copy the DE rows digit for digit, yet the gains differ (Kd 0.067 vs 0, Tf 670.8 vs "
        f"571.4) and so do their responses here in {', '.join(differing) or 'no column'} (e.g. ∫(Δu)² "
        f"{format_number(pso['du2']['continuous'])} vs {format_number(de['du2']['continuous'])}); "
        "the printed row is the pid_de one.",
        f"The NOMINAL caption says T = 50 s, but IAE/MAE = {min(ratios):.2f} … {max(ratios):.2f} in every "
        "row: the metrics were taken over Tw = 8 s (used here).",
        f"The paper's figure data start at y(0) ≈ {PAPER_FIGURE_INITIAL_SPEED[0]}–"
        f"{PAPER_FIGURE_INITIAL_SPEED[1]} m/s, but the tables and every design start from rest "
        "(y(0) = 0); the figures match neither.",
        "NOISE+WAVE is one unknown MATLAB noise record, so only its distribution is reproducible. Even "
        f"without noise, the wave alone gives ITAE {wave['mrc']:.2f} (mrc) and {wave['pid_woa']:.2f} "
        f"(pid_woa), above the paper's noise+wave {PAPER_NOISE_WAVE['mrc']['itae']} and "
        f"{PAPER_NOISE_WAVE['pid_woa']['itae']}: its record lowered the time-weighted error by chance or "
        "by an unreported difference.",
        "Means outside ±6 % of the paper: " + ("; ".join(out_of_band) if out_of_band else "none") + ".",
        "Settling under noise+wave is decided by when the last noise/wave excursion leaves the ±2 % band: "
        + "; ".join(settle)
        + " (not a target).",
        "The PID gains are not optima of the stated cost under any weights we tried, and MRC-R*'s "
        "(3.36, 0.09) is the coarse-grid answer, not the fine-grid optimum: see "
        "`surge-sil tune --evaluate pid_woa` and `surge-sil tune --retune mrc`.",
    ]
    return lines
