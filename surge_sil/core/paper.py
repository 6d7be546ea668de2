"""The source study's published tables (SPEC §6), for reproduction reports and tests."""

from __future__ import annotations

from surge_sil.core.metrics import METRIC_KEYS

_NOMINAL_ROWS = {
    "mrc": (0.58, 1.00, 0.11, 0.388, 0.107, 0.86, 0.24, 21987.0, 357742.0),
    "mrc_r": (0.89, 1.51, 0.14, 0.465, 0.157, 1.25, 0.52, 14162.1, 113944.9),
    "imc": (0.84, 1.50, 0.00, 0.454, 0.150, 1.20, 0.48, 15141.0, 138020.1),
    "pid_pso": (0.75, 4.63, 20.29, 0.401, 0.219, 1.75, 2.78, 19505.7, 34176.2),
    "pid_de": (0.75, 4.63, 20.29, 0.401, 0.219, 1.75, 2.78, 19505.7, 34176.2),
    "pid_woa": (1.02, 4.18, 2.69, 0.366, 0.144, 1.15, 1.18, 16120.4, 59097.8),
}
_NOISE_WAVE_ROWS = {
    "mrc": (0.57, 46.47, 4.10, 0.162, 0.059, 2.95, 53.56, 24415.6, 521929.2),
    "mrc_r": (0.87, 48.86, 5.40, 0.198, 0.086, 4.31, 79.02, 16196.3, 143991.0),
    "imc": (0.82, 48.82, 5.20, 0.193, 0.082, 4.12, 75.74, 17215.0, 169479.8),
    "pid_pso": (0.74, 49.05, 21.39, 0.162, 0.047, 2.37, 20.95, 30405.5, 6.824e8),
    "pid_de": (0.74, 49.05, 21.39, 0.162, 0.047, 2.37, 20.95, 30405.5, 6.824e8),
    "pid_woa": (1.00, 46.35, 4.68, 0.154, 0.064, 3.18, 52.03, 29091.9, 8.686e8),
}
#: Printed value strings, to derive "half a unit of the last printed digit" tolerances.
_PRINTED_DECIMALS = {
    "rise_s": 2,
    "settle_s": 2,
    "overshoot_pct": 2,
    "rms": 3,
    "mae": 3,
    "iae": 2,
    "itae": 2,
    "u2": 1,
    "du2": 1,
}

PAPER_NOMINAL: dict[str, dict[str, float]] = {
    p: dict(zip(METRIC_KEYS, row, strict=True)) for p, row in _NOMINAL_ROWS.items()
}
PAPER_NOISE_WAVE: dict[str, dict[str, float]] = {
    p: dict(zip(METRIC_KEYS, row, strict=True)) for p, row in _NOISE_WAVE_ROWS.items()
}
PAPER_TABLES = {"nominal": PAPER_NOMINAL, "noise_wave": PAPER_NOISE_WAVE}
#: First point of the y(t) curves in the paper's figure data (pgfplots), m/s; the model starts at rest.
PAPER_FIGURE_INITIAL_SPEED = (1.7, 1.8)


def half_last_digit(key: str) -> float:
    """Half a unit of the last digit the paper prints for a nominal-table column."""
    return 0.5 * 10.0 ** -_PRINTED_DECIMALS[key]


def within_paper_tolerance(key: str, ours: float, paper: float, relative: float = 0.02) -> bool:
    """SPEC §6 acceptance: within ``relative`` of the paper, or within half its last printed digit."""
    return abs(ours - paper) <= max(relative * abs(paper), half_last_digit(key))
