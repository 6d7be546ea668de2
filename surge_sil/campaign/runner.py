"""One cell of a campaign: run the graph on the slot's warm worker process, retry a failed attempt.

Each slot (a thread of the campaign's pool) has one worker, ``python -m surge_sil.campaign.child``, in a
ROS domain the slot claims for the whole campaign (the graph's nodes inherit the worker's environment,
and rclpy reads the domain from it, so a process per slot is what lets runs side by side use different
domains). The worker keeps its imports and fork server from run to run; see child.py.
"""

from __future__ import annotations

import json
import os
import select
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

from surge_sil.campaign.domains import DomainClaim, DomainRange, claim_domain
from surge_sil.campaign.model import RunJob, RunResult
from surge_sil.errors import ExitCode

__all__ = ["ActiveRuns", "Worker", "Workers", "execute"]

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


class Worker:
    """A warm worker process (child.py) in one claimed domain: attempts run in it one after another.

    It keeps its imports and its fork server between attempts; one that timed out, was interrupted or
    died is replaced by a new process in the same domain.
    """

    def __init__(self, claim: DomainClaim) -> None:
        self.claim = claim
        self.process: subprocess.Popen[bytes] | None = None

    def _start(self) -> subprocess.Popen[bytes]:
        env = dict(os.environ, ROS_DOMAIN_ID=str(self.claim.domain), PYTHONUNBUFFERED="1")
        return subprocess.Popen(  # noqa: S603 - our own module, no shell
            [sys.executable, "-m", "surge_sil.campaign.child"],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL,  # during an attempt its output goes to the attempt's worker.log
            env=env,
            process_group=0,
        )

    def attempt(self, request: dict[str, str], timeout_s: float, active: ActiveRuns) -> int | str:
        """Run one attempt; its code, or why there is none ('timed out', 'interrupted' or 'died')."""
        if self.process is None or self.process.poll() is not None:
            self.process = self._start()
        process = self.process
        assert process.stdin is not None and process.stdout is not None
        active.add(process)
        try:
            try:
                process.stdin.write((json.dumps(request) + "\n").encode())
                process.stdin.flush()
            except OSError:
                return self._lost("died")
            reply = _read_line(process, timeout_s, active)
        finally:
            active.discard(process)
        if isinstance(reply, str):
            return self._lost(reply)
        return reply

    def _lost(self, why: str) -> str:
        """The worker cannot go on (or is going away): stop it; the next attempt starts a new one."""
        if self.process is not None:
            if why == "timed out":
                _signal(self.process, signal.SIGINT)
            _wait_or_kill(self.process)
            self.process = None
        return why

    def end(self) -> None:
        """Tell the worker to exit (EOF on its requests); ``close`` waits for it."""
        if self.process is not None and self.process.stdin is not None:
            try:
                self.process.stdin.close()
            except OSError:
                pass

    def close(self) -> None:
        """End the worker, wait for it and release its domain."""
        if self.process is not None:
            self.end()
            _wait_or_kill(self.process)
            self.process = None
        self.claim.release()


def _read_line(process: subprocess.Popen[bytes], timeout_s: float, active: ActiveRuns) -> int | str:
    """The worker's reply (an exit code), or 'timed out' / 'interrupted' / 'died'."""
    assert process.stdout is not None
    deadline = time.monotonic() + timeout_s
    stream = process.stdout.fileno()
    line = b""
    while not line.endswith(b"\n"):
        if time.monotonic() > deadline:
            return "timed out"
        if active.stop.is_set():  # the campaign's interrupt has signalled it; Worker._lost waits for it
            return "interrupted"
        ready, _, _ = select.select([stream], [], [], 0.05)
        if ready:
            chunk = os.read(stream, 64)
            if not chunk:
                return "died"
            line += chunk
    return int(line)


