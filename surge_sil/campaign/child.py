"""A campaign worker: attempts one after another, each run through the graph, scored, checked.

``python -m surge_sil.campaign.child`` (started by runner.py with its slot's ROS_DOMAIN_ID) keeps its
imports and one fork server for all its attempts, so a run after the first starts as a warm
``surge-sil run --controller all`` run does. Each request on stdin is one JSON line ``{"job", "result",
"bag", "logs"}`` (paths); while the attempt runs, the worker's stdout and stderr go to
``LOGDIR/worker.log``; it answers with one line on its original stdout: the attempt's code (0 ok, 2 bad
input: no retry, 7 the run failed, 130 interrupted), which the result JSON says too. It ends at EOF, or
after an interrupted attempt. ``_run_graph`` is the campaign's one use of the graph API; the bag is scored
with the analyzer (surge_sil.analysis.analyzer) and compared with ``simulate --mode sampled`` for the seed.
"""

from __future__ import annotations

import json
import os
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO, Any

import numpy as np

from surge_sil.campaign.model import RunJob
from surge_sil.errors import ExitCode

__all__ = ["DETERMINISM_RTOL", "attempt", "determinism_check", "main", "run_attempt", "serve"]

#: The determinism gate: bag vs ``simulate --mode sampled``, relative to each signal's range (metrics:
#: relative to max(|value|, 1 unit): a metric near 0, e.g. a 1e-5 % overshoot, is not held to 1e-9 of itself).
DETERMINISM_RTOL = 1e-9


def _run_graph(
    job: RunJob, config: Any, config_files: list[Path], bag: Path, logs: Path, fork_server: Any
) -> Any:
    """Run the job's graph once (the campaign's only use of the graph API); its ``RunOutcome``.

    Raises the graph's GraphError when a node dies, times out or cannot start.
    """
    from surge_sil.graph.launcher import NODES, RunSpec, run

    spec = RunSpec(
        config=config,
        config_files=tuple(config_files),
        scenario=job.key.scenario,
        controller=job.preset,
        bag=bag,
        seed=job.key.seed,
        mode=job.mode,
        duration=job.duration,
        discretization=job.discretization,
        real_time_factor=job.real_time_factor,
        step_timeout=job.step_timeout,
        connect_timeout=job.connect_timeout,
        nodes=NODES,
        log_dir=logs / "nodes",
        cpu_affinity=job.cpu_affinity,
        executables={"controller_node": job.command} if job.command else {},
    )
    return run(spec, compose=job.compose, fork_server=fork_server)


def determinism_check(job: RunJob, config: Any, run: Any) -> dict[str, Any]:
    """Compare the analysed bag with ``simulate --mode sampled`` for the same seed (signals and metrics)."""
    from surge_sil.core.simulate import simulate

    if not job.determinism:
        return {"checked": False}
    sim = simulate(
        config,
        job.key.scenario,
        job.preset,
        mode="sampled",
        seed=job.key.seed,
        method=job.discretization,
        duration=job.duration,
    )
    signals = {}
    for name, bag_values, sim_values in (("y", run.y, sim.y[0]), ("u", run.u, sim.u[0])):
        if bag_values.shape != sim_values.shape:
            signals[name] = float("inf")
            continue
        span = float(np.ptp(sim_values)) or 1.0
        signals[name] = float(np.max(np.abs(bag_values - sim_values)) / span)
    sampled = {k: float(v[0]) for k, v in sim.metrics(run.window).items()}
    metric_rel = {
        key: abs(run.metrics[key] - sampled[key]) / max(abs(run.metrics[key]), abs(sampled[key]), 1.0)
        for key in sampled
        if np.isfinite(run.metrics[key]) or np.isfinite(sampled[key])
    }
    worst_signal = max(signals.values())
    worst_metric = max(metric_rel.values(), default=0.0)
    return {
        "checked": True,
        "ok": bool(worst_signal <= DETERMINISM_RTOL and worst_metric <= DETERMINISM_RTOL),
        "signal_rel": signals,
        "max_signal_rel": worst_signal,
        "max_metric_rel": worst_metric,
        "sampled_metrics": sampled,
    }


