"""Supervision of node processes: one process group, logs to files, staged stop, no orphans.

Every node runs as its own process in one new process group (its first node leads it), so nothing of
the graph can outlive the launcher: stopping signals each node (SIGINT, then SIGTERM, then SIGKILL, each
after a timeout) and finally sweeps the group with SIGKILL. A node is started from its installed
executable (what ``ros2 run`` executes) or forked by a fork server (graph/forkserver.py: the imports done
once); either way it is this process's child, waited for and signalled alike.
"""

from __future__ import annotations

import ctypes
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO

from surge_sil._interrupts import interrupts_deferred
from surge_sil.graph import forkserver
from surge_sil.graph.errors import GraphError

#: Seconds a node gets to exit after SIGINT (it waits for acknowledgements first), then after SIGTERM.
SIGINT_GRACE_S = 5.0
SIGTERM_GRACE_S = 2.0
#: What a Ctrl-C while the nodes are being stopped prints (once): the command waits for them.
STOP_NOTICE = (
    f"stopping the nodes first (at most {SIGINT_GRACE_S + SIGTERM_GRACE_S:g} s): "
    "the recorder finalises its bag"
)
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


def process_start_monotonic(pid: int | None = None) -> float | None:
    """CLOCK_MONOTONIC [s] at which process ``pid`` (default: this one) started; None when unknown.

    The kernel keeps a process's start in clock ticks (10 ms) of boot time; the difference between the
    boot-time and monotonic clocks now converts it.
    """
    try:
        stat = Path(f"/proc/{pid or 'self'}/stat").read_text()
        ticks = int(stat[stat.rfind(")") + 2 :].split()[19])  # field 22: starttime
        boot_now, monotonic_now = time.clock_gettime(time.CLOCK_BOOTTIME), time.monotonic()
    except (OSError, ValueError, IndexError, AttributeError):
        return None
    return monotonic_now - (boot_now - ticks / os.sysconf("SC_CLK_TCK"))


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


class ForkedProcess:
    """A node forked by the fork server and adopted by this process: Popen's polling, waiting, signalling."""

    def __init__(self, pid: int, args: Sequence[str]) -> None:
        self.pid = pid
        self.args = list(args)
        self.returncode: int | None = None

    def poll(self) -> int | None:
        """Exit code once it has exited (negative: killed by that signal), else None."""
        if self.returncode is None:
            try:
                pid, status = os.waitpid(self.pid, os.WNOHANG)
            except ChildProcessError:  # reaped by someone else: what Popen reports then
                self.returncode = 0
            else:
                if pid:
                    self.returncode = os.waitstatus_to_exitcode(status)
        return self.returncode

    def wait(self, timeout: float | None = None) -> int:
        """Wait until it exits; subprocess.TimeoutExpired after ``timeout`` seconds."""
        deadline = None if timeout is None else time.monotonic() + timeout
        while (code := self.poll()) is None:
            if deadline is not None and time.monotonic() >= deadline:
                raise subprocess.TimeoutExpired(self.args, timeout or 0.0)
            time.sleep(POLL_S)
        return code

    def send_signal(self, sig: int) -> None:
        """Signal it unless it has been waited for (its pid may be another process's by then)."""
        if self.poll() is None:
            os.kill(self.pid, sig)

    def kill(self) -> None:
        """SIGKILL."""
        self.send_signal(signal.SIGKILL)


@dataclass
class NodeProcess:
    """One running node: its process, log file and name (``log`` is None when the node opened it itself)."""

    name: str
    process: subprocess.Popen[bytes] | ForkedProcess
    log_path: Path
    log: IO[bytes] | None = field(repr=False)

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


