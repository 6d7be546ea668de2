"""One BLAS thread for our processes: the bench's matrices are 2x2, so BLAS worker threads only cost CPU.

numpy's and scipy's OpenBLAS each start a worker thread per extra CPU when imported (and again in every
fork), and each spins for a while before it sleeps: ~0.3 s of CPU per graph run on two cores, for no
work. ``single_threaded_blas`` sets the variable OpenBLAS reads once, at load; it has no effect when
numpy is already imported (a user's own process), and never overrides a value the user has set.
"""

from __future__ import annotations

import os
from collections.abc import MutableMapping

__all__ = ["BLAS_THREADS_VARIABLE", "single_threaded_blas"]

BLAS_THREADS_VARIABLE = "OPENBLAS_NUM_THREADS"


def single_threaded_blas(env: MutableMapping[str, str] = os.environ) -> None:
    """Ask OpenBLAS for one thread in ``env`` (this process's environment by default), unless set."""
    env.setdefault(BLAS_THREADS_VARIABLE, "1")
