"""Linear time-invariant systems as values, in the spirit of python-control.

A state-space realisation, its construction from a transfer function, the unity-feedback loop and its
exact sampling. Only numpy and ``scipy.linalg`` (matrix exponential, linear solves): scipy.signal costs
~0.6 s of CPU to import, and the plant and controller nodes sample a system at their start (served from
``core.sampled_cache`` when it holds the result). The results are those of ``scipy.signal.tf2ss`` and
``cont2discrete`` bit for bit (the same operations; checked by a unit test).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np

__all__ = [
    "SAMPLING_METHODS",
    "SampledStore",
    "Sampler",
    "StateSpace",
    "interconnect",
    "prepare_sampling",
    "sample_system",
    "sampled_store",
    "tf2ss",
    "use_sampled_cache",
]

#: Sampling methods of ``sample_system``: exact zero-order hold, or Tustin (the bilinear transform).
SAMPLING_METHODS = ("zoh", "tustin")
#: Leading numerator coefficients at most this large are dropped (scipy.signal.normalize's rule).
_NEGLIGIBLE = 1e-14


@dataclass(frozen=True)
class StateSpace:
    """A state-space realisation (A, B, C, D); ``dt`` is None for continuous time."""

    a: np.ndarray
    b: np.ndarray
    c: np.ndarray
    d: np.ndarray
    dt: float | None = None

    @property
    def order(self) -> int:
        """Number of states."""
        return self.a.shape[0]


def tf2ss(num: np.ndarray, den: np.ndarray) -> StateSpace:
    """Continuous realisation of num/den (polynomials highest power first) in controllable canonical form.

    Both polynomials are scaled to a monic denominator first; the numerator's negligible leading
    coefficients are dropped; an improper num/den is refused with ValueError.
    """
    num = np.atleast_1d(np.asarray(num))
    den = np.trim_zeros(np.atleast_1d(np.asarray(den)), "f")
    if den.size == 0:
        raise ValueError("tf2ss: the denominator is zero")
    num, den = num / den[0], den / den[0]
    leading = 0
    while leading < num.size - 1 and abs(num[leading]) <= _NEGLIGIBLE:
        leading += 1
    num = num[leading:]
    if num.size > den.size:
        raise ValueError("tf2ss: improper transfer function (numerator of higher degree than denominator)")
    num = np.concatenate([np.zeros(den.size - num.size, dtype=num.dtype), num])
    order = den.size - 1
    d = np.array([[num[0]]])
    if order == 0:
        return StateSpace(np.zeros((1, 1)), np.zeros((1, 1)), np.zeros((1, 1)), d)
    a = np.vstack([-den[np.newaxis, 1:], np.eye(order - 1, order)])
    c = (num[1:] - num[0] * den[1:])[np.newaxis, :]
    return StateSpace(a, np.eye(order, 1), c, d)


def interconnect(plant: StateSpace, ctrl: StateSpace) -> StateSpace:
    """Unity-feedback loop e = r − (y + n), u = C e, plant input u + d: inputs [r, d, n], outputs [y, u].

    The algebra is the same in continuous and discrete time (zero computational delay).
    """
    ap, bp, cp = plant.a, plant.b, plant.c
    ac, bc, cc, dc = ctrl.a, ctrl.b, ctrl.c, ctrl.d
    npl, nc = ap.shape[0], ac.shape[0]
    a = np.zeros((npl + nc, npl + nc))
    a[:npl, :npl] = ap - bp @ dc @ cp
    a[:npl, npl:] = bp @ cc
    a[npl:, :npl] = -bc @ cp
    a[npl:, npl:] = ac
    b = np.zeros((npl + nc, 3))
    b[:npl, 0:1] = bp @ dc
    b[:npl, 1:2] = bp
    b[:npl, 2:3] = -bp @ dc
    b[npl:, 0:1] = bc
    b[npl:, 2:3] = -bc
    c = np.zeros((2, npl + nc))
    c[0, :npl] = cp[0]
    c[1, :npl] = -(dc @ cp)[0]
    c[1, npl:] = cc[0]
    d = np.array([[0.0, 0.0, 0.0], [dc[0, 0], 0.0, -dc[0, 0]]])
    return StateSpace(a, b, c, d, plant.dt)


#: What computes a sampled system: ``(system, dt, method) -> sampled``.
Sampler = Callable[["StateSpace", float, str], "StateSpace"]


class SampledStore(Protocol):
    """Where ``sample_system`` may look first (``core.sampled_cache.SampledCache`` is one)."""

    def sampled(self, system: StateSpace, dt: float, method: str, sample: Sampler) -> StateSpace:
        """``sample(system, dt, method)``, or a result stored bit for bit from an earlier call of it."""
        ...


#: The store ``sample_system`` looks in first (``use_sampled_cache``); None: it always computes.
_cache: SampledStore | None = None


def use_sampled_cache(cache: SampledStore | None) -> None:
    """From now on serve ``sample_system`` in this process from ``cache`` (None: compute every time).

    The node processes do (``nodes.base.run_node``): a hit needs no scipy import at a node's start.
    """
    global _cache
    _cache = cache


def sampled_store() -> SampledStore | None:
    """The store ``use_sampled_cache`` set in this process (None: none)."""
    return _cache


def prepare_sampling() -> None:
    """Import what computing a sampling needs now, so that no later ``sample_system`` waits for it.

    A cache hit needs no scipy; a miss imports ``scipy.linalg`` (~0.25 s of CPU) where it happens.
    """
    import scipy.linalg  # noqa: F401


def sample_system(system: StateSpace, dt: float, method: str = "zoh") -> StateSpace:
    """``system`` sampled at period ``dt``: exact ZOH (exponential of the augmented matrix) or Tustin."""
    if method not in SAMPLING_METHODS:
        raise ValueError(f"unknown sampling method '{method}'; valid: {', '.join(SAMPLING_METHODS)}")
    if _cache is not None:
        return _cache.sampled(system, dt, method, _sample)
    return _sample(system, dt, method)


def _sample(system: StateSpace, dt: float, method: str) -> StateSpace:
    from scipy import linalg  # lazy: only what samples a system pays for it, and not on a cache hit

    a, b, c, d = system.a, system.b, system.c, system.d
    n, inputs = a.shape[0], b.shape[1]
    if method == "zoh":
        augmented = np.vstack([np.hstack([a, b]), np.zeros((inputs, n + inputs))])
        exponential = linalg.expm(dt * augmented)[:n, :]
        return StateSpace(exponential[:, :n], exponential[:, n:], c, d, dt)
    left = np.eye(n) - 0.5 * dt * a
    ad = linalg.solve(left, np.eye(n) + (1.0 - 0.5) * dt * a)
    bd = linalg.solve(left, dt * b)
    cd = linalg.solve(left.transpose(), c.transpose()).transpose()
    return StateSpace(ad, bd, cd, d + 0.5 * np.dot(c, bd), dt)
