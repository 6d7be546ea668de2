"""The paper's multi-scenario cost J (§IV), evaluated for a whole population in one batched simulation.

J(θ) = Σ_s w_T ITAE_s + w_I IAE_s + w_U ∫u_s² + w_D ∫u̇_s² + ρ max(0, OS_s − OS_ref)², with every metric
from ``surge_sil.core.metrics.compute_metrics`` on the scenario's evaluation window, so J is exactly
what ``simulate`` reports for the same gains. The paper prints the ρ term outside the bracket but indexes
OS by scenario, so it is applied per scenario and summed. A candidate whose closed loop is unstable
(continuous loop, and in ``sampled`` mode the discrete loop too) costs ``unstable_cost``. Scenarios
differ only in which exogenous inputs are on, so the response to each distinct input signal (step,
wave, noise record) is simulated once for all candidates and scenarios are sums of them
(superposition of the linear closed loop).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from functools import cache

import numpy as np
from threadpoolctl import ThreadpoolController

from surge_sil.core.config import ScenarioConfig, SilConfig
from surge_sil.core.lti import sample_system
from surge_sil.core.metrics import compute_metrics
from surge_sil.core.plant import plant_state_space
from surge_sil.core.scenarios import exogenous
from surge_sil.tuning.batch import Batch, closed_loop, pid_batch, simulate_lifted
from surge_sil.tuning.errors import TuningError, TuningNameError
from surge_sil.tuning.settings import PARAMETER_NAMES, WEIGHT_KEYS, TuningSettings

#: Metric keys that enter J, in report order.
COST_METRICS = ("itae", "iae", "u2", "du2", "overshoot_pct")
#: Candidates simulated per batch: larger batches spill the caches (outputs are P × 2 × E × N doubles).
CHUNK = 32


@dataclass(frozen=True)
class Breakdown:
    """J of each candidate (P,), its per-scenario parts and metrics (arrays (P,)), and stability (P,)."""

    total: np.ndarray
    scenario_cost: dict[str, np.ndarray]
    metrics: dict[str, dict[str, np.ndarray]]
    stable: np.ndarray

    def candidate(self, index: int) -> dict[str, dict[str, float]]:
        """One candidate's report: {scenario: {itae, iae, u2, du2, overshoot_pct, J}}."""
        return {
            s: {
                **{k: float(self.metrics[s][k][index]) for k in COST_METRICS},
                "J": float(self.scenario_cost[s][index]),
            }
            for s in self.scenario_cost
        }


def scenario_cost(metrics: Mapping[str, np.ndarray | float], settings: TuningSettings) -> np.ndarray:
    """One scenario's share of J from its metrics (arrays or floats)."""
    w = settings.weights
    excess = np.maximum(0.0, np.asarray(metrics["overshoot_pct"]) - settings.overshoot_ref)
    terms = sum(getattr(w, key) * np.asarray(metrics[key]) for key in WEIGHT_KEYS)
    return terms + settings.overshoot_weight * excess**2


@cache
def _blas_threads() -> ThreadpoolController:
    """BLAS thread control: the batched products are small, so one thread is fastest on a shared machine."""
    return ThreadpoolController()


