"""One cell of a campaign: claim a domain, run the graph in a child process, retry a failed attempt.

Each attempt is ``python -m surge_sil.campaign.child JOB RESULT BAG LOGS`` with the claimed
ROS_DOMAIN_ID (the graph's nodes inherit the environment, and rclpy reads the domain from it, so a
child process per run is what lets runs side by side use different domains); see child.py.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

from surge_sil.campaign.domains import DomainRange, claim_domain
from surge_sil.campaign.model import RunJob, RunResult
from surge_sil.errors import ExitCode

__all__ = ["ActiveRuns", "execute"]

#: Seconds an interrupted attempt gets to stop its nodes and finalise its bag before it is killed.
INTERRUPT_GRACE_S = 40.0


class ActiveRuns:
    """The attempts running now (child processes), so that Ctrl-C can interrupt every one."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._processes: set[subprocess.Popen[bytes]] = set()
        self.stop = threading.Event()

    def add(self, process: subprocess.Popen[bytes]) -> None:
        """Track a started attempt (interrupted at once if the campaign is already stopping)."""
        with self._lock:
            self._processes.add(process)
        if self.stop.is_set():
            _signal(process, signal.SIGINT)

    def discard(self, process: subprocess.Popen[bytes]) -> None:
        """Forget a finished attempt."""
        with self._lock:
            self._processes.discard(process)

    def interrupt(self) -> None:
        """Stop the campaign: no new attempt starts, every running one gets SIGINT (it finalises its bag)."""
        self.stop.set()
        with self._lock:
            processes = list(self._processes)
        for process in processes:
            _signal(process, signal.SIGINT)


def _signal(process: subprocess.Popen[bytes], sig: int) -> None:
    try:
        process.send_signal(sig)
    except ProcessLookupError:
        pass


def execute(
    job: RunJob, bag: Path, run_dir: Path, domains: DomainRange, active: ActiveRuns | None = None
) -> RunResult:
    """Run one cell with up to ``job.retries`` retries in a claimed domain; never raises for a failed run."""
    active = active or ActiveRuns()
    started = time.monotonic()
    claim = claim_domain(domains, stop=active.stop)
    if claim is None:
        return RunResult(job.key, "interrupted", fingerprint=job.fingerprint)
    attempts: list[str] = []
    with claim:
        for attempt in range(1, job.retries + 2):
            if active.stop.is_set():
                return _result(job, "interrupted", attempts, started, claim.domain)
            status, data = _attempt(job, bag, run_dir / f"attempt{attempt}", claim.domain, active)
            if status == "ok":
                result = _result(job, "ok", attempts, started, claim.domain)
                result.metrics = data["metrics"]
                result.determinism = data["determinism"]
                result.placement = data.get("placement", "")
                return result
            if status == "interrupted" or active.stop.is_set():
                return _result(job, "interrupted", attempts, started, claim.domain)
            attempts.append(f"attempt {attempt}: {data.get('reason') or 'failed'}")
            if status == "usage":
                break
            shutil.rmtree(bag, ignore_errors=True)  # a failed attempt's bag is incomplete; its logs stay
    return _result(job, "failed", attempts, started, claim.domain)


def _result(job: RunJob, status: str, attempts: list[str], started: float, domain: int) -> RunResult:
    return RunResult(
        job.key,
        status,
        attempts=list(attempts),
        wall_s=time.monotonic() - started,
        domain=domain,
        fingerprint=job.fingerprint,
    )


def _attempt(job: RunJob, bag: Path, logs: Path, domain: int, active: ActiveRuns) -> tuple[str, dict]:
    """One child process; ('ok' | 'failed' | 'usage' | 'interrupted', its result or a reason)."""
    shutil.rmtree(logs, ignore_errors=True)
    logs.mkdir(parents=True)
    job_file, result_file = logs / "job.json", logs / "result.json"
    job_file.write_text(json.dumps(job.to_json()))
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), PYTHONUNBUFFERED="1")
    argv = [
        sys.executable,
        "-m",
        "surge_sil.campaign.child",
        str(job_file),
        str(result_file),
        str(bag),
        str(logs),
    ]
    with (logs / "worker.log").open("wb") as log:
        process = subprocess.Popen(  # noqa: S603 - our own module, no shell
            argv, stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT, env=env, process_group=0
        )
        active.add(process)
        try:
            timed_out = _wait(process, job.run_timeout, active)
        finally:
            active.discard(process)
    try:
        data = json.loads(result_file.read_text())
    except (OSError, ValueError):
        data = {}
    if timed_out:
        return "failed", {"reason": f"timed out after {job.run_timeout:g} s (logs in {logs})"}
    if process.returncode == 0 and data.get("status") == "ok":
        return "ok", data
    if process.returncode == ExitCode.INTERRUPTED or data.get("status") == "interrupted":
        return "interrupted", data
    reason = data.get("reason") or f"run process exited with code {process.returncode} (logs in {logs})"
    return ("usage" if process.returncode == ExitCode.USAGE else "failed"), {"reason": reason}


def _wait(process: subprocess.Popen[bytes], timeout_s: float, active: ActiveRuns) -> bool:
    """Wait for the attempt; True if it had to be stopped for running past ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while process.poll() is None:
        if time.monotonic() > deadline:
            _signal(process, signal.SIGINT)
            _wait_or_kill(process)
            return True
        if active.stop.is_set():
            _wait_or_kill(process)
            return False
        time.sleep(0.05)
    return False


def _wait_or_kill(process: subprocess.Popen[bytes]) -> None:
    """Give a stopping attempt INTERRUPT_GRACE_S to finish (its bag, its report), then kill it."""
    try:
        process.wait(INTERRUPT_GRACE_S)
    except subprocess.TimeoutExpired:
        process.kill()
        process.wait()
