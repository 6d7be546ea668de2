"""Timing honesty: find the outlier, backward, duplicated and repeated stamps and the gaps of a series.

A real bag is not a uniform grid. Before any metric is computed, each series the metrics use is
cleaned here and every change is reported (where, how long): an isolated stamp far from both its
neighbours (a clock glitch) is dropped, stamps that go backwards are sorted, exact duplicates
(same stamp and value) are dropped, and stamps that repeat with different values (a quantised clock)
are spread evenly over their quantum. Steps longer than ``GAP_FACTOR`` median periods are gaps: the
analyzer refuses metrics across one unless the user chose how to fill it (``GAP_MODES``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from surge_sil.core.errors import SurgeSilError
from surge_sil.errors import ExitCode

__all__ = ["GAP_FACTOR", "GAP_MODES", "Gap", "Timed", "TimingError", "clean"]

#: A step longer than this many median periods is a gap (a real 50 Hz Odometry jitters well inside it).
GAP_FACTOR = 5.0
#: How metrics across a gap are computed when the user asks for them (default: refused).
GAP_MODES = ("refuse", "interpolate", "hold", "split")


class TimingError(SurgeSilError):
    """The bag's timing does not allow the metrics asked for (a gap in the window, stamps never advancing)."""

    exit_code = ExitCode.TIMING


@dataclass(frozen=True)
class Gap:
    """A stretch without samples: from ``start_ns`` (last sample before) for ``length_ns``."""

    start_ns: int
    length_ns: int


@dataclass
class Timed:
    """A cleaned series: sorted, strictly increasing stamps [ns], values, its gaps and what was changed."""

    stamps_ns: np.ndarray
    values: np.ndarray
    period_ns: float
    gaps: list[Gap] = field(default_factory=list)
    findings: list[str] = field(default_factory=list)


def _at(stamp_ns: float, origin_ns: int) -> str:
    return f"t = {(stamp_ns - origin_ns) / 1e9:.3f} s"


def _median_period(stamps: np.ndarray) -> float:
    steps = np.diff(stamps)
    steps = np.abs(steps[steps != 0])
    return float(np.median(steps)) if steps.size else 0.0


def _isolated(stamps: np.ndarray, limit: float) -> np.ndarray:
    """Mask of stamps far (> ``limit``) from both neighbours while the neighbours are close to each other."""
    n = stamps.size
    mask = np.zeros(n, dtype=bool)
    if n < 3:
        return mask
    before = stamps[1:-1] - stamps[:-2]
    after = stamps[2:] - stamps[1:-1]
    bridged = np.abs(stamps[2:] - stamps[:-2]) <= limit
    mask[1:-1] = (
        (np.abs(before) > limit) & (np.abs(after) > limit) & (np.sign(before) != np.sign(after)) & bridged
    )
    if n >= 4:  # a lone first or last stamp far from a regular rest
        mask[0] = abs(stamps[1] - stamps[0]) > 10 * limit and abs(stamps[2] - stamps[1]) <= limit
        mask[-1] = abs(stamps[-1] - stamps[-2]) > 10 * limit and abs(stamps[-2] - stamps[-3]) <= limit
    return mask


def clean(stamps_ns: np.ndarray, values: np.ndarray, name: str, origin_ns: int | None = None) -> Timed:
    """Clean one series (file order in, sorted out) and say what was done; ``name`` labels the findings."""
    stamps = np.asarray(stamps_ns, dtype=np.int64)
    values = np.asarray(values, dtype=np.float64)
    findings: list[str] = []
    origin = int(stamps.min()) if origin_ns is None and stamps.size else int(origin_ns or 0)
    period = _median_period(stamps)
    if period > 0:
        outliers = _isolated(stamps.astype(np.float64), GAP_FACTOR * period)
        if outliers.any():
            index = np.flatnonzero(outliers)
            keep = ~outliers
            origin = int(stamps[keep].min()) if origin_ns is None else origin
            worst = index[np.argmax(np.abs(stamps[index] - np.median(stamps[keep])))]
            neighbour = stamps[worst - 1] if worst > 0 else stamps[worst + 1]
            findings.append(
                f"{name}: {index.size} isolated stamp(s) far from their neighbours dropped "
                f"(message {worst}: {(stamps[worst] - neighbour) / 1e9:+.3f} s off, "
                f"at {_at(neighbour, origin)})"
            )
            stamps, values = stamps[keep], values[keep]
    steps = np.diff(stamps)
    backwards = np.flatnonzero(steps < 0)
    if backwards.size:
        worst = backwards[np.argmin(steps[backwards])]
        findings.append(
            f"{name}: {backwards.size} stamp(s) go backwards (largest {-steps[worst] / 1e9:.3f} s at "
            f"{_at(stamps[worst], origin)}); sorted by stamp"
        )
        order = np.argsort(stamps, kind="stable")
        stamps, values = stamps[order], values[order]
        steps = np.diff(stamps)
    repeated = steps == 0
    if repeated.any():
        duplicate = repeated & (values[1:] == values[:-1])
        if duplicate.any():
            keep = np.concatenate(([True], ~duplicate))
            findings.append(
                f"{name}: {int(duplicate.sum())} duplicated message(s) (same stamp and value) dropped"
            )
            stamps, values = stamps[keep], values[keep]
            steps = np.diff(stamps)
            repeated = steps == 0
    if repeated.any():
        stamps, quantum = _spread(stamps)
        findings.append(
            f"{name}: {int(repeated.sum())} of {stamps.size} stamps repeat (clock quantised to about "
            f"{quantum / 1e6:.3g} ms); messages sharing a stamp spread evenly over it"
        )
        steps = np.diff(stamps)
    if stamps.size < 2 or not np.all(steps > 0):
        raise TimingError(f"{name}: the stamps do not advance ({stamps.size} distinct)")
    period = float(np.median(steps))
    gap_index = np.flatnonzero(steps > GAP_FACTOR * period)
    gaps = [Gap(int(stamps[i]), int(steps[i])) for i in gap_index]
    return Timed(stamps, values, period, gaps, findings)


def _spread(stamps: np.ndarray) -> tuple[np.ndarray, float]:
    """Stamps of runs that share one value spread evenly up to the next distinct stamp (a robust grid)."""
    unique, first, counts = np.unique(stamps, return_index=True, return_counts=True)
    quantum = float(np.median(np.diff(unique))) if unique.size > 1 else 1.0
    following = np.append(unique[1:], unique[-1] + quantum)
    width = np.minimum(following - unique, quantum)
    rank = np.arange(stamps.size) - np.repeat(first, counts)
    spread = np.repeat(unique, counts) + np.round(rank * np.repeat(width / counts, counts)).astype(np.int64)
    return spread, quantum