class Workers:
    """One worker per campaign slot (thread), created at its slot's first run; ``close`` ends them all."""

    def __init__(self, domains: DomainRange, active: ActiveRuns) -> None:
        self.domains = domains
        self.active = active
        self._local = threading.local()
        self._lock = threading.Lock()
        self._all: list[Worker] = []

    def mine(self) -> Worker | None:
        """This slot's worker (claiming its domain the first time); None if the campaign is stopping."""
        worker = getattr(self._local, "worker", None)
        if worker is None:
            claim = claim_domain(self.domains, stop=self.active.stop)
            if claim is None:
                return None
            worker = self._local.worker = Worker(claim)
            with self._lock:
                self._all.append(worker)
        return worker

    def close(self) -> None:
        """End every worker and release every domain."""
        with self._lock:
            workers, self._all = self._all, []
        for worker in workers:  # all told first: they exit side by side
            worker.end()
        for worker in workers:
            worker.close()

    def __enter__(self) -> Workers:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def execute(job: RunJob, bag: Path, run_dir: Path, workers: Workers) -> RunResult:
    """Run one cell, with up to ``job.retries`` retries, on this slot's worker; never raises for a failure."""
    started = time.monotonic()
    worker = workers.mine()
    if worker is None:
        return RunResult(job.key, "interrupted", fingerprint=job.fingerprint)
    domain = worker.claim.domain
    attempts: list[str] = []
    for number in range(1, job.retries + 2):
        if workers.active.stop.is_set():
            return _result(job, "interrupted", attempts, started, domain)
        status, data = _attempt(job, bag, run_dir / f"attempt{number}", worker, workers.active)
        if status == "ok":
            result = _result(job, "ok", attempts, started, domain)
            result.metrics = data["metrics"]
            result.determinism = data["determinism"]
            result.placement = data.get("placement", "")
            return result
        if status == "interrupted" or workers.active.stop.is_set():
            return _result(job, "interrupted", attempts, started, domain)
        attempts.append(f"attempt {number}: {data.get('reason') or 'failed'}")
        if status == "usage":
            break
        shutil.rmtree(bag, ignore_errors=True)  # a failed attempt's bag is incomplete; its logs stay
    return _result(job, "failed", attempts, started, domain)


def _result(job: RunJob, status: str, attempts: list[str], started: float, domain: int) -> RunResult:
    return RunResult(
        job.key,
        status,
        attempts=list(attempts),
        wall_s=time.monotonic() - started,
        domain=domain,
        fingerprint=job.fingerprint,
    )


def _attempt(job: RunJob, bag: Path, logs: Path, worker: Worker, active: ActiveRuns) -> tuple[str, dict]:
    """One attempt on ``worker``; ('ok' | 'failed' | 'usage' | 'interrupted', its result or a reason)."""
    shutil.rmtree(logs, ignore_errors=True)
    logs.mkdir(parents=True)
    job_file, result_file = logs / "job.json", logs / "result.json"
    job_file.write_text(json.dumps(job.to_json()))
    request = {"job": job_file, "result": result_file, "bag": bag, "logs": logs}
    code = worker.attempt({k: str(v) for k, v in request.items()}, job.run_timeout, active)
    try:
        data = json.loads(result_file.read_text())
    except (OSError, ValueError):
        data = {}
    if code == "timed out":
        return "failed", {"reason": f"timed out after {job.run_timeout:g} s (logs in {logs})"}
    if code == "died":
        return "failed", {"reason": f"the campaign worker process died (logs in {logs})"}
    if code == 0 and data.get("status") == "ok":
        return "ok", data
    if code in ("interrupted", ExitCode.INTERRUPTED) or data.get("status") == "interrupted":
        return "interrupted", data
    reason = data.get("reason") or f"the attempt ended with code {code} (logs in {logs})"
    return ("usage" if code == ExitCode.USAGE else "failed"), {"reason": reason}


def _wait_or_kill(process: subprocess.Popen[bytes]) -> None:
    """Give a stopping attempt INTERRUPT_GRACE_S to finish (its bag, its report), then kill it."""
    try:
        process.wait(INTERRUPT_GRACE_S)
    except subprocess.TimeoutExpired:
        process.kill()
        process.wait()
