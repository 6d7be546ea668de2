"""Offline reference simulator (SPEC §6): modes ``continuous`` (the paper's lsim) and ``sampled`` (the graph).

Both reduce the unity-feedback loop with inputs w = [r, d, n] to one discrete LTI system
x_{k+1} = Φ x_k + Γ w_k, [y_k, u_k] = H x_k + J w_k, which is simulated in blocks ("lifted"):
all input contributions are matrix products and only one small recursion per block remains, so a
batch of Monte-Carlo runs costs little more than one. A plant with nonlinear or actuator options
is stepped sample by sample with the very objects the nodes use.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from threadpoolctl import ThreadpoolController

from surge_sil.core.config import ControllerSpec, PlantConfig, ScenarioConfig, SilConfig
from surge_sil.core.controllers import ContinuousController, DiscreteController, design, discretize
from surge_sil.core.errors import SimulationError, UnknownNameError
from surge_sil.core.lti import StateSpace, interconnect, sample_system
from surge_sil.core.metrics import compute_metrics
from surge_sil.core.plant import Plant, plant_state_space, sampled_plant
from surge_sil.core.scenarios import MAX_BATCH_SAMPLES, Exogenous, exogenous

MODES = ("continuous", "sampled")
#: Samples per block of the lifted simulation: large enough to amortise Python, small enough for the Toeplitz.
BLOCK = 32


@functools.cache
def _blas() -> ThreadpoolController:
    """Every BLAS in the process, scipy's own included (so import it first): limited to one thread per call.

    The loop's matrices are tiny: threaded BLAS only adds hand-offs (measured 2-10x slower on 2 cores).
    """
    import scipy.linalg  # noqa: F401  (loads scipy's bundled OpenBLAS so the controller sees it)

    return ThreadpoolController()


@dataclass(frozen=True)
class SimResult:
    """Signals of a batch of runs, each (runs, N), plus what produced them."""

    scenario: ScenarioConfig
    controller: str
    mode: str
    method: str
    dt: float
    seeds: tuple[int, ...]
    t: np.ndarray
    r: np.ndarray
    y: np.ndarray
    y_m: np.ndarray
    u: np.ndarray
    d: np.ndarray
    n: np.ndarray

    def metrics(self, window: float | None = None, *, error: str = "true") -> dict[str, np.ndarray]:
        """Batched SPEC §5 metrics over the scenario's window (or ``window``); arrays of shape (runs,)."""
        if error not in ("true", "measured"):
            raise SimulationError(f"error must be 'true' or 'measured', got '{error}'")
        speed = self.y if error == "true" else self.y_m
        window = self.scenario.window if window is None else window
        return compute_metrics(
            self.t, np.atleast_2d(speed), np.atleast_2d(self.u), self.scenario.reference, window
        )


def closed_loop(
    plant: PlantConfig, ctrl: ContinuousController, mode: str, method: str = "tustin"
) -> StateSpace:
    """The discrete closed loop on the plant's sample grid for ``mode``."""
    dt = plant.dt
    if mode == "sampled":
        sampled = sampled_plant(plant)
        return interconnect(sampled, discretize(ctrl, dt, method, plant=sampled).system)
    if mode == "continuous":
        return sample_system(interconnect(plant_state_space(plant), ctrl.realisation), dt)
    raise UnknownNameError("simulation mode", mode, MODES)


@functools.lru_cache(maxsize=256)
def cached_closed_loop(
    plant: PlantConfig, law: str, params: tuple[tuple[str, float], ...], name: str, mode: str, method: str
) -> StateSpace:
    """The designed, checked and discretised closed loop of one preset, kept for repeated runs.

    Designs are pure functions of (plant, law, parameters, mode, method), so Monte-Carlo loops and
    tuners re-simulating a preset skip the design and the matrix exponential.
    """
    ctrl = design(ControllerSpec(name=name, law=law, params=dict(params)), plant)
    return closed_loop(plant, ctrl, mode, method)


