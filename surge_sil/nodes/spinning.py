"""Spinning and stopping: a raw-message spin loop over one rcl wait set, and SIGINT/SIGTERM as requests.

The loop takes serialized messages straight from the wait set (surge_sil.nodes._rclpy_compat) instead of
going through an executor per message; services and parameter events still go through an rclpy executor
on a slow path. ``init_ros`` turns rclpy's own signal handling off so a signal ends the loop, not a DDS call.
"""

from __future__ import annotations

import atexit
import faulthandler
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from types import FrameType
from typing import Any, NoReturn

import rclpy
from rclpy.executors import SingleThreadedExecutor, TimeoutException
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from surge_sil.errors import ExitCode, SurgeSilError
from surge_sil.interface import NS_PER_S
from surge_sil.nodes._rclpy_compat import new_wait_set, raw_take, rcl_error, rcl_message
from surge_sil.nodes.intra_process import LocalRoutes

__all__ = [
    "FULL_POLL_NS",
    "SLOW_POLL_NS",
    "STOP_WATCHDOG_S",
    "TEARDOWN_TIMEOUT_S",
    "WAIT_LIMIT_NS",
    "RosArgumentsError",
    "Spinner",
    "StopRequests",
    "arm_stop_watchdog",
    "exit_process",
    "init_ros",
    "stop_requests",
    "tear_down",
]

#: How often the slow path looks for a service request (parameters, lifecycle, arming): a request waits
#: at most this long [ns].
SLOW_POLL_NS = 50_000_000
#: How often the slow path runs the executor even when no request is waiting (waitables such as QoS
#: events) [ns]. A pass costs ~0.5-0.6 ms of CPU in a loop node, which paid one every 50 ms.
FULL_POLL_NS = 1_000_000_000
#: The longest single wait [ns]: a signal's Python handler runs only once the wait returns, so a stop
#: request (SIGINT/SIGTERM) is acted on within this (the end of every run waits for its sources to stop).
WAIT_LIMIT_NS = 10_000_000
#: A drain with a budget looks at the time after this many in-process deliveries (composed nodes).
IN_PROCESS_CHECK_EVERY = 64
#: Longest a node may take from the end of its run (or a stop request) to its exit [s]; past it, every
#: thread's stack goes to stderr and the process exits 1 instead of hanging (CI once: a node alive 30 s
#: after SIGINT, with nothing in its log).
STOP_WATCHDOG_S = 10.0
#: Longest a node's DDS teardown (destroying it deletes its participant) may take once its run is over;
#: past it the process exits without it (a launch once saw a complete run's sensor hang there > 10 s
#: beside an outside reader, and the stop watchdog ended it with 1).
TEARDOWN_TIMEOUT_S = 4.0


class RosArgumentsError(SurgeSilError):
    """rcl refused the command line's ROS arguments (``--ros-args``)."""

    exit_code = ExitCode.USAGE


class StopRequests:
    """Counts SIGINT/SIGTERM so spin loops end cleanly instead of dying inside DDS calls."""

    def __init__(self) -> None:
        self.count = 0
        self._raising = False

    def __call__(self, signum: int, frame: FrameType | None) -> None:
        """Signal handler: count the request; the spin loop acts on it within WAIT_LIMIT_NS."""
        self.count += 1
        if self._raising:
            raise KeyboardInterrupt

    @contextmanager
    def interrupting(self) -> Iterator[None]:
        """While the block runs, a request raises KeyboardInterrupt at once (one made before: on entry).

        For a node being built (seconds of imports and design under load): it still ends within 2 s.
        """
        self._raising = True
        try:
            if self.count:
                raise KeyboardInterrupt
            yield
        finally:
            self._raising = False

    def install(self) -> StopRequests:
        """Handle SIGINT and SIGTERM in Python (rclpy's own handlers are disabled by ``init_ros``)."""
        signal.signal(signal.SIGINT, self)
        signal.signal(signal.SIGTERM, self)
        return self


