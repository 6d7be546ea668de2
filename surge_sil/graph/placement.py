"""CPU placement of a lockstep run: the loop on one CPU of its own, the other nodes where no run is.

A lockstep step is a chain of wake-ups (plant -> sensor -> controller -> plant), one at a time: on one
CPU each is a local context switch instead of a cross-CPU interrupt. Runs side by side on one machine
must not stack their loops on the same CPU, so each run claims its loop CPU with an advisory lock
(``flock``: released by the kernel when the run's process ends, however it ends). A run's other nodes
(recorder, wave, reference) go to CPUs no run holds, and onto the run's own CPU when none is left, also
when another run claims their CPU later: on a 2-core VM two graphs that put their other nodes on each
other's loop CPU ran at 1.13x the throughput of one, two graphs on one CPU each at 1.76x, while one
graph alone loops ~10 % faster with its other nodes on the second CPU.
"""

from __future__ import annotations

import fcntl
import os
import tempfile
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO

__all__ = ["LoopClaim", "claim_loop_cpu", "held_cpus", "lock_directory", "plan_placement", "side_cpus"]

#: Where the kernel lists every file lock held on the machine (who holds what, readable without locking).
PROC_LOCKS = Path("/proc/locks")


def side_cpus(allowed: set[int], held: set[int], loop: int) -> set[int]:
    """CPUs of the other nodes of the run whose loop is on ``loop``: those no run holds, else ``loop``."""
    return (allowed - held - {loop}) or {loop}


def plan_placement(allowed: set[int], taken: set[int]) -> tuple[int, set[int]] | None:
    """(loop CPU, CPUs of the other nodes) among ``allowed`` CPUs, given those ``taken`` by other runs' loops.

    The loop takes the highest-numbered free CPU (CPU 0 usually serves the most interrupts). None with
    fewer than two CPUs or none free.
    """
    free = allowed - taken
    if len(allowed) < 2 or not free:
        return None
    loop = max(free)
    return loop, side_cpus(allowed, taken, loop)


def lock_directory() -> Path:
    """Where this user's runs claim their loop CPUs (one lock file per CPU)."""
    return Path(tempfile.gettempdir()) / f"surge_sil-{os.getuid()}-cpus"


@dataclass
class LoopClaim:
    """A claimed placement: the loop's CPU (locked until ``release``) and the other nodes' CPUs now."""

    loop: int
    side: set[int]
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
    loop, side = plan
    return LoopClaim(loop, side, held[loop])


def held_cpus(cpus: Iterable[int], directory: Path | None = None) -> set[int]:
    """Those of ``cpus`` whose loop lock some run (this one included) holds now, read from /proc/locks.

    Looking takes no lock, so it can never make another run's claim fail; empty where /proc/locks is
    not readable.
    """
    directory = directory or lock_directory()
    files: dict[tuple[int, int, int], int] = {}
    for cpu in cpus:
        try:
            status = os.stat(directory / f"cpu{cpu}.lock")
        except OSError:
            continue
        files[(os.major(status.st_dev), os.minor(status.st_dev), status.st_ino)] = cpu
    try:
        table = PROC_LOCKS.read_text()
    except OSError:
        return set()
    held = set()
    for line in table.splitlines():  # "1: FLOCK  ADVISORY  WRITE <pid> <major>:<minor>:<inode> 0 EOF"
        fields = line.split()
        if "FLOCK" not in fields or "->" in fields:  # "->": a process waiting for the lock, not holding it
            continue
        try:
            major, minor, inode = fields[fields.index("FLOCK") + 4].split(":")
            key = (int(major, 16), int(minor, 16), int(inode))
        except (IndexError, ValueError):
            continue
        if key in files:
            held.add(files[key])
    return held
