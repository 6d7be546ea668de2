"""Supervision of node processes: one process group, logs to files, staged stop, no orphans.

Every node runs from its installed executable (what ``ros2 run`` executes) in one new process group,
so nothing of the graph can outlive the launcher: stopping signals each node (SIGINT, then SIGTERM,
then SIGKILL, each after a timeout) and finally sweeps the group with SIGKILL.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO

from surge_sil.graph.errors import GraphError

#: Seconds a node gets to exit after SIGINT (it waits for acknowledgements first), then after SIGTERM.
SIGINT_GRACE_S = 5.0
SIGTERM_GRACE_S = 2.0
POLL_S = 0.01


def node_command(executable: str) -> list[str]:
    """Command line of an installed node executable: beside this Python, then on PATH, else ``python -m``."""
    beside = Path(sys.executable).parent / executable
    if beside.is_file() and os.access(beside, os.X_OK):
        return [str(beside)]
    found = shutil.which(executable)
    if found:
        return [found]
    return [sys.executable, "-m", f"surge_sil.nodes.{executable}"]


def proc_stat(pid: int) -> tuple[str, int] | None:
    """(state letter, process group id) of ``pid`` from /proc/<pid>/stat; None when it is gone."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    fields = stat[stat.rfind(")") + 2 :].split()  # the command name in (...) may hold spaces
    return fields[0], int(fields[2])


def alive(pid: int) -> bool:
    """Whether ``pid`` runs (exists and is not a zombie)."""
    stat = proc_stat(pid)
    return stat is not None and stat[0] != "Z"


def group_members(pgid: int) -> list[int]:
    """PIDs of live (non-zombie) processes in process group ``pgid``, from /proc."""
    members = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit() and (stat := proc_stat(int(entry.name))) is not None:
            if stat[0] != "Z" and stat[1] == pgid:
                members.append(int(entry.name))
    return members


@dataclass
class NodeProcess:
    """One running node: its process, log file and name."""

    name: str
    process: subprocess.Popen[bytes]
    log_path: Path
    log: IO[bytes] = field(repr=False)

    @property
    def returncode(self) -> int | None:
        """Exit code once it has exited (negative: killed by that signal), else None."""
        return self.process.poll()

    def last_line(self) -> str:
        """Last non-empty line of the node's log (its error message, when it failed)."""
        try:
            lines = [
                line.strip()
                for line in self.log_path.read_text(errors="replace").splitlines()
                if line.strip()
            ]
        except OSError:
            return ""
        return lines[-1] if lines else ""


class ProcessGroup:
    """Starts nodes in one new process group and stops them in order, escalating signals."""

    def __init__(self, log_dir: Path) -> None:
        self.log_dir = log_dir
        self.nodes: dict[str, NodeProcess] = {}
        self.pgid: int | None = None

    def start(self, name: str, argv: Sequence[str], env: dict[str, str] | None = None) -> NodeProcess:
        """Start one node with stdout/stderr in ``<log_dir>/<name>.log``."""
        log_path = self.log_dir / f"{name}.log"
        log = log_path.open("wb")
        try:
            process = subprocess.Popen(  # noqa: S603 - our own executables, no shell
                list(argv),
                stdin=subprocess.DEVNULL,
                stdout=log,
                stderr=subprocess.STDOUT,
                env=env,
                close_fds=True,
                process_group=0 if self.pgid is None else self.pgid,
            )
        except OSError as error:
            log.close()
            raise GraphError(f"cannot start {name} ({argv[0]}): {error}") from None
        if self.pgid is None:
            self.pgid = process.pid
        node = NodeProcess(name, process, log_path, log)
        self.nodes[name] = node
        return node

    def exited(self) -> list[NodeProcess]:
        """Nodes that have exited so far."""
        return [node for node in self.nodes.values() if node.returncode is not None]

    def wait(self, names: Iterable[str], timeout_s: float) -> bool:
        """Wait until the named nodes have exited; False on timeout."""
        deadline = time.monotonic() + timeout_s
        pending = [self.nodes[n] for n in names if n in self.nodes]
        while time.monotonic() < deadline:
            if all(node.returncode is not None for node in pending):
                return True
            time.sleep(POLL_S)
        return all(node.returncode is not None for node in pending)

    def stop(self, names: Iterable[str], sigint_grace_s: float = SIGINT_GRACE_S) -> None:
        """SIGINT the named nodes together; then SIGTERM, then SIGKILL whoever still runs after each grace."""
        pending = [self.nodes[n] for n in names if n in self.nodes and self.nodes[n].returncode is None]
        for sig, grace in (
            (signal.SIGINT, sigint_grace_s),
            (signal.SIGTERM, SIGTERM_GRACE_S),
            (signal.SIGKILL, 5.0),
        ):
            pending = [node for node in pending if node.returncode is None]
            if not pending:
                break
            for node in pending:
                try:
                    node.process.send_signal(sig)
                except ProcessLookupError:
                    pass
            self.wait([node.name for node in pending], grace)

    def set_affinity(self, names: Iterable[str], cpus: set[int]) -> None:
        """Let every thread of the named running nodes run only on ``cpus`` (threads started later inherit).

        Linux keeps the CPU mask per thread, so each task of the process is set; a thread that ends while
        this runs is no longer there to set. Raises OSError when the system refuses (e.g. a CPU not allowed).
        """
        for name in names:
            node = self.nodes.get(name)
            if node is None or node.returncode is not None:
                continue
            try:
                threads = [int(tid) for tid in os.listdir(f"/proc/{node.process.pid}/task")]
            except FileNotFoundError:
                continue  # exited since returncode was read
            for tid in threads:
                try:
                    os.sched_setaffinity(tid, cpus)
                except ProcessLookupError:
                    continue

    def close(self) -> None:
        """Stop everything still running, reap every child, sweep the group, close the logs."""
        self.stop(list(self.nodes))
        for node in self.nodes.values():
            try:
                node.process.wait(timeout=5.0)
            except subprocess.TimeoutExpired:
                node.process.kill()
                node.process.wait()
            node.log.close()
        if self.pgid is not None and group_members(self.pgid):
            try:
                os.killpg(self.pgid, signal.SIGKILL)
            except ProcessLookupError:
                pass
