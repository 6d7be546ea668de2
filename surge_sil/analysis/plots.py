"""Figures like the study's: speed vs reference, |e(t)|, u(t) and d(t), all runs overlaid, with a zoom panel.

Matplotlib with the Agg backend (no display needed); figures are returned as PNG bytes so the HTML
report can embed them and ``--plots DIR`` can write them.
"""

from __future__ import annotations

import contextlib
import io
from collections.abc import Sequence
from functools import partial

import numpy as np

from surge_sil.analysis.analyzer import Run
from surge_sil.core.errors import SurgeSilError
from surge_sil.interface import TOPIC_DISTURBANCE

__all__ = ["FIGURE_NAMES", "make_figures", "preload"]

MAX_POINTS = 20000  # full-run panels are decimated to at most this many points per line
ZOOM_SECONDS = 3.0
LINE_STYLES = ("-", "--", "-.")
#: Longest label or title drawn: wider than the figure anyway, and matplotlib's layout of a 30,000-character
#: label read from a bag took 18 s (3 MB: over a minute and 868 MB).
MAX_TEXT_CHARS = 120
FIGURE_NAMES = ("speed", "error", "command", "disturbance")
#: Largest |value| drawn: matplotlib's axis scaling overflows float64 on values near 1e308.
MAX_DRAWN = 1e300
#: Panel heights and margins (fractions of the figure). Fixed, not constrained layout, which measured every
#: label of every figure again and cost ~0.15 s a figure: a third of a campaign report's figures.
FIXED_LAYOUT = {
    "height_ratios": [3, 2],
    "left": 0.085,
    "right": 0.985,
    "top": 0.955,
    "bottom": 0.065,
    "hspace": 0.3,
}