class Spinner:
    """Runs the nodes' subscription callbacks straight from one rcl wait set (no executor per message).

    Subscriptions are drained in a loop (take until nothing is left, on every node) before each wait, so
    a message published by one callback is handled in the same pass in a composed process. Services and
    waitables (parameter services, QoS events) go through a SingleThreadedExecutor on the same nodes,
    off the wait set (each wake-up is cheaper): one wait every SLOW_POLL_NS watches the services too
    and runs the executor if it finds a request (one is answered within ~50 ms); every FULL_POLL_NS the
    executor runs anyway; so do a node's ``slow_subscriptions`` (rare words the loop need not look for
    every pass; the node may take them itself). Nodes that define ``deadline_ns() -> int | None``
    (monotonic) get ``on_deadline(now_ns)`` when it is due; that is how timeouts, pacing and the
    real-time plant clock work without rclpy timers. The list of subscriptions is re-read after
    deadlines and executor passes (where nodes create them), not on every message. With
    ``intra_process`` (composed nodes) messages between the nodes are handed over in memory
    (surge_sil.nodes.intra_process); a drain then stops after WAIT_LIMIT_NS so the rest still gets its turn.
    """

    def __init__(
        self,
        nodes: Sequence[Node],
        stops: StopRequests | None = None,
        *,
        batch_s: float = 0.0,
        intra_process: bool = False,
    ) -> None:
        self.nodes = list(nodes)
        self.stops = stops
        # composed nodes: a message between two of them is handed over in memory (nodes.intra_process)
        self.routes = LocalRoutes() if intra_process else None
        # > 0: sleep this long after each drain so messages arrive in batches (one wake-up per batch, not per
        # message); for a consumer off the critical path such as the recorder, never for the loop's nodes.
        self.batch_ns = int(batch_s * NS_PER_S)
        self.context = self.nodes[0].context
        self.executor = SingleThreadedExecutor(context=self.context)
        for node in self.nodes:
            self.executor.add_node(node)
        self._subscriptions: list[tuple[Any, Callable[[], Any], Callable[[Any], None]]] = []
        self._signature: tuple[int, ...] | None = None
        self._wait_set: Any = None
        self._services: list[Any] = []
        self._stale = True
        self._next_slow = 0
        self._next_full = 0
        self._look = False  # the next wait also watches the services
        self._request_waiting = False
        self.unfinished = False  # the last drain ran out of its budget with messages still waiting

    def _refresh(self) -> None:
        self._stale = False
        subscriptions = [
            s
            for node in self.nodes
            for s in node.subscriptions
            if s not in getattr(node, "slow_subscriptions", ())
        ]
        services = [s for node in self.nodes for s in node.services]
        publishers = [p for node in self.nodes for p in node.publishers] if self.routes is not None else []
        signature = tuple(id(s) for s in (*subscriptions, *services, *publishers))
        if signature == self._signature:
            return
        self._signature = signature
        self._subscriptions = [(s.handle, raw_take(s), s.callback) for s in subscriptions]
        if self.routes is not None:
            self.routes.route(publishers, subscriptions)
        self._services = services
        self._wait_set = new_wait_set(len(subscriptions), self.context, services=len(services))

    def drain(self, budget_ns: int | None = None) -> int:
        """Take and handle every message waiting on any subscription until none is left; returns the count.

        With ``budget_ns`` it returns once that long has passed with messages still waiting (``unfinished``):
        composed nodes handing messages over in memory would otherwise run a whole lockstep run in one call.
        """
        taken = 0
        progress = True
        end = time.monotonic_ns() + budget_ns if budget_ns is not None else None
        pending = self.routes.pending if self.routes is not None else ()
        self.unfinished = False
        while progress:
            progress = False
            for _, take, callback in self._subscriptions:
                info = take()
                while info is not None:
                    callback(info[0])
                    taken += 1
                    progress = True
                    info = take()
            while pending:  # in-process deliveries, in publish order (their callbacks add more)
                _, callback, payload = pending.popleft()
                callback(payload)
                taken += 1
                progress = True
                if not taken % IN_PROCESS_CHECK_EVERY and end is not None and time.monotonic_ns() >= end:
                    break
            if progress and end is not None and time.monotonic_ns() >= end:
                self.unfinished = True
                break
        return taken

    def _slow_path(self, rounds: int) -> None:
        for _ in range(rounds):
            try:
                handler, _, _ = self.executor.wait_for_ready_callbacks(timeout_sec=0.0)
            except TimeoutException:
                return
            handler()
            if handler.exception() is not None:
                raise handler.exception()
            if self.routes is not None:  # e.g. a lifecycle transition that created subscriptions
                self._refresh()

    def _deadlines(self, now: int) -> int:
        """Fire due node deadlines; return the earliest pending one."""
        earliest = now + SLOW_POLL_NS
        for node in self.nodes:
            deadline_of = getattr(node, "deadline_ns", None)
            if deadline_of is None:
                continue
            deadline = deadline_of()
            if deadline is not None and deadline <= now:
                node.on_deadline(now)
                self._stale = True
                if self.routes is not None:  # a subscription it created is routed before anyone publishes
                    self._refresh()
                deadline = deadline_of()
            if deadline is not None:
                earliest = min(earliest, deadline)
        return earliest

    def spin_once(self) -> None:
        """One pass: drain messages, fire deadlines, poll services, then wait for the next message."""
        if self._stale:
            self._refresh()
        self.drain(WAIT_LIMIT_NS)
        now = time.monotonic_ns()
        earliest = self._deadlines(now)
        if now >= self._next_slow:
            self._look = True
            self._next_slow = now + SLOW_POLL_NS
            if self.routes is not None:  # a reader outside the process (or gone) changes a route's way
                self.routes.recount()
        if self._request_waiting or now >= self._next_full:
            self._request_waiting = False
            self._slow_path(rounds=8)
            self._next_full = now + FULL_POLL_NS
            self._stale = True  # a service callback may have created subscriptions
        if self._stale or (self.routes is not None and self.routes.pending):
            self._refresh()
            self.drain(WAIT_LIMIT_NS)
        if self.batch_ns:
            time.sleep(self.batch_ns / NS_PER_S)
            self.drain(WAIT_LIMIT_NS)
        if self.unfinished:  # messages are waiting: no wait, only the look for services when it is due
            if self._look:
                self._wait(0)
            return
        now = time.monotonic_ns()
        timeout = min(earliest, self._next_slow, self._next_full, now + WAIT_LIMIT_NS) - now
        if timeout > 0:
            self._wait(timeout)

    def _wait(self, timeout_ns: int) -> None:
        """Wait up to ``timeout_ns`` for a message; when a look is due, for a service request as well.

        Watching the services in one wait per SLOW_POLL_NS costs a few µs where a wait of their own (even
        with no timeout) costs ~0.1 ms; a request found there runs the executor on the next pass.
        """
        look = self._look and bool(self._services)
        if not self._subscriptions and not look:  # rcl refuses to wait on an empty wait set
            time.sleep(timeout_ns / NS_PER_S)
            return
        wait_set = self._wait_set
        wait_set.clear_entities()
        for handle, _, _ in self._subscriptions:
            wait_set.add_subscription(handle)
        if look:
            for service in self._services:
                wait_set.add_service(service.handle)
        wait_set.wait(timeout_ns)
        if look:
            self._look = False
            self._request_waiting = bool(wait_set.get_ready_entities("service"))

    def spin_until(self, done: Callable[[], bool]) -> bool:
        """Spin until ``done()`` or a stop request; True when ``done()`` ended it."""
        while not done():
            if self.stops is not None and self.stops.count:
                return False
            self.spin_once()
        return True

    def drain_idle(self, quiet_s: float = 0.05, limit_s: float = 2.0) -> None:
        """Keep handling messages until none has arrived for ``quiet_s`` (at most ``limit_s``)."""
        end = time.monotonic() + limit_s
        last = time.monotonic()
        while time.monotonic() < end and time.monotonic() - last < quiet_s:
            if self._stale:
                self._refresh()
            if self.drain(max(0, int((end - time.monotonic()) * NS_PER_S))):
                last = time.monotonic()
                continue
            if not self._subscriptions:
                return
            wait_set = self._wait_set
            wait_set.clear_entities()
            for handle, _, _ in self._subscriptions:
                wait_set.add_subscription(handle)
            wait_set.wait(int(quiet_s * NS_PER_S / 4))

    def remove(self, node: Node) -> None:
        """Spin ``node`` no more (its owner destroys it): nothing pending or new reaches its callbacks."""
        self.nodes.remove(node)
        self.executor.remove_node(node)
        self._refresh()

    def shutdown(self) -> None:
        """Release the executor and the in-process routes (the nodes stay for their owner to destroy)."""
        if self.routes is not None:
            self.routes.clear()
        self.executor.shutdown(timeout_sec=0.0)


