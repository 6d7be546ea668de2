"""Where a lockstep run puts its graph: the highest free CPU, claimed so runs side by side never share it."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from surge_sil.graph.placement import claim_loop_cpu, plan_placement


@pytest.mark.parametrize(
    ("allowed", "taken", "expected"),
    [
        ({0, 1}, set(), 1),
        ({2, 5, 7}, set(), 7),
        (set(range(16)), set(), 15),
        (set(range(8)), {7, 6}, 5),  # two runs already hold CPUs 7 and 6
        ({0, 1}, {1}, 0),
        ({0, 1, 2}, {9}, 2),  # a CPU this run may not use does not matter
    ],
)
def test_the_graph_gets_the_highest_free_cpu(allowed: set[int], taken: set[int], expected: int) -> None:
    assert plan_placement(allowed, taken) == expected


@pytest.mark.parametrize(("allowed", "taken"), [({3}, set()), ({0, 1}, {0, 1})])
def test_one_cpu_or_none_free_means_no_placement(allowed: set[int], taken: set[int]) -> None:
    assert plan_placement(allowed, taken) is None


def test_claims_of_runs_side_by_side_never_share_a_loop_cpu(tmp_path: Path) -> None:
    first = claim_loop_cpu({0, 1, 2, 3}, tmp_path)
    second = claim_loop_cpu({0, 1, 2, 3}, tmp_path)
    assert first is not None and second is not None
    assert (first.loop, second.loop) == (3, 2)
    second.release()
    third = claim_loop_cpu({0, 1, 2, 3}, tmp_path)
    assert third is not None and third.loop == 2  # released: free again
    third.release()
    first.release()


def test_a_claim_held_by_another_process_counts_and_ends_with_that_process(tmp_path: Path) -> None:
    holder = subprocess.Popen(
        [
            sys.executable,
            "-c",
            "import sys; from pathlib import Path; from surge_sil.graph.placement import claim_loop_cpu; "
            f"claim = claim_loop_cpu({{0, 1}}, Path({str(tmp_path)!r})); print(claim.loop, flush=True); "
            "sys.stdin.read()",
        ],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert holder.stdout is not None and holder.stdout.readline().strip() == "1"
        claim = claim_loop_cpu({0, 1}, tmp_path)
        assert claim is not None and claim.loop == 0
        claim.release()
    finally:
        holder.kill()  # no release: the kernel drops the lock with the process
        holder.wait()
    after = claim_loop_cpu({0, 1}, tmp_path)
    assert after is not None and after.loop == 1
    after.release()
