"""Many controllers on one LTI plant at once: stacked closed-loop matrices and a lifted simulation.

The tuners evaluate whole populations, so every array here carries a leading candidate axis P.
A closed loop (plant + controller, exogenous inputs r, d, n held on the sample grid) is a discrete
LTI system x_{k+1} = A x_k + B w_k, [y_k, u_k] = C x_k + D w_k with w = [r, d, n]; ``simulate_lifted``
steps it in blocks of L samples (block-Toeplitz "lifting"), so Python loops over N/L blocks instead
of N samples while every candidate's arithmetic stays independent of the others in the batch.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm

from surge_sil.core.lti import StateSpace
from surge_sil.core.simulate import MODES

#: Lifting block length: the Toeplitz cost grows with L, the sequential loop with N/L; 32 balances them.
BLOCK = 32


@dataclass(frozen=True)
class Batch:
    """Stacked state-space matrices: a (P, n, n), b (P, n, m), c (P, p, n), d (P, p, m)."""

    a: np.ndarray
    b: np.ndarray
    c: np.ndarray
    d: np.ndarray

    @property
    def size(self) -> int:
        """Number of candidates P."""
        return self.a.shape[0]


def pid_batch(theta: np.ndarray) -> Batch:
    """Continuous parallel PID Kp + Ki/s + Kd s/(1 + Tf s) for rows θ = [Kp, Ki, Kd, Tf], two states each.

    Same realisation as ``surge_sil.core.controllers.pid`` (integrator x0' = Ki e, u += x0; filter
    x1' = -x1/Tf + e, u += -Kd/Tf² x1). When Ki = 0 the integrator is never excited (B row 0, zero
    start), so its pole is moved from 0 to -1: identical trajectories, and a plain eigenvalue test.
    """
    theta = np.atleast_2d(np.asarray(theta, dtype=float))
    kp, ki, kd, tf = theta.T
    count = theta.shape[0]
    a = np.zeros((count, 2, 2))
    a[:, 0, 0] = np.where(ki == 0.0, -1.0, 0.0)
    a[:, 1, 1] = -1.0 / tf
    b = np.stack([ki, np.ones(count)], axis=1)[:, :, None]
    c = np.stack([np.ones(count), -kd / tf**2], axis=1)[:, None, :]
    d = (kp + kd / tf)[:, None, None]
    return Batch(a, b, c, d)


def stack(systems: list[StateSpace]) -> Batch:
    """Stack single-input single-output realisations of equal order into one batch."""
    orders = {system.order for system in systems}
    if len(orders) != 1:
        raise ValueError(f"cannot stack realisations of different orders {sorted(orders)}")
    return Batch(*(np.stack([np.asarray(getattr(s, key), dtype=float) for s in systems]) for key in "abcd"))


def tustin(system: Batch, dt: float) -> Batch:
    """Bilinear (Tustin) discretisation of every candidate, as scipy's ``cont2discrete(..., 'bilinear')``."""
    eye = np.eye(system.a.shape[-1])
    ima = eye - 0.5 * dt * system.a
    ad = np.linalg.solve(ima, eye + 0.5 * dt * system.a)
    bd = np.linalg.solve(ima, dt * system.b)
    cd = np.swapaxes(np.linalg.solve(np.swapaxes(ima, -1, -2), np.swapaxes(system.c, -1, -2)), -1, -2)
    dd = system.d + 0.5 * (system.c @ bd)
    return Batch(ad, bd, cd, dd)


def _interconnect(plant_a: np.ndarray, plant_b: np.ndarray, plant_c: np.ndarray, ctrl: Batch) -> Batch:
    """Unity feedback e = r − y − n, u = C_c x_c + D_c e, plant input u + d; inputs [r, d, n], outputs [y, u].

    Works for continuous (A as derivative) and discrete (A as one-step map) matrices alike.
    """
    count, nc = ctrl.size, ctrl.a.shape[-1]
    n_plant = plant_a.shape[0]
    bp, cp = plant_b[:, 0], plant_c[0]
    dc = ctrl.d[:, 0, 0]
    bc, cc = ctrl.b[:, :, 0], ctrl.c[:, 0, :]
    n = n_plant + nc
    a = np.zeros((count, n, n))
    a[:, :n_plant, :n_plant] = plant_a - dc[:, None, None] * np.outer(bp, cp)
    a[:, :n_plant, n_plant:] = bp[None, :, None] * cc[:, None, :]
    a[:, n_plant:, :n_plant] = -bc[:, :, None] * cp[None, None, :]
    a[:, n_plant:, n_plant:] = ctrl.a
    b = np.zeros((count, n, 3))
    b[:, :n_plant, 0] = dc[:, None] * bp
    b[:, :n_plant, 1] = bp
    b[:, :n_plant, 2] = -dc[:, None] * bp
    b[:, n_plant:, 0] = bc
    b[:, n_plant:, 2] = -bc
    c = np.zeros((count, 2, n))
    c[:, 0, :n_plant] = cp
    c[:, 1, :n_plant] = -dc[:, None] * cp
    c[:, 1, n_plant:] = cc
    d = np.zeros((count, 2, 3))
    d[:, 1, 0] = dc
    d[:, 1, 2] = -dc
    return Batch(a, b, c, d)


