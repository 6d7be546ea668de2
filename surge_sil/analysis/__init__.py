"""Metrics, plots and an HTML report from recorded bags (submodules load on first use)."""

from surge_sil._lazy import lazy_face

__all__, __getattr__, __dir__ = lazy_face(
    __name__,
    {
        "analyzer": (
            "AnalysisError",
            "AnalysisOptions",
            "Run",
            "analyze_bag",
            "analyze_bags",
            "best_entries",
            "results_table",
        ),
        "plots": ("FIGURE_NAMES", "make_figures"),
        "report": ("FIGURE_CAPTIONS", "build_report"),
        "synthetic": ("payloads", "write_signal_bag"),
    },
)