class Cost:
    """J for the configured plant and scenarios; call with θ of shape (P, 4) → J of shape (P,).

    Picklable (plain arrays and dataclasses), so process pools and Dask workers can evaluate chunks.
    """

    def __init__(
        self,
        config: SilConfig,
        settings: TuningSettings,
        *,
        mode: str | None = None,
        scenarios: tuple[str, ...] | None = None,
    ) -> None:
        self.config = config
        self.settings = settings
        self.mode = mode or settings.mode
        names = scenarios or settings.scenarios
        unknown = [s for s in names if s not in config.scenarios]
        if unknown:
            raise TuningNameError("scenario", unknown[0], list(config.scenarios))
        if not config.plant.is_linear:
            raise TuningError("tuning needs the linear plant (plant.nonlinear and plant.actuator off)")
        self.scenarios: dict[str, ScenarioConfig] = {s: config.scenarios[s] for s in names}
        self.dt = config.plant.dt
        self.plant = plant_state_space(config.plant)
        self.plant_discrete = sample_system(self.plant, self.dt)
        self._build_signals()

    def _build_signals(self) -> None:
        """Exogenous inputs per scenario, cut at the evaluation window, and the distinct ones to simulate."""
        self.samples: dict[str, int] = {}
        self.uses: dict[str, list[tuple[int, int]]] = {}  # scenario -> [(channel, signal id)]
        self.signals: list[tuple[int, np.ndarray]] = []  # (channel, longest signal)
        for name, scenario in self.scenarios.items():
            samples = round(scenario.window / self.dt) + 1
            ex = exogenous(scenario, self.dt, [self.settings.noise_seed], samples)
            self.samples[name] = samples
            self.uses[name] = []
            for channel, values in enumerate((ex.r, ex.d[0], ex.n[0])):
                if not np.any(values):
                    continue
                self.uses[name].append((channel, self._signal_id(channel, values)))
        longest = max(values.size for _, values in self.signals)
        self.channels = [channel for channel, _ in self.signals]
        self.padded_signals = np.zeros((len(self.signals), longest))
        for index, (_, values) in enumerate(self.signals):
            self.padded_signals[index, : values.size] = values

    def _signal_id(self, channel: int, values: np.ndarray) -> int:
        """Index of a stored signal on ``channel`` that ``values`` is a prefix of (or extends)."""
        for index, (stored_channel, stored) in enumerate(self.signals):
            if stored_channel != channel:
                continue
            shorter, longer = sorted((stored, values), key=len)
            if np.array_equal(longer[: shorter.size], shorter):
                self.signals[index] = (channel, longer)
                return index
        self.signals.append((channel, values))
        return len(self.signals) - 1

    def __call__(self, theta: np.ndarray) -> np.ndarray:
        """J of every row of θ (P, 4)."""
        return self.breakdown(theta).total

    def breakdown(self, theta: np.ndarray) -> Breakdown:
        """J, its parts and the metrics of PID candidates θ = [Kp, Ki, Kd, Tf] (P, 4)."""
        theta = np.atleast_2d(np.asarray(theta, dtype=float))
        if theta.shape[-1] != len(PARAMETER_NAMES):
            raise TuningError(
                f"expected candidates of {len(PARAMETER_NAMES)} parameters, got shape {theta.shape}"
            )
        return self.for_controllers(pid_batch(theta))

    def responses(self, controllers: Batch) -> tuple[dict[str, tuple[np.ndarray, np.ndarray]], np.ndarray]:
        """Per scenario (y, u) of shape (P, K_s) on its window, and the stability mask (P,)."""
        system, stable = closed_loop(self.plant, self.plant_discrete, controllers, self.dt, self.mode)
        signals = {}
        with np.errstate(over="ignore", invalid="ignore"):
            outputs = simulate_lifted(system, self.channels, self.padded_signals)  # (P, 2, E, K)
            if not stable.all():
                outputs[~stable] = 0.0  # unstable rows get J = unstable_cost; keep their metrics finite
            for name, uses in self.uses.items():
                parts = [outputs[:, :, index, : self.samples[name]] for _, index in uses]
                total = parts[0] if len(parts) == 1 else sum(parts[1:], parts[0])
                signals[name] = (total[:, 0], total[:, 1])
        return signals, stable

    def for_controllers(self, controllers: Batch) -> Breakdown:
        """J of any batch of continuous controller realisations (PID, MRC, …) on this plant."""
        if controllers.size > CHUNK:
            parts = [
                self._evaluate(Batch(*(getattr(controllers, k)[i : i + CHUNK] for k in "abcd")))
                for i in range(0, controllers.size, CHUNK)
            ]
            return Breakdown(
                total=np.concatenate([p.total for p in parts]),
                scenario_cost={
                    s: np.concatenate([p.scenario_cost[s] for p in parts]) for s in self.scenarios
                },
                metrics={
                    s: {k: np.concatenate([p.metrics[s][k] for p in parts]) for k in parts[0].metrics[s]}
                    for s in self.scenarios
                },
                stable=np.concatenate([p.stable for p in parts]),
            )
        return self._evaluate(controllers)

    def _evaluate(self, controllers: Batch) -> Breakdown:
        with _blas_threads().limit(limits=1, user_api="blas"):
            signals, stable = self.responses(controllers)
        metrics, parts = {}, {}
        total = np.zeros(controllers.size)
        for name, (y, u) in signals.items():
            scenario = self.scenarios[name]
            t = np.arange(self.samples[name]) * self.dt
            metrics[name] = compute_metrics(t, y, u, scenario.reference, scenario.window)
            parts[name] = np.where(stable, scenario_cost(metrics[name], self.settings), np.nan)
            total += np.where(stable, parts[name], 0.0)
        total = np.where(stable, total, self.settings.unstable_cost)
        return Breakdown(total=total, scenario_cost=parts, metrics=metrics, stable=stable)
