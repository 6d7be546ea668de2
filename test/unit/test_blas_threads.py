"""Our processes load OpenBLAS with one thread: its idle workers spun ~0.3 s of CPU per graph run."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from surge_sil._blas import BLAS_THREADS_VARIABLE

#: Every variable OpenBLAS takes its thread count from (a Dask nanny in this process may have set some).
OPENBLAS_READS = (BLAS_THREADS_VARIABLE, "GOTO_NUM_THREADS", "OMP_NUM_THREADS")

pytestmark = pytest.mark.skipif(len(os.sched_getaffinity(0)) < 2, reason="workers only with 2+ CPUs")


def _threads_after(first_import: str, env_value: str | None = None) -> tuple[int, str]:
    """Threads of a fresh interpreter after ``first_import`` then numpy and scipy.linalg; its variable."""
    env = {k: v for k, v in os.environ.items() if k not in OPENBLAS_READS}
    if env_value is not None:
        env[BLAS_THREADS_VARIABLE] = env_value
    code = (
        f"{first_import}; import os, numpy, scipy.linalg; "
        f"print(len(os.listdir('/proc/self/task')), os.environ.get({BLAS_THREADS_VARIABLE!r}))"
    )
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    count, value = out.stdout.split()
    return int(count), value


def test_without_us_openblas_starts_worker_threads() -> None:
    assert _threads_after("pass")[0] > 1  # what the two imports below prevent


@pytest.mark.parametrize("first_import", ["import surge_sil.nodes", "import surge_sil.cli"])
def test_the_node_and_cli_packages_keep_blas_to_one_thread(first_import: str) -> None:
    assert _threads_after(first_import) == (1, "1")


def test_a_users_own_setting_is_kept() -> None:
    assert _threads_after("import surge_sil.nodes", env_value="2")[1] == "2"
