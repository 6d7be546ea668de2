"""Where a lockstep run puts its loop: the highest free CPU, claimed so runs side by side never share it."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from surge_sil.graph.placement import claim_loop_cpu, held_cpus, plan_placement, side_cpus


@pytest.mark.parametrize(
    ("allowed", "taken", "expected"),
    [
        ({0, 1}, set(), (1, {0})),
        ({2, 5, 7}, set(), (7, {2, 5})),
        (set(range(16)), set(), (15, set(range(15)))),
        (set(range(8)), {7, 6}, (5, {0, 1, 2, 3, 4})),  # two runs already loop on CPUs 7 and 6
        ({0, 1}, {1}, (0, {0})),  # no CPU free of a loop is left: the other nodes share the run's own
        ({0, 1, 2}, {9}, (2, {0, 1})),  # a CPU this run may not use does not matter
    ],
)
def test_the_loop_gets_the_highest_free_cpu_and_the_other_nodes_every_cpu_no_run_holds(
    allowed: set[int], taken: set[int], expected: tuple[int, set[int]]
) -> None:
    assert plan_placement(allowed, taken) == expected


@pytest.mark.parametrize(("allowed", "taken"), [({3}, set()), ({0, 1}, {0, 1})])
def test_one_cpu_or_none_free_means_no_placement(allowed: set[int], taken: set[int]) -> None:
    assert plan_placement(allowed, taken) is None


def test_claims_of_runs_side_by_side_never_share_a_loop_cpu(tmp_path: Path) -> None:
    first = claim_loop_cpu({0, 1, 2, 3}, tmp_path)
    second = claim_loop_cpu({0, 1, 2, 3}, tmp_path)
    assert first is not None and second is not None
    assert (first.loop, first.side) == (3, {0, 1, 2})
    assert (second.loop, second.side) == (2, {0, 1})
    second.release()
    third = claim_loop_cpu({0, 1, 2, 3}, tmp_path)
    assert third is not None and third.loop == 2  # released: free again
    third.release()
    first.release()


def _claim_in_another_process(allowed: set[int], directory: Path) -> tuple[subprocess.Popen[str], int]:
    """A process that claims a loop CPU among ``allowed`` and holds it until killed; it and its CPU."""
    code = (
        "import sys; from pathlib import Path; from surge_sil.graph.placement import claim_loop_cpu; "
        f"claim = claim_loop_cpu({allowed!r}, Path({str(directory)!r})); print(claim.loop, flush=True); "
        "sys.stdin.read()"
    )
    holder = subprocess.Popen(
        [sys.executable, "-c", code], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True
    )
    assert holder.stdout is not None
    return holder, int(holder.stdout.readline())


def test_a_claim_held_by_another_process_counts_and_ends_with_that_process(tmp_path: Path) -> None:
    holder, loop = _claim_in_another_process({0, 1}, tmp_path)
    try:
        assert loop == 1
        claim = claim_loop_cpu({0, 1}, tmp_path)
        assert claim is not None and (claim.loop, claim.side) == (0, {0})  # CPU 1 holds the other loop
        claim.release()
    finally:
        holder.kill()  # no release: the kernel drops the lock with the process
        holder.wait()
    after = claim_loop_cpu({0, 1}, tmp_path)
    assert after is not None and after.loop == 1
    after.release()


@pytest.mark.parametrize(
    ("held", "expected"),
    [(set(), {0, 2}), ({0}, {2}), ({0, 2}, {1}), ({1}, {0, 2})],  # the run's own loop is on CPU 1
)
def test_the_other_nodes_follow_the_cpus_other_runs_hold(held: set[int], expected: set[int]) -> None:
    assert side_cpus({0, 1, 2}, held | {1}, 1) == expected


def test_held_cpus_sees_every_claim_without_taking_a_lock(tmp_path: Path) -> None:
    assert held_cpus({0, 1, 2}, tmp_path) == set()  # no lock files yet
    holder, loop = _claim_in_another_process({0, 1, 2}, tmp_path)
    try:
        assert loop == 2
        mine = claim_loop_cpu({0, 1, 2}, tmp_path)
        assert mine is not None and mine.loop == 1
        for _ in range(3):  # looking again and again never takes the lock from a claim being made
            assert held_cpus({0, 1, 2}, tmp_path) == {1, 2}
        third = claim_loop_cpu({0, 1, 2}, tmp_path)
        assert third is not None and third.loop == 0
        assert held_cpus({0, 1, 2}, tmp_path) == {0, 1, 2}
        third.release()
        mine.release()
    finally:
        holder.kill()
        holder.wait()
    assert held_cpus({0, 1, 2}, tmp_path) == set()
