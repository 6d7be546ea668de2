"""Linear time-invariant systems as values, in the spirit of python-control.

A state-space realisation, its construction from a transfer function and its exact sampling.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["SAMPLING_METHODS", "StateSpace", "sample_system", "tf2ss"]

#: Sampling methods of ``sample_system`` -> scipy.signal.cont2discrete's name for them.
SAMPLING_METHODS = {"zoh": "zoh", "tustin": "bilinear"}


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
    """Continuous realisation of num/den (polynomials highest power first) in controllable canonical form."""
    from scipy import signal  # lazy: node start-up time matters (see nodes that never step the plant)

    return StateSpace(*signal.tf2ss(num, den))


def sample_system(system: StateSpace, dt: float, method: str = "zoh") -> StateSpace:
    """``system`` sampled at period ``dt``: exact ZOH (exponential of the augmented matrix) or Tustin."""
    from scipy import signal

    a, b, c, d, _ = signal.cont2discrete(
        (system.a, system.b, system.c, system.d), dt, method=SAMPLING_METHODS[method]
    )
    return StateSpace(a, b, c, d, dt)