def _decimate(t: np.ndarray, values: np.ndarray, limit: int = MAX_POINTS) -> tuple[np.ndarray, np.ndarray]:
    """Min/max decimation so that noise envelopes survive in long runs."""
    if t.size <= limit:
        return t, values
    bins = limit // 2
    usable = (t.size // bins) * bins
    tb = t[:usable].reshape(bins, -1)
    vb = values[:usable].reshape(bins, -1)
    lo, hi = vb.argmin(axis=1), vb.argmax(axis=1)
    first, second = np.minimum(lo, hi), np.maximum(lo, hi)
    rows = np.arange(bins)
    times = np.column_stack((tb[rows, first], tb[rows, second])).ravel()
    kept = np.column_stack((vb[rows, first], vb[rows, second])).ravel()
    return times, kept


def _zoom_seconds(runs: Sequence[Run]) -> float:
    duration = min(float(run.t[-1] - run.step_time) for run in runs)
    return min(ZOOM_SECONDS, duration)


def _text(label: str) -> str:
    """A bag-supplied label shown literally ('$' would start mathtext), cut to ``MAX_TEXT_CHARS`` with '…'."""
    if len(label) > MAX_TEXT_CHARS:
        label = label[: MAX_TEXT_CHARS - 1] + "…"
    return label.replace("$", r"\$")


def _figure(runs: Sequence[Run], title: str, ylabel: str, signal, reference: bool = False) -> bytes:
    """A two-panel figure: the whole run on top, the first seconds after the step below."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    zoom = _zoom_seconds(runs)
    figure, (full, detail) = plt.subplots(2, 1, figsize=(10, 7.5), gridspec_kw=FIXED_LAYOUT)
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    # the smoothest command is drawn on top, so noisy runs do not hide it; styles tell identical runs apart
    roughness = sorted(range(len(runs)), key=lambda i: -runs[i].metrics["du2"])
    for index, run in enumerate(runs):
        values = signal(run)
        if values is None:
            continue
        style = {
            "color": colours[index % len(colours)],
            "linestyle": LINE_STYLES[index % len(LINE_STYLES)],
            "zorder": 2 + roughness.index(index),
            "alpha": 0.9,
            "label": _text(run.label),
        }
        t = run.t - run.step_time
        full.plot(*_decimate(t, values), linewidth=0.9, **style)
        shown = (t >= -0.05 * zoom) & (t <= zoom)
        detail.plot(t[shown], values[shown], linewidth=1.3, **style)
    if reference:
        run = runs[0]
        t = run.t - run.step_time
        for axes, limit in ((full, None), (detail, zoom)):
            shown = np.ones(t.size, bool) if limit is None else (t >= -0.05 * zoom) & (t <= limit)
            axes.plot(
                t[shown], run.r[shown], color="black", linestyle="--", linewidth=1.2, label="reference r"
            )
    full.set_title(_text(title))
    detail.set_title(f"first {zoom:g} s")
    for axes in (full, detail):
        axes.set_xlabel("time since step t [s]")
        axes.set_ylabel(ylabel)
        axes.grid(True, alpha=0.3)
    detail.set_xlim(-0.05 * zoom, zoom)
    full.legend(loc="best", fontsize="small", ncols=2 if len(runs) > 3 else 1)
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", dpi=110)
    plt.close(figure)
    return buffer.getvalue()


def preload() -> None:
    """Import matplotlib (Agg) ahead of the figures, e.g. in a thread while runs go on (~0.5 s).

    Any failure is left to ``make_figures``, which reports it in one line.
    """
    with contextlib.suppress(Exception):
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot  # noqa: F401


def make_figures(runs: Sequence[Run], workers: int = 1) -> dict[str, bytes]:
    """PNG bytes per figure: ``speed``, ``error``, ``command`` and, if recorded, ``disturbance``.

    With ``workers`` > 1 the figures are drawn side by side on forks of this process (``forked_map``).
    """
    from surge_sil.parallel import forked_map

    names = [name for name in FIGURE_NAMES if name != "disturbance" or any(r.d is not None for r in runs)]
    _require_drawable(runs)
    try:
        return dict(zip(names, forked_map(partial(_draw, runs), names, workers), strict=True))
    except Exception as error:  # noqa: BLE001 - a font, backend or layout failure of matplotlib
        raise PlotError(f"cannot draw the figures: {type(error).__name__}: {str(error)[:200]}") from None


class PlotError(SurgeSilError):
    """Matplotlib could not draw a figure; no partial output is written."""


def _require_drawable(runs: Sequence[Run]) -> None:
    """Refuse, in one line, a signal too large for a figure's axes (matplotlib would warn, then fail)."""
    for run in runs:
        for what, values in (
            ("speed", run.y),
            ("command", run.u),
            ("reference", run.r),
            ("disturbance", run.d),
        ):
            finite = np.abs(values[np.isfinite(values)]) if values is not None else np.empty(0)
            if finite.size and finite.max() > MAX_DRAWN:
                raise PlotError(
                    f"cannot draw the figures: {run.path}: its {what} reaches {finite.max():.3g}, beyond "
                    f"what a figure's axes can scale ({MAX_DRAWN:g}); analyse it without --plots and --report"
                )


def _draw(runs: Sequence[Run], name: str) -> bytes:
    """Figure ``name`` of FIGURE_NAMES (a module-level function: forks get it by name)."""
    if name == "speed":
        title = f"Surge speed y(t) vs reference ({runs[0].speed_topic})"
        return _figure(runs, title, "speed [m/s]", lambda run: run.y, reference=True)
    if name == "error":
        title = "Absolute tracking error |e(t)| = |r − y|"
        return _figure(runs, title, "|e| [m/s]", lambda run: np.abs(run.r - run.y))
    if name == "command":
        title = f"Controller output u(t) ({runs[0].command_topic})"
        return _figure(runs, title, "thrust command u [N]", lambda run: run.u)
    title = f"Wave disturbance d(t) ({TOPIC_DISTURBANCE})"
    return _figure(runs, title, "force d [N]", lambda run: run.d)