def closed_loop(
    plant: StateSpace, plant_discrete: StateSpace, controller: Batch, dt: float, mode: str
) -> tuple[Batch, np.ndarray]:
    """Discrete closed loops on the sample grid and a mask of the stable ones.

    ``continuous``: continuous plant and controller, exogenous inputs zero-order held (exact ZOH of
    the continuous closed loop, what MATLAB ``lsim`` does). ``sampled``: Tustin controller on the
    exact-ZOH plant (what the ROS graph computes). A candidate is stable when its continuous closed
    loop is (the core's design check) and, in ``sampled`` mode, its discrete loop too.
    """
    if mode not in MODES:
        raise ValueError(f"unknown mode {mode!r}")
    continuous = _interconnect(plant.a, plant.b, plant.c, controller)
    stable = np.max(np.linalg.eigvals(continuous.a).real, axis=-1) < 0.0
    if mode == "continuous":
        n, m = continuous.b.shape[1:]
        augmented = np.zeros((controller.size, n + m, n + m))
        augmented[:, :n, :n] = continuous.a * dt
        augmented[:, :n, n:] = continuous.b * dt
        exponential = expm(augmented)
        discrete = Batch(exponential[:, :n, :n], exponential[:, :n, n:], continuous.c, continuous.d)
    else:
        discrete = _interconnect(plant_discrete.a, plant_discrete.b, plant_discrete.c, tustin(controller, dt))
        stable &= np.max(np.abs(np.linalg.eigvals(discrete.a)), axis=-1) < 1.0
    return discrete, stable


def simulate_lifted(
    system: Batch, channels: Sequence[int], signals: np.ndarray, block: int = BLOCK
) -> np.ndarray:
    """Outputs (P, p, E, K) of every candidate driven from rest, one experiment e per input signal.

    Experiment e drives input ``channels[e]`` alone with ``signals[e]`` (E, K), shared by all candidates;
    a scenario's response is the sum of its experiments (the loop is linear). In blocks of L samples:
    x_{(j+1)L} = A^L x_{jL} + Γ w_j and y_j = O x_{jL} + T w_j, with Γ the reachability, O the
    observability and T the lower-triangular Toeplitz matrix of Markov parameters of length L.
    """
    signals = np.atleast_2d(np.asarray(signals, dtype=float))
    experiments, samples = signals.shape
    columns = list(channels)
    a, b, c, d = (
        system.a,
        system.b[:, :, columns],
        system.c,
        system.d[:, :, columns],
    )  # b (P, n, E), d (P, p, E)
    count, n = a.shape[:2]
    p = c.shape[1]
    blocks = -(-samples // block)
    padded = np.zeros((experiments, blocks * block))
    padded[:, :samples] = signals
    w_blocks = padded.reshape(experiments, blocks, block)  # (E, J, L): row j = block j

    power = np.broadcast_to(np.eye(n), (count, n, n)).copy()
    observability = np.empty((count, block, p, n))
    markov = np.empty((count, block, p, experiments))
    reach = np.empty((count, experiments, n, block))
    markov[:, 0] = d
    for i in range(block):
        observability[:, i] = c @ power
        reach[:, :, :, block - 1 - i] = np.swapaxes(power @ b, 1, 2)
        if i + 1 < block:
            markov[:, i + 1] = observability[:, i] @ b
            power = a @ power
    power_block = a @ power  # A^L

    # One product per block gives every output: [w_block, x_start] @ [T; O], with T the lower-triangular
    # Toeplitz matrix of Markov parameters (input j -> output i) and O the observability rows.
    lag = np.arange(block)[:, None] - np.arange(block)[None, :]  # lag[i, j] = i − j
    toeplitz = np.where(
        (lag >= 0)[None, :, :, None, None], markov[:, np.clip(lag, 0, None)], 0.0
    )  # (P, L, L, p, E)
    lifted = np.empty((count, p, experiments, block + n, block))
    lifted[..., :block, :] = toeplitz.transpose(0, 3, 4, 2, 1)
    lifted[..., block:, :] = observability.transpose(0, 2, 3, 1)[:, :, None]

    stacked = np.empty((count, experiments, blocks, block + n))  # per block: its inputs, then its start state
    stacked[..., :block] = w_blocks
    stacked[:, :, 0, block:] = 0.0
    drive = w_blocks @ np.ascontiguousarray(reach.swapaxes(-1, -2))  # (P, E, J, n)
    power_block_t = np.ascontiguousarray(power_block.swapaxes(-1, -2))
    for j in range(1, blocks):
        stacked[:, :, j, block:] = stacked[:, :, j - 1, block:] @ power_block_t + drive[:, :, j - 1]
    outputs = stacked[:, None] @ lifted  # (P, p, E, J, L)
    return outputs.reshape(count, p, experiments, blocks * block)[..., :samples]
