"""Ctrl-C held back while something must finish (a bag finalised, a run's nodes stopped), then raised."""

from __future__ import annotations

import signal
import sys
import threading
from collections.abc import Iterator
from contextlib import contextmanager

__all__ = ["interrupts_deferred"]


@contextmanager
def interrupts_deferred(notice: str = "") -> Iterator[None]:
    """Hold a Ctrl-C back while the block runs, then raise its KeyboardInterrupt; ``notice`` says why.

    Only where SIGINT raises KeyboardInterrupt (a command's or a composed run's process); a node's
    StopRequests only counts and is left as it is, and off the main thread no handler can be set anyway.
    """
    if (
        threading.current_thread() is not threading.main_thread()
        or signal.getsignal(signal.SIGINT) is not signal.default_int_handler
    ):
        yield
        return
    held: list[int] = []

    def hold(signum: int, frame: object) -> None:
        if notice and not held:
            print(notice, file=sys.stderr, flush=True)
        held.append(signum)

    signal.signal(signal.SIGINT, hold)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, signal.default_int_handler)
    if held:
        raise KeyboardInterrupt