def sample_count(duration: float, dt: float, runs: int = 1) -> int:
    """N = round(T/dt) + 1 samples of a T s run; refuses T unless finite, > 0 and short enough for runs."""
    if not (math.isfinite(duration) and duration > 0):
        raise SimulationError(f"duration must be a finite number of seconds > 0, got {duration:g}")
    samples = round(duration / dt) + 1
    if runs * samples > MAX_BATCH_SAMPLES:
        longest = (MAX_BATCH_SAMPLES // runs - 1) * dt
        together = f" (runs × samples, {runs} runs together)" if runs > 1 else ""
        raise SimulationError(
            f"duration must be <= {longest:.10g} s, got {duration:g}: at most {MAX_BATCH_SAMPLES} samples "
            f"of {dt:g} s{together} are simulated at once"
        )
    return samples


def lifted_response(system: StateSpace, inputs: np.ndarray, block: int = BLOCK) -> np.ndarray:
    """Zero-state response of a discrete system to ``inputs`` (B, N, m) -> outputs (B, N, p)."""
    a, b, c, d = system.a, system.b, system.c, system.d
    batch, samples, m = inputs.shape
    p, n = c.shape
    block = max(1, min(block, samples))
    powers = np.empty((block + 1, n, n))
    powers[0] = np.eye(n)
    for i in range(block):
        np.matmul(a, powers[i], out=powers[i + 1])
    observability = (c @ powers[:block]).reshape(block * p, n)  # rows C A^i
    markov = np.concatenate([d[None], c @ powers[: block - 1] @ b])  # (L, p, m): D, CB, CAB, …
    lag = np.arange(block)[:, None] - np.arange(block)[None, :]
    toeplitz = np.where((lag >= 0)[:, :, None, None], markov[np.clip(lag, 0, None)], 0.0)  # (L, L, p, m)
    toeplitz = toeplitz.transpose(0, 2, 1, 3).reshape(block * p, block * m)
    reach = (powers[block - 1 :: -1] @ b).transpose(1, 0, 2).reshape(n, block * m)  # [A^{L-1}B … B]
    a_block = powers[block]
    blocks = -(-samples // block)
    padded = np.zeros((batch, blocks * block, m))
    padded[:, :samples] = inputs
    w = padded.reshape(batch * blocks, block * m)  # 2-D, contiguous operands: BLAS's fast path
    forced = w @ np.ascontiguousarray(toeplitz.T)  # (B·blocks, L p)
    pushed = (w @ np.ascontiguousarray(reach.T)).reshape(batch, blocks, n)
    forced += _block_states(a_block, pushed).reshape(batch * blocks, n) @ np.ascontiguousarray(
        observability.T
    )
    return forced.reshape(batch, blocks * block, p)[:, :samples]


def _block_states(a_block: np.ndarray, pushed: np.ndarray) -> np.ndarray:
    """States x_b at each block start, x_{b+1} = A^L x_b + pushed_b, from x_0 = 0: (B, blocks, n).

    Long sequences recurse: the block recursion is itself an LTI system, lifted the same way.
    """
    batch, blocks, n = pushed.shape
    if blocks > 4 * BLOCK:
        identity = np.eye(n)
        return lifted_response(
            StateSpace(a_block, identity, identity, np.zeros((n, n)), 1.0), pushed, BLOCK // 2
        )
    states = np.empty((blocks, batch, n))
    x = np.zeros((batch, n))
    a_block_t = np.ascontiguousarray(a_block.T)
    for index in range(blocks):
        states[index] = x
        x = x @ a_block_t + pushed[:, index]
    return states.transpose(1, 0, 2)


def stepwise_response(
    plant: Plant, law: DiscreteController, ex: Exogenous, run: int = 0
) -> tuple[np.ndarray, np.ndarray]:
    """Step the node objects one sample at a time, exactly as the lockstep graph does; returns (y, u)."""
    plant.reset()
    law.reset()
    samples = ex.t.size
    y = np.empty(samples)
    u = np.empty(samples)
    for k in range(samples):
        y[k] = plant.output()
        u[k] = law.step(ex.r[k] - (y[k] + ex.n[run, k]))
        if k + 1 < samples:
            plant.step(u[k], ex.d[run, k])
    return y, u


def simulate(
    config: SilConfig,
    scenario: str | ScenarioConfig,
    controller: str | ControllerSpec,
    *,
    mode: str = "sampled",
    seed: int = 0,
    runs: int = 1,
    method: str = "tustin",
    seeds: Sequence[int] | None = None,
    duration: float | None = None,
) -> SimResult:
    """Simulate a scenario with a preset for seeds ``seed … seed+runs−1`` (or explicit ``seeds``)."""
    with _blas().limit(limits=1, user_api="blas"):
        return _simulate(
            config,
            scenario,
            controller,
            mode=mode,
            seed=seed,
            runs=runs,
            method=method,
            seeds=seeds,
            duration=duration,
        )


def _simulate(
    config: SilConfig,
    scenario: str | ScenarioConfig,
    controller: str | ControllerSpec,
    *,
    mode: str,
    seed: int,
    runs: int,
    method: str,
    seeds: Sequence[int] | None,
    duration: float | None,
) -> SimResult:
    if mode not in MODES:
        raise UnknownNameError("simulation mode", mode, MODES)
    scen = config.scenario(scenario) if isinstance(scenario, str) else scenario
    spec = config.controller(controller) if isinstance(controller, str) else controller
    if runs < 1:
        raise SimulationError(f"runs must be >= 1, got {runs}")
    seed_list = tuple(int(s) for s in (seeds if seeds is not None else range(seed, seed + runs)))
    dt = config.plant.dt
    samples = sample_count(duration if duration is not None else scen.duration, dt, len(seed_list))
    ex = exogenous(scen, dt, seed_list, samples)
    if config.plant.is_linear:
        system = cached_closed_loop(
            config.plant, spec.law, tuple(sorted(spec.params.items())), spec.name, mode, method
        )
        w = np.stack([np.broadcast_to(ex.r, ex.d.shape), ex.d, ex.n], axis=-1)
        out = lifted_response(system, w)
        y, u = out[..., 0], out[..., 1]
    elif mode == "continuous":
        raise SimulationError(
            "continuous mode needs the linear plant; disable plant.nonlinear and plant.actuator"
        )
    else:
        plant = Plant(config.plant)
        law = discretize(design(spec, config.plant), dt, method, plant=sampled_plant(config.plant))
        pairs = [stepwise_response(plant, law, ex, i) for i in range(len(seed_list))]
        y = np.stack([p[0] for p in pairs])
        u = np.stack([p[1] for p in pairs])
    if not (np.all(np.isfinite(y)) and np.all(np.isfinite(u))):
        raise SimulationError(f"{spec.name}: the simulation diverged (non-finite signals)")
    return SimResult(
        scenario=scen,
        controller=spec.name,
        mode=mode,
        method=method,
        dt=dt,
        seeds=seed_list,
        t=ex.t,
        r=np.broadcast_to(ex.r, y.shape),
        y=y,
        y_m=y + ex.n,
        u=u,
        d=ex.d,
        n=ex.n,
    )