@contextmanager
def stop_requests() -> Iterator[StopRequests]:
    """SIGINT/SIGTERM counted while the block runs (a playback); the old handlers come back after."""
    previous = {signum: signal.getsignal(signum) for signum in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield StopRequests().install()
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)


def init_ros(args: Sequence[str] | None = None) -> StopRequests:
    """rclpy.init with our own SIGINT/SIGTERM handling (the spin loop stops; the node shuts down cleanly)."""
    stops = StopRequests().install()
    try:
        arguments = list(args) if args is not None else None
        rclpy.init(args=arguments, signal_handler_options=SignalHandlerOptions.NO)
    except rcl_error() as error:  # e.g. an unreadable --params-file: one line, not a traceback
        raise RosArgumentsError(f"ROS arguments: {rcl_message(error)}") from None
    return stops


def arm_stop_watchdog(timeout_s: float = STOP_WATCHDOG_S) -> None:
    """From now on, a process still alive ``timeout_s`` later dumps every thread's stack and exits 1.

    faulthandler's timer is a C thread: it fires even when the main thread is stuck in a DDS call.
    """
    faulthandler.dump_traceback_later(timeout_s, exit=True)


def tear_down(node: Node, timeout_s: float = TEARDOWN_TIMEOUT_S) -> bool:
    """Destroy ``node`` and shut rclpy down, waiting at most ``timeout_s``; False when DDS did not finish.

    The teardown runs on a thread of its own so that a participant deletion stuck in Fast DDS cannot hold a
    finished node past its exit (``exit_process`` then ends the process; its /dev/shm segment may stay).
    An exception of the teardown is raised here.
    """
    logger = node.get_logger()
    failure: list[BaseException] = []

    def destroy() -> None:
        try:
            node.destroy_node()
            rclpy.try_shutdown()
        except BaseException as error:  # noqa: BLE001 - handed to the caller's thread
            failure.append(error)

    thread = threading.Thread(target=destroy, name="teardown", daemon=True)
    thread.start()
    thread.join(timeout_s)
    if thread.is_alive():
        logger.warning(
            f"destroying the node's DDS participant did not finish in {timeout_s:g} s; exiting without it "
            "(what the run published was already acknowledged or given up on)"
        )
        return False
    if failure:
        raise failure[0]
    return True


def exit_process(code: int) -> NoReturn:
    """End a node's process after its clean shutdown: atexit handlers, a flush, no interpreter teardown.

    By then the node and its DDS participant are destroyed (its /dev/shm segments are gone) and ROS
    logging is finalised, so nothing is left to release; Python's teardown of numpy, scipy and rclpy would
    still cost ~0.15 s of CPU per node, and a run's nodes all exit at its end on a 2-core machine.
    """
    atexit._run_exitfuncs()  # what a normal exit runs first (e.g. coverage's data file, logging.shutdown)
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)
