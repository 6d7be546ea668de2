"""The functional core: plant, disturbances, controllers, metrics, simulation (no rclpy; lazy face)."""

from surge_sil._lazy import lazy_face

__all__, __getattr__, __dir__ = lazy_face(
    __name__,
    {
        "config": (
            "CONFIG_FILES",
            "ControllerSpec",
            "PlantConfig",
            "ScenarioConfig",
            "SilConfig",
            "default_config_files",
            "load_config",
        ),
        "controllers": ("METHODS", "ContinuousController", "DiscreteController", "design", "discretize"),
        "disturbances": ("SensorNoise", "Wave"),
        "errors": (
            "ConfigError",
            "DesignError",
            "MetricsError",
            "SimulationError",
            "SurgeSilError",
            "UnknownNameError",
        ),
        "metrics": ("METRIC_KEYS", "METRIC_LABELS", "compute_metrics", "summarize"),
        "plant": ("Plant",),
        "scenarios": ("exogenous",),
        "simulate": ("MODES", "SimResult", "simulate"),
    },
)
