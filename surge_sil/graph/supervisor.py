"""One supervisor for every run: one end-of-run state machine over nodes in processes, in-process, or both.

``surge-sil run`` (one process per node), ``surge-sil run --compose`` (every node in this process) and the
replay regression (a controller process driven by a node in this process) all go through ``supervise``:

1. running: until the loop's owner (the plant, or the regression's driver) is done, or a node ends early
   (a failure, except the recorder and the self-ending sources: they stop by themselves after the final
   sample);
2. finishing: in lockstep the recorder gets ``RECORDER_FINISH_S`` to see the final sample; then the
   sources that do not end by themselves are stopped; the loop's owner, then the sources that end by
   themselves, get ``READER_STALL_S`` (a slow reader taking the tail) and ``OWNER_EXIT_S`` more to exit;
   then the recorder.

``Participants`` is what the state machine needs of a set of nodes; ``ProcessNodes`` and ``LocalNodes``
implement it, ``Graph`` combines them.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

from surge_sil.graph.processes import ProcessGroup
from surge_sil.interface.ranges import READER_STALL_S
from surge_sil.interface.report import PlantReport

__all__ = [
    "EXIT_AFTER_RUN_S",
    "OWNER_EXIT_S",
    "RECORDER_FINISH_S",
    "Ending",
    "Graph",
    "LocalNodes",
    "Participants",
    "ProcessNodes",
    "RunRoles",
    "supervise",
]

#: Seconds the recorder gets to see the final sample on every topic after the plant is done.
RECORDER_FINISH_S = 10.0
#: Seconds the loop's owner gets to shut down (report, destroyed node) once the run is over, on top of its
#: READER_STALL_S for slow readers to take the last samples.
OWNER_EXIT_S = 10.0
#: Seconds the owner and the self-ending sources get to exit once the run is over.
EXIT_AFTER_RUN_S = READER_STALL_S + OWNER_EXIT_S
#: Longest wait of one step of the running phase [s].
POLL_S = 0.01
#: Seconds after the run's end before the nodes still waiting for their readers are named (``on_tail``).
TAIL_NOTICE_S = 3.0


@dataclass(frozen=True)
class Ending:
    """A node that has ended: its name, exit code and why (its last log line, or its failure)."""

    name: str
    code: int
    reason: str


@dataclass(frozen=True)
class RunRoles:
    """Who is who in a run: the loop's owner, the recorder (if any), the other nodes (``sources``).

    ``self_ending`` sources end by themselves after the run's last sample (our lockstep nodes: no signal
    cuts a slow reader's tail short); the others are stopped once the owner is done.
    """

    owner: str
    sources: tuple[str, ...]
    recorder: str | None = None
    lockstep: bool = True
    self_ending: tuple[str, ...] = ()


class Participants(Protocol):
    """What the state machine drives: named nodes that run, end, and can be waited for and stopped."""

    def names(self) -> list[str]:
        """The nodes held here."""
        ...

    def advance(self, timeout_s: float) -> None:
        """Let the nodes make progress for at most ``timeout_s``."""
        ...

    def report(self) -> PlantReport | None:
        """The loop owner's latest report, when these nodes hold the owner and it has one."""
        ...

    def ended(self) -> list[Ending]:
        """Nodes that have ended so far."""
        ...

    def stop(self, names: Iterable[str]) -> None:
        """Stop the named nodes that still run (cleanly: what they computed is sent, then they end)."""
        ...

    def close(self) -> None:
        """Stop everything still running and release it."""
        ...


class ProcessNodes:
    """Nodes as OS processes of one ProcessGroup; the owner's report read from its file when replaced."""

    def __init__(self, group: ProcessGroup, report_file: Path | None = None) -> None:
        self.group = group
        self.report_file = report_file
        self._seen: tuple[int, int] | None = None  # (inode, mtime) of the report last read
        self._report: PlantReport | None = None

    def names(self) -> list[str]:
        """The started nodes."""
        return list(self.group.nodes)

    def advance(self, timeout_s: float) -> None:
        """The processes run by themselves: just wait."""
        time.sleep(timeout_s)

    def report(self) -> PlantReport | None:
        """The report file's content, re-read only when the plant has replaced it (it writes it whole)."""
        if self.report_file is None:
            return None
        try:
            stat = self.report_file.stat()
        except FileNotFoundError:
            return self._report
        if (stat.st_ino, stat.st_mtime_ns) != self._seen:
            self._seen = (stat.st_ino, stat.st_mtime_ns)
            self._report = PlantReport.read(self.report_file)
        return self._report

    def ended(self) -> list[Ending]:
        """Exited processes with their exit codes and last log lines."""
        return [Ending(n.name, n.returncode or 0, n.last_line()) for n in self.group.exited()]

    def stop(self, names: Iterable[str]) -> None:
        """SIGINT, then SIGTERM, then SIGKILL (ProcessGroup.stop)."""
        self.group.stop(list(names))

    def close(self) -> None:
        """Stop and reap everything, sweep the process group."""
        self.group.close()


