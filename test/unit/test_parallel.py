"""parallel_map and the population cost give identical, ordered results on 1 or 2 workers and on Dask."""

from __future__ import annotations

import math
import os
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from surge_sil.core.config import load_config
from surge_sil.parallel import ParallelError, ParallelMap, chunked, forked_map, parallel_map
from surge_sil.tuning.cost import Cost
from surge_sil.tuning.run import PopulationCost, tune
from surge_sil.tuning.settings import load_settings


@pytest.fixture(scope="module")
def config():
    return load_config()


@pytest.fixture(scope="module")
def settings():
    return load_settings().with_overrides(budget=40, population=10)


@pytest.fixture(scope="module")
def population():
    return np.random.default_rng(5).uniform([0, 0, 0, 0.005], [300, 100, 5, 10], size=(30, 4))


@pytest.fixture(scope="module")
def serial(config, settings, population):
    cost = Cost(config, settings)
    return cost, cost(population), tune(config, settings, "pso")


def test_chunked_is_contiguous_ordered_and_balanced():
    pieces = chunked(list(range(10)), 3)
    assert pieces == [[0, 1, 2, 3], [4, 5, 6], [7, 8, 9]]
    assert chunked([1, 2], 5) == [[1], [2]]
    assert chunked([], 3) == []
    with pytest.raises(ParallelError):
        chunked([1], 0)


def test_serial_map_keeps_order():
    assert parallel_map(math.factorial, range(8)) == [math.factorial(i) for i in range(8)]


@pytest.mark.timeout(120)
def test_two_local_processes_match_one(config, settings, population, serial):
    cost, expected, tuned = serial
    with ParallelMap(workers=2) as mapper:
        assert mapper.parallelism == 2
        assert mapper.map(math.factorial, range(12)) == [math.factorial(i) for i in range(12)]
        assert np.array_equal(PopulationCost(cost, mapper)(population), expected)
        again = tune(config, settings, "pso", mapper=mapper)
    assert again.gains == tuned.gains and again.cost == tuned.cost


@pytest.mark.timeout(120)
def test_dask_local_cluster_matches_serial(config, settings, population, serial):
    distributed = pytest.importorskip("distributed")
    cost, expected, tuned = serial
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=False, dashboard_address=None
    ) as cluster:
        address = cluster.scheduler_address
        assert parallel_map(math.factorial, range(6), scheduler=address) == [
            math.factorial(i) for i in range(6)
        ]
        with ParallelMap(scheduler=address) as mapper:
            assert mapper.parallelism == 2
            assert np.array_equal(PopulationCost(cost, mapper)(population), expected)
            again = tune(config, settings, "pso", mapper=mapper)
    assert again.gains == tuned.gains and again.cost == tuned.cost


def test_refusals():
    with pytest.raises(ParallelError, match="workers must be a whole number >= 1"):
        ParallelMap(workers=0)
    with pytest.raises(ParallelError, match="cannot reach the Dask scheduler"):
        with ParallelMap(scheduler="tcp://127.0.0.1:9", timeout=1.0):
            pass


@pytest.mark.parametrize(
    ("address", "reason"),
    [("foo", "missing port number in address 'foo'"), ("localhost:99999", "port 99999 is out of 1-65535")],
)
def test_an_address_dask_cannot_parse_is_refused_at_once_in_one_line(address: str, reason: str) -> None:
    """A Client built on it failed, then its clean-up hung 20 s and printed a traceback (exit 2 all along)."""
    started = time.monotonic()
    result = subprocess.run(
        [sys.executable, "-m", "surge_sil.cli", "simulate", "--scenario", "nominal", "--scheduler", address],
        capture_output=True, text=True, timeout=60, check=False,
    )  # fmt: skip
    assert time.monotonic() - started < 10.0
    assert result.returncode == 2, result.stderr
    assert result.stderr.splitlines() == [
        f"surge-sil simulate: error: --scheduler {address!r} is not a Dask scheduler address ({reason}); "
        "e.g. tcp://host:8786"
    ]


def _pid_and_square(value: int) -> tuple[int, int]:
    return os.getpid(), value * value


#: A fresh interpreter: this one may run other threads (Dask keeps its IO loop), and then nothing forks.
FORKED_PROBE = """
import os
from surge_sil.parallel import forked_map
def pid_and_square(value):
    return os.getpid(), value * value
found = forked_map(pid_and_square, range(8), workers=2)
pids = {pid for pid, _ in found}
print(*[square for _, square in found], os.getpid() in pids, len(pids))
"""


def test_forked_map_is_ordered_and_runs_on_forks_of_this_process():
    done = subprocess.run([sys.executable, "-c", FORKED_PROBE], capture_output=True, text=True, check=True)
    *squares, here, forks = done.stdout.split()
    assert squares == [str(value * value) for value in range(8)]
    assert here == "False" and forks in ("1", "2")


def test_forked_map_stays_in_this_process_while_another_thread_runs():
    """A fork copies only the calling thread (and any lock another held): then no fork at all."""
    release = threading.Event()
    other = threading.Thread(target=release.wait)
    other.start()
    try:
        found = forked_map(_pid_and_square, range(4), workers=2)
    finally:
        release.set()
        other.join()
    assert {pid for pid, _ in found} == {os.getpid()}
    assert {pid for pid, _ in forked_map(_pid_and_square, range(4), workers=1)} == {os.getpid()}


def _fails(value: int) -> int:
    raise ValueError(f"item {value}")


def test_forked_map_raises_what_a_fork_raised():
    with pytest.raises(ValueError, match="item"):
        forked_map(_fails, range(3), workers=2)
