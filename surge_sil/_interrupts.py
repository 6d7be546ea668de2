"""Ctrl-C held back while something must finish (a bag finalised, a run's nodes stopped), then raised."""

from __future__ import annotations

import signal
import sys
import threading
from collections.abc import Iterator
from contextlib import contextmanager

__all__ = ["HeldInterrupts", "held_interrupts", "interrupts_deferred", "later_interrupts_held"]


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

    Only where SIGINT raises KeyboardInterrupt (a command's or a composed run's process, also under
    ``later_interrupts_held`` before its first Ctrl-C); a node's StopRequests only counts and is left as it
    is, a holder already set holds on, and off the main thread no handler can be set anyway: there the
    block runs as it is.
    """
    held = HeldInterrupts()
    previous = signal.getsignal(signal.SIGINT) if _on_main_thread() else None
    if previous is not signal.default_int_handler and previous not in _RAISING:
        yield held
        return
    signal.signal(signal.SIGINT, _holder(held, notice))
    try:
        yield held
    finally:
        signal.signal(signal.SIGINT, previous)


@contextmanager
def later_interrupts_held(notice: str = "") -> Iterator[None]:
    """The first Ctrl-C raises KeyboardInterrupt; the ones after it only count while that unwinds the block.

    Its handler holds them from the moment it raises, so no window is left before a ``finally`` (a stop
    that must finish) can install a holder of its own; ``notice`` says why, once. Held Ctrl-Cs are dropped
    at the end: the first one's KeyboardInterrupt is already on its way.
    """
    if not _on_main_thread() or signal.getsignal(signal.SIGINT) is not signal.default_int_handler:
        yield
        return
    held = HeldInterrupts()

    def first(signum: int, frame: object) -> None:
        signal.signal(signal.SIGINT, _holder(held, notice))
        raise KeyboardInterrupt

    _RAISING.add(first)
    signal.signal(signal.SIGINT, first)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, signal.default_int_handler)
        _RAISING.discard(first)


#: The SIGINT handlers of ``later_interrupts_held`` that still raise: a holder may stand in for them.
_RAISING: set[object] = set()


def _on_main_thread() -> bool:
    return threading.current_thread() is threading.main_thread()


def _holder(held: HeldInterrupts, notice: str) -> object:
    """A SIGINT handler that counts into ``held`` (printing ``notice`` at the first)."""

    def hold(signum: int, frame: object) -> None:
        if notice and not held.count:
            print(notice, file=sys.stderr, flush=True)
        held.count += 1

    return hold


@contextmanager
def interrupts_deferred(notice: str = "") -> Iterator[None]:
    """Hold a Ctrl-C back while the block runs, then raise its KeyboardInterrupt; ``notice`` says why."""
    with held_interrupts(notice) as held:
        yield
    held.raise_if_held()