class LocalNodes:
    """Nodes in this process on one Spinner; a finished node ends as its own process would (run_node)."""

    def __init__(
        self,
        nodes: Sequence[Any],
        spinner: Any,
        ack_timeout_s: float = 0.5,
        last: Sequence[str] = (),
        interruptions: Callable[[], None] = lambda: None,
    ) -> None:
        self.nodes = {node.get_name(): node for node in nodes}
        self.spinner = spinner
        self.ack_timeout_s = ack_timeout_s
        self.last = set(last)  # ended by ``close`` after the others (the recorder takes what they sent)
        #: Raises a held Ctrl-C between spin passes, where no callback is half done (_interrupts).
        self.interruptions = interruptions
        self._ended: dict[str, Ending] = {}
        self._complete: list[Any] = []  # nodes that finished their part: ``close`` waits for their readers

    def names(self) -> list[str]:
        """The nodes' names."""
        return list(self.nodes)

    def advance(self, timeout_s: float) -> None:
        """One spin pass (it waits at most until the next deadline or message); end finished nodes."""
        self.interruptions()
        self.spinner.spin_once()
        for name, node in self.nodes.items():
            if name not in self._ended and node.finished:
                self._end(name)

    def report(self) -> PlantReport | None:
        """In-process owners are watched through ``finished``; no report is needed."""
        return None

    def ended(self) -> list[Ending]:
        """Nodes that have ended."""
        return list(self._ended.values())

    def stop(self, names: Iterable[str]) -> None:
        """Handle what has arrived, then end the named nodes (what a signal does to run_node)."""
        pending = [n for n in names if n in self.nodes and n not in self._ended]
        if pending:
            self.spinner.drain_idle()
        for name in pending:
            self._end(name)

    def close(self) -> None:
        """End every node still running, ``last`` ones last; release the spinner (the owner destroys them).

        A run that did not end (Ctrl-C, a failure) stops at once: in memory a lockstep loop goes on by
        itself, so the other nodes handle nothing more; what they sent still reaches the ``last`` ones.
        """
        running = [name for name in self.nodes if name not in self._ended]
        senders = [name for name in running if name not in self.last]
        for name in senders:  # all ended before any is removed: what one sends as it ends stays in memory
            self._end(name)
        for name in senders:
            self.spinner.remove(self.nodes[name])
        if len(senders) < len(running):
            self.spinner.drain_idle()
            for name in running:
                if name in self.last:
                    self._end(name)
        deadline = time.monotonic() + READER_STALL_S  # one wait for all: a slow reader takes every topic
        for node in self._complete:
            node.wait_for_readers(max(0.0, deadline - time.monotonic()))
        self.spinner.shutdown()

    def _end(self, name: str) -> None:
        node = self.nodes[name]
        node.complete_pending()
        node.end_run()
        if node.finished and node.exit_code == 0:  # a slow reader's tail is waited for after the run
            self._complete.append(node)
        else:
            node.wait_for_acks(self.ack_timeout_s)
        self._ended[name] = Ending(name, node.exit_code, node.failure or "")


