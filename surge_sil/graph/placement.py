"""CPU placement of a lockstep run: the loop's nodes get one CPU of their own, the other nodes the rest.

A lockstep step is a chain of wake-ups (plant -> sensor -> controller -> plant), one at a time: on one
CPU each is a local context switch instead of a cross-CPU interrupt (on a 2-core VM the loop ran 1.2-1.7x
faster). Runs side by side on one machine must not stack their loops on the same CPU, so each run
claims its loop CPU with an advisory lock (``flock``: released by the kernel when the run's process
ends, however it ends) and the others' loop CPUs are left out of its placement.
"""

from __future__ import annotations

import fcntl
import os
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO


def plan_placement(allowed: set[int], taken: set[int]) -> tuple[int, set[int]] | None:
    """(loop CPU, CPUs of the other nodes) among ``allowed`` CPUs, given those ``taken`` by other runs' loops.

    The loop takes the highest-numbered free CPU (CPU 0 usually serves the most interrupts); the other
    nodes avoid every loop CPU unless nothing else is left. None with fewer than two CPUs or none free.
    """
    free = allowed - taken
    if len(allowed) < 2 or not free:
        return None
    loop = max(free)
    return loop, (allowed - taken - {loop}) or (allowed - {loop})


def lock_directory() -> Path:
    """Where this user's runs claim their loop CPUs (one lock file per CPU)."""
    return Path(tempfile.gettempdir()) / f"surge_sil-{os.getuid()}-cpus"


@dataclass
class LoopClaim:
    """A claimed placement: the loop's CPU (locked until ``release``) and the other nodes' CPUs."""

    loop: int
    others: set[int]
    lock: IO[bytes] = field(repr=False)

    def release(self) -> None:
        """Give the loop CPU back (also done by the kernel when this process ends)."""
        self.lock.close()


def claim_loop_cpu(allowed: set[int], directory: Path | None = None) -> LoopClaim | None:
    """Claim the loop CPU ``plan_placement`` chooses, seeing which CPUs other runs hold; None: no placement.

    Raises OSError when the lock directory cannot be used.
    """
    directory = directory or lock_directory()
    directory.mkdir(mode=0o700, exist_ok=True)
    held: dict[int, IO[bytes]] = {}
    taken: set[int] = set()
    for cpu in sorted(allowed):
        lock = (directory / f"cpu{cpu}.lock").open("ab")
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            taken.add(cpu)
            lock.close()
            continue
        held[cpu] = lock
    plan = plan_placement(allowed, taken)
    for cpu, lock in held.items():
        if plan is None or cpu != plan[0]:
            lock.close()
    if plan is None:
        return None
    loop, others = plan
    return LoopClaim(loop, others, held[loop])
