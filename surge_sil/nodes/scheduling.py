"""Real-time scheduling of a wall-clock node's own process: SCHED_FIFO and locked memory where permitted.

``auto``: every thread of the process runs SCHED_FIFO at FIFO_PRIORITY (above every normal process, below
the kernel's threaded interrupts and any real-time task a vehicle's own software may run higher), with
1 ns timer slack, and its memory is locked (``mlockall``, pages locked as they are touched, never
prefaulted) when no RLIMIT_MEMLOCK can make a later allocation fail. Where the OS refuses SCHED_FIFO (no
root or CAP_SYS_NICE, RLIMIT_RTPRIO 0, a container without a real-time budget) the process keeps the
OS's scheduling and the phrase returned says why. ``os``: nothing changes. Children started with
fork/exec get normal scheduling back (SCHED_RESET_ON_FORK). Only an executable's ``main`` calls this,
never a composed process, whose other nodes and supervisor would be changed too.
"""

from __future__ import annotations

import ctypes
import os
import resource
import threading

__all__ = ["FIFO_PRIORITY", "SCHEDULING_CHOICES", "policy_name", "take_realtime_scheduling"]

#: ``os`` rather than ``off``: YAML (a parameter file, ``-p name:=off``) reads a bare off as false.
SCHEDULING_CHOICES = ("auto", "os")
#: SCHED_FIFO priority (1-99): any is above every SCHED_OTHER process; 10 stays below threaded IRQs (50).
FIFO_PRIORITY = 10
_POLICIES = ("SCHED_OTHER", "SCHED_BATCH", "SCHED_IDLE", "SCHED_FIFO", "SCHED_RR")
_MCL_CURRENT, _MCL_FUTURE, _MCL_ONFAULT = 1, 2, 4
_PR_SET_TIMERSLACK = 29


def take_realtime_scheduling(choice: str) -> str:
    """Apply ``choice`` ("auto" or "os") to this process; a short phrase saying what it now runs with."""
    if choice == "os":
        return "OS scheduling (realtime_scheduling os)"
    if not hasattr(os, "sched_setscheduler"):
        return "OS scheduling (SCHED_FIFO not available on this system)"
    libc = ctypes.CDLL(None, use_errno=True)
    libc.prctl(_PR_SET_TIMERSLACK, 1, 0, 0, 0)  # wake at the deadline, not up to 50 us after it
    policy = os.SCHED_FIFO | os.SCHED_RESET_ON_FORK
    try:
        os.sched_setscheduler(0, policy, os.sched_param(FIFO_PRIORITY))
    except OSError as error:
        return f"OS scheduling (SCHED_FIFO refused: {error.strerror})"
    threads = 1 + _fifo_other_threads(policy)
    return f"SCHED_FIFO priority {FIFO_PRIORITY} ({threads} threads), {_lock_memory(libc)}"


def policy_name() -> str:
    """This thread's scheduling policy by its Linux name (e.g. SCHED_BATCH), for a run's report."""
    policy = os.sched_getscheduler(0) & ~os.SCHED_RESET_ON_FORK
    names = {getattr(os, name): name for name in _POLICIES}
    return names.get(policy, f"policy {policy}")


def _fifo_other_threads(policy: int) -> int:
    """Move the process's other threads (DDS's) to ``policy``, so none holds a lock the loop waits for."""
    moved = 0
    own = threading.get_native_id()
    for tid in (int(entry) for entry in os.listdir("/proc/self/task")):
        if tid == own:
            continue
        try:
            os.sched_setscheduler(tid, policy, os.sched_param(FIFO_PRIORITY))
            moved += 1
        except ProcessLookupError:  # the thread ended meanwhile
            continue
    return moved


def _lock_memory(libc: ctypes.CDLL) -> str:
    soft, _ = resource.getrlimit(resource.RLIMIT_MEMLOCK)
    if soft != resource.RLIM_INFINITY and os.geteuid() != 0:
        return "memory not locked (RLIMIT_MEMLOCK is limited)"
    if libc.mlockall(_MCL_CURRENT | _MCL_FUTURE | _MCL_ONFAULT) != 0:
        return f"memory not locked ({os.strerror(ctypes.get_errno())})"
    return "memory locked"