class Graph:
    """Participants made of several parts (e.g. a controller process and an in-process driver)."""

    def __init__(self, *parts: Participants) -> None:
        self.parts = parts

    def names(self) -> list[str]:
        """Every part's nodes."""
        return [name for part in self.parts for name in part.names()]

    def advance(self, timeout_s: float) -> None:
        """Let in-process parts spin; wait only when every part is a process."""
        local = [part for part in self.parts if not isinstance(part, ProcessNodes)]
        for part in local or self.parts[:1]:
            part.advance(timeout_s)

    def report(self) -> PlantReport | None:
        """The first report any part has."""
        return next((r for part in self.parts if (r := part.report()) is not None), None)

    def ended(self) -> list[Ending]:
        """Every part's ended nodes."""
        return [ending for part in self.parts for ending in part.ended()]

    def stop(self, names: Iterable[str]) -> None:
        """Stop the named nodes in whichever part holds them."""
        names = list(names)
        for part in self.parts:
            part.stop([n for n in names if n in part.names()])

    def close(self) -> None:
        """Close every part."""
        for part in self.parts:
            part.close()


def _wait(participants: Participants, names: Sequence[str], timeout_s: float) -> bool:
    """Advance until the named nodes have ended; False on timeout."""
    deadline = time.monotonic() + timeout_s
    while True:
        ended = {e.name for e in participants.ended()}
        if all(name in ended for name in names):
            return True
        if time.monotonic() >= deadline:
            return False
        participants.advance(POLL_S)


def _ending(participants: Participants, name: str) -> Ending | None:
    return next((e for e in participants.ended() if e.name == name), None)


def supervise(
    participants: Participants,
    roles: RunRoles,
    on_start: Callable[[], None] = lambda: None,
    owner_failure: Callable[[Ending | None], str] | None = None,
    while_running: Callable[[], None] = lambda: None,
    on_tail: Callable[[list[str]], None] = lambda names: None,
) -> str | None:
    """Run the state machine to the end; the reason the run failed, None when it ended cleanly.

    ``on_start`` is called once the owner reports "running" (t = 0), ``while_running`` at every poll
    after that until the owner is done (it must be quick: it delays the poll). The owner is done when it
    reports "ok" (before it waits for its readers' last acknowledgements and exits) or has ended with code 0.
    ``owner_failure`` words an owner that ended badly (default: its exit code and reason). ``on_tail``
    gets the owner and self-ending nodes still running TAIL_NOTICE_S after the end (a slow reader's tail).
    """

    def owner_failed(ending: Ending | None) -> str:
        if owner_failure is not None:
            return owner_failure(ending)
        if ending is None:
            return f"{roles.owner} did not exit within {EXIT_AFTER_RUN_S:g} s of the end of the run"
        return f"{roles.owner} failed: {ending.reason}"

    started = False
    while True:  # running
        report = participants.report()
        if report is not None and report.status == "running" and not started:
            started = True
            on_start()
        if report is not None and report.status == "ok":
            break
        early = None
        for ending in participants.ended():
            if ending.name == roles.owner:
                if ending.code != 0:
                    return owner_failed(ending)
                early = "owner done"
            elif not (ending.code == 0 and ending.name in (roles.recorder, *roles.self_ending)):
                return f"{ending.name} exited with code {ending.code} before the run ended: {ending.reason}"
        if early:
            break
        if roles.owner not in participants.names():
            return f"no {roles.owner} in the graph"
        if started:
            while_running()
        participants.advance(POLL_S)
    # finishing: the recorder never shuts down while a writer does
    recorder = roles.recorder if roles.recorder in participants.names() else None
    if recorder is not None and roles.lockstep and not _wait(participants, [recorder], RECORDER_FINISH_S):
        participants.stop([recorder])
    # the owner may still be shutting down meanwhile
    participants.stop([name for name in roles.sources if name not in roles.self_ending])
    deadline = time.monotonic() + EXIT_AFTER_RUN_S
    by_themselves = [name for name in roles.self_ending if name in participants.names()]
    if not _wait(participants, [roles.owner, *by_themselves], TAIL_NOTICE_S):
        ended = {e.name for e in participants.ended()}
        on_tail([name for name in (roles.owner, *by_themselves) if name not in ended])
    owner_ok = _wait(participants, [roles.owner], max(0.0, deadline - time.monotonic()))
    owner = _ending(participants, roles.owner)
    _wait(participants, by_themselves, max(0.0, deadline - time.monotonic()))
    participants.stop(by_themselves)  # a no-op for those that ended
    if recorder is not None:
        participants.stop([recorder])  # a no-op once it has ended
        ending = _ending(participants, recorder)
        if ending is not None and ending.code != 0:
            return f"{recorder} exited with code {ending.code}: {ending.reason}"
    if not owner_ok or owner is None or owner.code != 0:
        return owner_failed(owner)
    return None