class ForkServer:
    """A running fork server (graph/forkserver.py), and this process's role of child subreaper meanwhile.

    Forked nodes are re-parented to this process only while it is a subreaper, so the role lasts until
    ``close``; the server serves any number of runs (each ``ProcessGroup`` forks its nodes from it).
    """

    def __init__(self, process: subprocess.Popen[bytes], env: dict[str, str], errors: IO[bytes], was: bool):
        self.process = process
        self.env = env
        self._errors = errors
        self._was_subreaper = was

    @classmethod
    def start(
        cls,
        modules: Sequence[str],
        env: dict[str, str],
        *,
        shared: Sequence[str] = (),
        twin: Sequence[str] = (),
        warm: Sequence[str] = (),
    ) -> ForkServer | None:
        """Start a server that imports ``modules``, with the nodes' ``env``; None where it cannot work.

        With ``twin``, the server imports ``shared`` and then forks a twin that imports ``twin`` (and forks
        the nodes of those modules) while the server imports ``modules``. ``warm``: ``module:function``
        names the server calls once after its imports, to fill a cache its nodes would each fill anew.
        """
        previous = ctypes.c_int(0)
        if not forkserver.prctl(forkserver.PR_GET_CHILD_SUBREAPER, ctypes.addressof(previous)):
            return None
        if not forkserver.prctl(forkserver.PR_SET_CHILD_SUBREAPER, 1):
            return None
        errors = tempfile.TemporaryFile()
        try:
            process = subprocess.Popen(  # noqa: S603 - this Python, our own module
                forkserver.command(sys.executable),
                stdin=subprocess.PIPE,
                stdout=subprocess.PIPE,
                stderr=errors,
                env=env,
                close_fds=True,
                process_group=0,  # its own group: a terminal's Ctrl-C goes to the launcher only
            )
        except OSError:
            errors.close()
            forkserver.prctl(forkserver.PR_SET_CHILD_SUBREAPER, int(bool(previous.value)))
            return None
        server = cls(process, env, errors, bool(previous.value))
        try:
            server._send(
                {"shared": list(shared), "preload": list(modules), "twin": list(twin), "warm": list(warm)}
            )
        except OSError:
            pass  # the first fork says why
        return server

    def _send(self, request: dict[str, object]) -> None:
        if self.process.stdin is None:
            raise OSError("the fork server is closed")
        self.process.stdin.write((json.dumps(request) + "\n").encode())
        self.process.stdin.flush()

    def fork(self, name: str, module: str, argv: Sequence[str], log_path: Path, pgid: int | None) -> int:
        """The pid of node ``name`` forked into process group ``pgid`` (None: a new one it leads)."""
        request = {"name": name, "module": module, "argv": list(argv), "log": str(log_path.resolve())}
        try:
            self._send({**request, "pgid": pgid})
            assert self.process.stdout is not None
            reply = json.loads(self.process.stdout.readline() or b"{}")
        except (OSError, ValueError, AssertionError):
            reply = {}
        if "pid" not in reply:
            raise GraphError(f"cannot start {name} (fork server): {reply.get('error') or self._failure()}")
        return int(reply["pid"])

    def _failure(self) -> str:
        """Why the server did not answer: its exit and last line of error output."""
        code = self.process.poll()
        self._errors.seek(0)
        lines = self._errors.read().decode(errors="replace").split("\n")
        last = next((line.strip() for line in reversed(lines) if line.strip()), "")
        ended = f"exited with code {code}" if code is not None else "no answer"
        return f"{ended}{': ' + last if last else ''}"

    def close(self) -> None:
        """End the server (the nodes it forked run on, this process's children) and the subreaper role."""
        if self.process.stdin is not None and not self.process.stdin.closed:
            try:
                self.process.stdin.close()
            except OSError:
                pass
        try:
            self.process.wait(timeout=5.0)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait()
        if self.process.stdout is not None:
            self.process.stdout.close()
        self._errors.close()
        forkserver.prctl(forkserver.PR_SET_CHILD_SUBREAPER, int(self._was_subreaper))

    def __enter__(self) -> ForkServer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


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

    def fork(self, name: str, module: str, argv: Sequence[str], server: ForkServer) -> NodeProcess:
        """Fork node ``name`` (``module.main()`` with ``sys.argv = argv``) from ``server`` into the group."""
        log_path = self.log_dir / f"{name}.log"
        pid = server.fork(name, module, argv, log_path, self.pgid)
        if self.pgid is None:
            self.pgid = pid
        node = NodeProcess(name, ForkedProcess(pid, argv), log_path, None)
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

        Linux keeps the CPU mask per thread, so each task of the process is set. Raises OSError when the
        system refuses (e.g. a CPU not allowed).
        """
        self._each_thread(names, lambda tid: os.sched_setaffinity(tid, cpus))

    def set_batch_scheduling(self, names: Iterable[str]) -> None:
        """Run every thread of the named running nodes SCHED_BATCH (threads started later inherit it).

        A woken SCHED_BATCH thread waits for the CPU instead of preempting the thread that woke it, so a
        node that publishes goes on until it waits itself. Raises OSError when the system refuses.
        """
        self._each_thread(names, lambda tid: os.sched_setscheduler(tid, os.SCHED_BATCH, os.sched_param(0)))

    def _each_thread(self, names: Iterable[str], action: Callable[[int], None]) -> None:
        """``action(tid)`` for each thread of the named running nodes; a thread gone meanwhile is skipped."""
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
                    action(tid)
                except ProcessLookupError:
                    continue

    def close(self) -> None:
        """Stop everything still running, reap every child, sweep the group, close the logs.

        A Ctrl-C meanwhile (a second one, when the first ended the run) is raised once this is done: the
        recorder's bag is finalised before the command returns, never after it.
        """
        with interrupts_deferred(STOP_NOTICE):
            self._close()

    def _close(self) -> None:
        self.stop(list(self.nodes))
        for node in self.nodes.values():
            try:
                node.process.wait(timeout=5.0)
            except subprocess.TimeoutExpired:
                node.process.kill()
                node.process.wait()
            if node.log is not None:
                node.log.close()
        if self.pgid is not None and group_members(self.pgid):
            try:
                os.killpg(self.pgid, signal.SIGKILL)
            except ProcessLookupError:
                pass
