"""The fork server of a multi-process run: the nodes' imports done once, each node a fork of it.

Six interpreters each importing numpy, rclpy and the node modules cost ~2.7 s of CPU, most of a short
run's start-up on two cores. ``serve`` imports them once, before anything calls ``rclpy.init`` (no DDS
participant and no DDS thread exist yet, so a fork starts as clean as an exec would), then forks one
process per request. It runs as the leader of the run's process group (the nodes are in that group) and
dies with the launcher (``PR_SET_PDEATHSIG``) or when the launcher closes its requests pipe. It serves
every run of a command (``surge-sil run --controller all``: six graphs, one set of imports); each run's
nodes get a new process group of their own (its first node leads it), never the server's.

A node is forked twice (the middle process exits at once), so it is re-parented to the launcher, which
made itself a child subreaper (``PR_SET_CHILD_SUBREAPER``): the launcher waits for it, reads its exit
code and signals it as it would a process it started itself, and a crash of the server after the fork
cannot touch it; a launcher that dies, even by SIGKILL, stops its nodes (SIGINT, their clean stop) with
it (``PR_SET_PDEATHSIG``). Each node then is what its executable would be: its log file as stdout and stderr,
``/dev/null`` as stdin, ``sys.argv`` and the process name (``/proc/<pid>/comm``, the command line as far
as the server's own command line has room) of its executable, the server's environment (the launcher
starts the server with the nodes' environment), and its module's ``main()`` for its exit code.

Its imports are split in two so that both CPUs work on them: the server imports the ``shared`` modules
(numpy, rclpy), forks a twin, and then the server imports ``preload`` while the twin imports ``twin``; a
request for a node whose module is in ``twin`` is passed on to the twin, which forks that node the same
way. The twin dies with the server and ends when the server does.

Protocol on the server's stdin/stdout, one JSON object a line: first
``{"shared": [module, ...], "preload": [module, ...], "twin": [module, ...], "warm": [name, ...]}`` (the
modules to import, and the ``module:function`` names the server calls once after its imports; not on the
command line, which ``ps`` and ``/proc`` scans would take for a node's; all but ``preload`` may be left
out), then per node ``{"name", "module", "argv", "log", "pgid"}`` (``pgid`` null: the node leads a new
group) -> ``{"pid": N}`` or ``{"error": "..."}``.
"""

from __future__ import annotations

import atexit
import contextlib
import ctypes
import gc
import importlib
import inspect
import json
import os
import signal
import sys
import time
import traceback
from collections.abc import Sequence
from typing import IO, Any, NoReturn

__all__ = ["PR_GET_CHILD_SUBREAPER", "PR_SET_CHILD_SUBREAPER", "command", "prctl", "serve"]

PR_SET_PDEATHSIG = 1
PR_SET_NAME = 15
PR_SET_CHILD_SUBREAPER = 36
PR_GET_CHILD_SUBREAPER = 37
#: How long a node waits for the launcher to adopt it (its middle process exits at once) [s].
ADOPTION_TIMEOUT_S = 5.0
#: The longest process name Linux keeps (``/proc/<pid>/comm``), without its terminating NUL.
COMM_LENGTH = 15


