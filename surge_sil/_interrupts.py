"""Ctrl-C held back while something must finish (a bag finalised, a run's nodes stopped), then raised."""

from __future__ import annotations

import signal
import sys
import threading
from collections.abc import Iterator
from contextlib import contextmanager

__all__ = ["HeldInterrupts", "held_interrupts", "interrupts_deferred"]


class HeldInterrupts:
    """Ctrl-Cs recorded instead of raised, for the caller to raise where nothing is half done."""

    def __init__(self) -> None:
        self.count = 0

    def raise_if_held(self) -> None:
        """Raise a Ctrl-C held so far as KeyboardInterrupt (once)."""
        if self.count:
            self.count = 0
            raise KeyboardInterrupt


@contextmanager
def held_interrupts(notice: str = "") -> Iterator[HeldInterrupts]:
    """While the block runs a Ctrl-C only counts (``notice`` says why, once); nothing is raised for it.

    Only where SIGINT raises KeyboardInterrupt (a command's or a composed run's process); a node's
    StopRequests only counts and is left as it is, and off the main thread no handler can be set anyway:
    there the block runs as it is.
    """
    held = HeldInterrupts()
    if (
        threading.current_thread() is not threading.main_thread()
        or signal.getsignal(signal.SIGINT) is not signal.default_int_handler
    ):
        yield held
        return

    def hold(signum: int, frame: object) -> None:
        if notice and not held.count:
            print(notice, file=sys.stderr, flush=True)
        held.count += 1

    signal.signal(signal.SIGINT, hold)
    try:
        yield held
    finally:
        signal.signal(signal.SIGINT, signal.default_int_handler)


@contextmanager
def interrupts_deferred(notice: str = "") -> Iterator[None]:
    """Hold a Ctrl-C back while the block runs, then raise its KeyboardInterrupt; ``notice`` says why."""
    with held_interrupts(notice) as held:
        yield
    held.raise_if_held()
