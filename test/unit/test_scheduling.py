"""plant_node's real-time scheduling: SCHED_FIFO for every thread where permitted, a clear fallback where not.

Each case runs in a child process (scheduling is per process: pytest's own must not change).
"""

from __future__ import annotations

import ctypes
import json
import os
import resource
import subprocess
import sys

import pytest

from surge_sil.nodes.scheduling import FIFO_PRIORITY

#: The child takes the scheduling with a second thread already running (as DDS's are), then reports.
CHILD = """
import json, os, sys, threading
from surge_sil.nodes.scheduling import take_realtime_scheduling
ready, stop = threading.Event(), threading.Event()
worker = threading.Thread(target=lambda: (ready.set(), stop.wait()))
worker.start(); ready.wait()
phrase = take_realtime_scheduling(sys.argv[1])
policies = [os.sched_getscheduler(0), os.sched_getscheduler(worker.native_id)]  # | SCHED_RESET_ON_FORK
stop.set(); worker.join()
print(json.dumps({"phrase": phrase, "policies": policies, "priority": os.sched_getparam(0).sched_priority}))
"""


#: prctl(2) option and capability(7) number: drop a capability from the bounding set (gone after exec).
PR_CAPBSET_DROP, CAP_SYS_NICE = 24, 23


def unprivileged() -> None:
    """In the child before exec: no CAP_SYS_NICE and RLIMIT_RTPRIO 0, as for an ordinary user."""
    if ctypes.CDLL(None, use_errno=True).prctl(PR_CAPBSET_DROP, CAP_SYS_NICE, 0, 0, 0) != 0:
        raise OSError(ctypes.get_errno(), "prctl(PR_CAPBSET_DROP)")
    resource.setrlimit(resource.RLIMIT_RTPRIO, (0, 0))


def take_in_child(choice: str, *, privileged: bool = True) -> dict:
    """What a fresh process reports after ``take_realtime_scheduling(choice)``."""
    result = subprocess.run(
        [sys.executable, "-c", CHILD, choice],
        capture_output=True,
        text=True,
        timeout=30,
        check=True,
        preexec_fn=None if privileged else unprivileged,
    )
    return json.loads(result.stdout)


def fifo_permitted() -> bool:
    """Whether this process may use SCHED_FIFO at FIFO_PRIORITY (root, or an RLIMIT_RTPRIO that allows it)."""
    return os.geteuid() == 0 or resource.getrlimit(resource.RLIMIT_RTPRIO)[0] >= FIFO_PRIORITY


def test_os_leaves_the_os_scheduling_and_says_so() -> None:
    report = take_in_child("os")
    assert report["phrase"] == "OS scheduling (realtime_scheduling os)"
    assert report["policies"] == [os.SCHED_OTHER, os.SCHED_OTHER]


def test_auto_runs_every_thread_sched_fifo_where_permitted_and_falls_back_in_one_phrase_where_not() -> None:
    report = take_in_child("auto")
    if fifo_permitted():
        fifo = os.SCHED_FIFO | os.SCHED_RESET_ON_FORK  # children of the plant get the OS's scheduling back
        assert report["policies"] == [fifo, fifo] and report["priority"] == FIFO_PRIORITY
        assert report["phrase"].startswith(f"SCHED_FIFO priority {FIFO_PRIORITY} (2 threads), memory ")
    else:
        assert report["policies"] == [os.SCHED_OTHER, os.SCHED_OTHER]
        assert report["phrase"].startswith("OS scheduling (SCHED_FIFO refused: ")


@pytest.mark.skipif(os.geteuid() != 0, reason="as an ordinary user the test above checks the fallback")
def test_auto_without_the_privilege_keeps_the_os_scheduling_and_names_the_refusal() -> None:
    report = take_in_child("auto", privileged=False)
    assert report["policies"] == [os.SCHED_OTHER, os.SCHED_OTHER]
    assert report["phrase"] == "OS scheduling (SCHED_FIFO refused: Operation not permitted)"
