"""CPU placement of a lockstep run: every node of the graph on one CPU of its own, claimed from t = 0.

A lockstep step is a chain of wake-ups (plant -> sensor -> controller -> plant, the recorder, wave and
reference beside it), one at a time: on one CPU each is a local context switch instead of a cross-CPU
interrupt. On the 2-core VM a graph on one CPU loops as fast as with its recorder, wave and reference on
the other CPU, on ~35 % less CPU, so two runs side by side each keep their whole speed. Runs on one
machine must not stack on the same CPU, so each run claims its CPU with an advisory lock (``flock``:
released by the kernel when the run's process ends, however it ends).
"""

from __future__ import annotations

import fcntl
import os
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO


def plan_placement(allowed: set[int], taken: set[int]) -> int | None:
    """The graph's CPU among ``allowed`` CPUs, given those ``taken`` by other runs' graphs.

    The highest-numbered free CPU (CPU 0 usually serves the most interrupts); None with fewer than two
    CPUs (the launcher and the system need one too) or none free.
    """
    free = allowed - taken
    if len(allowed) < 2 or not free:
        return None
    return max(free)


def lock_directory() -> Path:
    """Where this user's runs claim their CPUs (one lock file per CPU)."""
    return Path(tempfile.gettempdir()) / f"surge_sil-{os.getuid()}-cpus"


@dataclass
class LoopClaim:
    """A claimed placement: the graph's CPU, locked until ``release``."""

    loop: int
    lock: IO[bytes] = field(repr=False)

    def release(self) -> None:
        """Give the CPU back (also done by the kernel when this process ends)."""
        self.lock.close()


def claim_loop_cpu(allowed: set[int], directory: Path | None = None) -> LoopClaim | None:
    """Claim the CPU ``plan_placement`` chooses, seeing which CPUs other runs hold; None: no placement.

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
        if cpu != plan:
            lock.close()
    return None if plan is None else LoopClaim(plan, held[plan])
