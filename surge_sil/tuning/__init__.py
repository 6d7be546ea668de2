"""PID tuning on the paper's multi-scenario cost J (PSO, DE, WOA) and the MRC retune (load on first use)."""

from surge_sil._lazy import lazy_face

__all__, __getattr__, __dir__ = lazy_face(
    __name__,
    {
        "cost": ("COST_METRICS", "Breakdown", "Cost", "scenario_cost"),
        "errors": ("TuningError", "TuningNameError"),
        "methods": ("SearchResult", "minimise", "population_size"),
        "retune": (
            "GridResult",
            "explain",
            "linspace_grid",
            "parse_linspace",
            "parse_steps",
            "retune_mrc",
            "step_grid",
        ),
        "run": ("TuneResult", "evaluate_presets", "preset_names_in", "tune", "write_preset"),
        "settings": ("METHODS", "PARAMETER_NAMES", "TuningSettings", "load_settings"),
    },
)