def run_attempt(job: RunJob, bag: Path, logs: Path, fork_server: Any = None) -> dict[str, Any]:
    """One attempt's work: write the parameter files, run the graph, score the bag, check determinism.

    The bag is analysed once, by the graph's own run (``RunOutcome.analysis``: the analyzer's rules for
    the run's mode, as ``surge-sil run`` reports it).
    """
    from surge_sil.core.config import load_config

    params = logs / "params"
    params.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, text in job.files:
        (params / name).write_text(text)
        paths.append((params / name).resolve())
    config = load_config(paths[: job.base_files], extra=paths[job.base_files :])
    outcome = _run_graph(job, config, paths, bag, logs, fork_server)
    run = outcome.analysis
    if job.mode == "lockstep" and run.y.size != job.samples:
        return {
            "status": "failed",
            "reason": f"{bag}: {run.y.size} samples in the bag, {job.samples} expected",
        }
    return {
        "status": "ok",
        "metrics": run.metrics,
        "determinism": determinism_check(job, config, run),
        "placement": outcome.placement,
    }


def attempt(job_file: Path, result_file: Path, bag: Path, logs: Path, fork_server: Any = None) -> int:
    """Run the attempt ``job_file`` describes and write ``result_file``; its code (0, 2, 7 or 130)."""
    from surge_sil.core.errors import ConfigError, SurgeSilError, UnknownNameError

    job = RunJob.from_json(json.loads(job_file.read_text()))
    code: int = ExitCode.OK
    try:
        data = run_attempt(job, bag, logs, fork_server)
        code = 0 if data["status"] == "ok" else ExitCode.GRAPH_FAILED
    except KeyboardInterrupt:
        data, code = {"status": "interrupted"}, ExitCode.INTERRUPTED
    except (ConfigError, UnknownNameError) as error:  # bad input: another attempt would fail the same way
        data, code = {"status": "failed", "reason": str(error)}, ExitCode.USAGE
    except SurgeSilError as error:  # the graph failed (GraphError) or left a bag the analyzer refuses
        data, code = {"status": "failed", "reason": str(error)}, ExitCode.GRAPH_FAILED
    except Exception as error:  # noqa: BLE001 - a bug: say what it was in the run's failure line
        data = {"status": "failed", "reason": f"internal error: {type(error).__name__}: {error}"}
        code = ExitCode.GRAPH_FAILED
    data["worker"] = os.getpid()  # which warm worker ran it (one per slot), and its fork server
    data["fork_server"] = fork_server.process.pid if fork_server is not None else None
    result_file.write_text(json.dumps(data, default=float))
    if data.get("reason"):
        print(data["reason"], file=sys.stderr)
    return code


@contextmanager
def _output_to(log: Path) -> Iterator[None]:
    """While the block runs, file descriptors 1 and 2 (this process's and its children's) write to ``log``."""
    sys.stdout.flush()
    sys.stderr.flush()
    saved = os.dup(1), os.dup(2)
    with log.open("ab") as target:
        os.dup2(target.fileno(), 1)
        os.dup2(target.fileno(), 2)
    try:
        yield
    finally:
        sys.stdout.flush()
        sys.stderr.flush()
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        os.close(saved[0])
        os.close(saved[1])


def serve(requests: IO[str], replies: IO[str]) -> int:
    """Answer attempt requests until EOF or an interrupted attempt (see the module docstring)."""
    import threadpoolctl  # noqa: F401 - see below

    from surge_sil.graph.launcher import start_fork_server

    # The server copies this process's environment, and a run forks from it only while the two match:
    # threadpoolctl, which the simulator imports, sets KMP_DUPLICATE_LIB_OK when imported (imported after
    # the server started, it made every run start a server of its own). Nothing else the attempts import
    # touches the environment, so the server starts now and imports while this process imports the rest.
    server = start_fork_server()
    import surge_sil.analysis.analyzer
    import surge_sil.core.simulate  # noqa: F401

    try:
        for line in requests:
            request = json.loads(line)
            if server is not None and server.process.poll() is not None:  # it died: the next run needs one
                server.close()
                server = start_fork_server()
            paths = [Path(request[key]) for key in ("job", "result", "bag", "logs")]
            with _output_to(paths[3] / "worker.log"):
                code = attempt(*paths, fork_server=server)
            replies.write(f"{code}\n")
            replies.flush()
            if code == ExitCode.INTERRUPTED:
                return code
    except KeyboardInterrupt:  # between attempts: nothing is running
        return ExitCode.INTERRUPTED
    finally:
        if server is not None:
            server.close()
    return 0


def main() -> int:
    """Entry of a worker: requests on stdin, replies on the stdout it started with (its output elsewhere)."""
    replies = os.fdopen(os.dup(1), "w")
    os.dup2(2, 1)  # a stray print between attempts must not corrupt the replies
    return serve(sys.stdin, replies)


if __name__ == "__main__":
    code = main()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)  # no interpreter teardown (~0.1 s of numpy/scipy/rclpy): the campaign waits for it