def prctl(option: int, value: int | bytes) -> bool:
    """``prctl(option, value)`` through libc; False when the system refuses (or it is not Linux)."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        argument = value if isinstance(value, bytes) else ctypes.c_ulong(value)
        zero = ctypes.c_ulong(0)
        return libc.prctl(ctypes.c_int(option), argument, zero, zero, zero) == 0
    except (OSError, AttributeError):
        return False


#: Bytes of command line a forked node can show (the server's is padded to this length).
TITLE_ROOM = 4096


def command(python: str) -> list[str]:
    """The server's command line: ``python -c`` (cwd kept off sys.path) and room for the nodes' own.

    A forked node shows its command line in the argument memory it inherits, so the server's is padded
    with an argument of spaces (never read) to ``TITLE_ROOM`` bytes.
    """
    code = f"import sys; del sys.path[0]; from {__name__} import serve; serve()"
    server = [python, "-c", code]
    return [*server, " " * max(0, TITLE_ROOM - len(_cmdline(server)) - 1)]


def _cmdline(argv: Sequence[str]) -> bytes:
    """What /proc/<pid>/cmdline holds for ``argv``."""
    return b"".join(arg.encode() + b"\0" for arg in argv)


def serve() -> None:
    """Import the modules of the first request, then answer fork requests until stdin closes; exit 0."""
    prctl(PR_SET_PDEATHSIG, signal.SIGKILL)
    if os.getppid() == 1:  # the launcher died before the line above
        os._exit(1)
    launcher = os.getppid()
    requests = sys.stdin.buffer
    plan = json.loads(requests.readline() or b'{"preload": []}')
    _import(plan.get("shared", []))
    twin = _Twin.start(plan["twin"], launcher) if plan.get("twin") else None
    _import(plan["preload"])
    _call(plan.get("warm", []))
    _answer(requests, sys.stdout.fileno(), launcher, twin)
    if twin is not None:
        twin.close()
    os._exit(0)


def _import(modules: Sequence[str]) -> None:
    for module in modules:
        importlib.import_module(module)


def _call(functions: Sequence[str]) -> None:
    """Call each ``module:function`` once: it fills a cache of this process, which every fork inherits.

    One that fails is left to the nodes, which fill the cache themselves (and report what fails there).
    """
    for name in functions:
        module, _, function = name.partition(":")
        with contextlib.suppress(Exception):
            getattr(importlib.import_module(module), function)()


def _answer(requests: IO[bytes], replies: int, launcher: int, twin: _Twin | None = None) -> None:
    """Fork a node per request line (the twin's modules by the twin) and answer each with its pid."""
    _warm_caches()
    gc.freeze()  # the imported objects stay out of the nodes' collections: their pages stay shared
    while line := requests.readline():
        try:
            request = json.loads(line)
            if twin is not None and request.get("module") in twin.modules:
                reply = twin.ask(line)
            else:
                reply = {"pid": _fork_node(request, launcher)}
        except (OSError, ValueError, KeyError) as error:
            reply = {"error": str(error)}
        os.write(replies, (json.dumps(reply) + "\n").encode())


class _Twin:
    """The server's twin: a fork that imports the ``twin`` modules while the server imports its own."""

    def __init__(self, pid: int, modules: Sequence[str], requests: IO[bytes], replies: IO[bytes]) -> None:
        self.pid = pid
        self.modules = set(modules)
        self.requests = requests
        self.replies = replies

    @classmethod
    def start(cls, modules: Sequence[str], launcher: int) -> _Twin:
        """Fork the twin; it reads requests on its stdin and answers on its stdout (pipes to the server)."""
        twin_reads, server_writes = os.pipe()
        server_reads, twin_writes = os.pipe()
        pid = os.fork()
        if pid == 0:
            code = 0
            try:
                prctl(PR_SET_PDEATHSIG, signal.SIGKILL)
                os.dup2(twin_reads, 0)  # the launcher's pipes are the server's alone
                os.dup2(twin_writes, 1)
                for fd in (twin_reads, server_writes, server_reads, twin_writes):
                    os.close(fd)
                _import(modules)
                _answer(os.fdopen(0, "rb", closefd=False), 1, launcher)
            except BaseException:  # noqa: BLE001 - e.g. an import that fails: said on the server's stderr
                traceback.print_exc()
                code = 1
            finally:
                os._exit(code)
        os.close(twin_reads)
        os.close(twin_writes)
        _NODE_CLOSES.extend((server_writes, server_reads))  # a node forked by the server must not keep them
        return cls(pid, modules, os.fdopen(server_writes, "wb"), os.fdopen(server_reads, "rb"))

    def ask(self, line: bytes) -> dict[str, Any]:
        """The twin's answer to one request line."""
        self.requests.write(line)
        self.requests.flush()
        answer = self.replies.readline()
        if not answer:
            raise OSError("the fork server's twin has exited")
        return json.loads(answer)

    def close(self) -> None:
        """End the twin (its requests pipe closes) and wait for it."""
        self.requests.close()
        os.waitpid(self.pid, 0)


#: Descriptors a node forked by this process closes first (the server's pipes to its twin).
_NODE_CLOSES: list[int] = []


def _warm_caches() -> None:
    """Fill once, for every node, two lazy caches each node would otherwise fill anew after its fork.

    - ``inspect``'s module-by-file map: rclpy's logger finds its caller with ``inspect.getframeinfo``,
      whose first call resolves the path of every loaded module (~0.09 s of CPU in a node);
    - the C type support of every ROS message and service type imported so far, which rclpy loads on the
      first publisher, subscription or service of a type (~0.04 s).
    """
    inspect.getframeinfo(sys._getframe())
    for name, module in list(sys.modules.items()):
        if ".msg._" not in name and ".srv._" not in name:
            continue
        for value in vars(module).values():
            importer = getattr(type(value), "__import_type_support__", None)
            if isinstance(value, type) and importer is not None and value.__module__ == name:
                importer()


def _fork_node(request: dict[str, Any], launcher: int) -> int:
    """Fork the node through a middle process that exits at once; the node's pid."""
    read_end, write_end = os.pipe()
    middle = os.fork()
    if middle == 0:
        try:
            os.close(read_end)
            middle_pid = os.getpid()
            node = os.fork()
            if node == 0:
                os.close(write_end)
                for fd in _NODE_CLOSES:
                    os.close(fd)
                _join_group(0, request.get("pgid"))
                _stop_with(launcher, middle_pid)
                _become_node(request)
            _join_group(node, request.get("pgid"))  # here too: the group exists once the pid is answered
            os.write(write_end, str(node).encode())
        finally:
            os._exit(0)
    os.close(write_end)
    with os.fdopen(read_end, "rb") as pipe:
        answer = pipe.read()
    os.waitpid(middle, 0)
    if not answer:
        raise OSError(f"could not fork {request['name']}")
    return int(answer)


def _stop_with(launcher: int, middle: int) -> None:
    """Get SIGINT (a clean stop: the recorder closes its bag) when ``launcher`` dies, even by SIGKILL.

    The death signal follows the parent, so it is set once the middle process is gone and the launcher
    (a subreaper) has adopted this process; a launcher already gone by then ends this node at once.
    """
    deadline = time.monotonic() + ADOPTION_TIMEOUT_S
    while os.getppid() == middle and time.monotonic() < deadline:
        time.sleep(0.001)
    prctl(PR_SET_PDEATHSIG, signal.SIGINT)
    if os.getppid() != launcher:
        os._exit(1)


def _join_group(pid: int, pgid: int | None) -> None:
    """Put ``pid`` (0: this process) into process group ``pgid`` (None: a new group it leads)."""
    try:
        os.setpgid(pid, pgid or 0)
    except OSError:
        pass  # the node has exited, or (from the middle process) already joined by itself


def _become_node(request: dict[str, Any]) -> NoReturn:
    """In the forked child: become the node executable ``request['name']``, run its ``main()``, exit."""
    code: int = 1
    try:
        log = os.open(request["log"], os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        os.dup2(log, 1)
        os.dup2(log, 2)
        os.close(log)
        null = os.open(os.devnull, os.O_RDONLY)
        os.dup2(null, 0)
        os.close(null)
        argv = [str(arg) for arg in request["argv"]]
        _set_title(request["name"], argv)
        sys.argv = argv
        code = _exit_code(importlib.import_module(request["module"]).main())
    except SystemExit as end:
        code = _exit_code(end.code)
    except KeyboardInterrupt:  # as an interpreter does: end by SIGINT itself
        _flush()
        signal.signal(signal.SIGINT, signal.SIG_DFL)
        os.kill(os.getpid(), signal.SIGINT)
    except BaseException:  # noqa: BLE001 - what an uncaught exception does to an interpreter
        traceback.print_exc()
        code = 1
    atexit._run_exitfuncs()
    _flush()
    os._exit(code)


def _exit_code(value: object) -> int:
    """``sys.exit(value)``'s process exit code (a message is printed, and means 1)."""
    if value is None:
        return 0
    if isinstance(value, int):
        return value & 0xFF
    print(value, file=sys.stderr)
    return 1


def _flush() -> None:
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):
            pass


def _set_title(name: str, argv: Sequence[str]) -> None:
    """Process name ``name`` and, as far as the inherited argument memory has room, command line ``argv``.

    The kernel shows /proc/<pid>/cmdline from that memory, so ``ps``, ``pgrep -f`` and ``/proc`` scans
    see the node's executable and arguments, not the server's (cut short, never overflowing, if longer).
    """
    prctl(PR_SET_NAME, name.encode()[:COMM_LENGTH])
    try:
        with open("/proc/self/stat", "rb") as stat:
            fields = stat.read().rsplit(b")", 1)[1].split()
        start, end = int(fields[45]), int(fields[46])  # arg_start, arg_end (stat fields 48 and 49)
    except (OSError, IndexError, ValueError):
        return
    room = end - start
    if room <= 0:
        return
    title = _cmdline(argv)[: room - 1]
    ctypes.memmove(start, title.ljust(room, b"\0"), room)
