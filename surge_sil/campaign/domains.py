"""ROS domain claims: every run of a campaign gets a ROS_DOMAIN_ID no other claimant on this machine holds.

A claim is an advisory ``flock`` on ``$TMPDIR/surge_sil-<uid>-domains/domain<N>.lock`` (the same scheme as
graph/placement.py's CPU claims): the kernel drops it when the holder's process ends, however it ends, so
a killed campaign never leaves a domain taken. ``flock`` locks belong to one open file, so two threads of
one process that each open the file exclude each other too. Two campaigns, or a campaign and a test using
``surge_sil.testing``, that claim from overlapping ranges therefore never share a domain.
"""

from __future__ import annotations

import fcntl
import os
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO

from surge_sil.core.errors import SurgeSilError

__all__ = [
    "DEFAULT_DOMAINS",
    "DOMAINS_VARIABLE",
    "DomainClaim",
    "DomainRange",
    "claim_domain",
    "domain_lock_directory",
    "parse_domains",
]

#: Default range: inside the 0-101 that is safe on Linux for every participant count (higher domains can
#: reach the ephemeral port range), and clear of the test suite's default 10-39.
DEFAULT_DOMAINS = (40, 99)
#: Environment variable that replaces the default range (``--domains`` still wins).
DOMAINS_VARIABLE = "SURGE_SIL_CAMPAIGN_DOMAINS"
#: Largest ROS_DOMAIN_ID Fast DDS maps to valid ports.
MAX_DOMAIN = 232
POLL_S = 0.2


class DomainError(SurgeSilError):
    """A bad domain range, or no domain of it became free in time."""


@dataclass(frozen=True)
class DomainRange:
    """Inclusive range of ROS domain ids a campaign may claim from."""

    low: int
    high: int

    def __iter__(self):
        return iter(range(self.low, self.high + 1))

    def __len__(self) -> int:
        return self.high - self.low + 1

    def __str__(self) -> str:
        return f"{self.low}-{self.high}"


def parse_domains(text: str | None) -> DomainRange:
    """``LO-HI`` or ``N``; None: $SURGE_SIL_CAMPAIGN_DOMAINS, else the default 40-99."""
    if text is None:
        text = os.environ.get(DOMAINS_VARIABLE) or f"{DEFAULT_DOMAINS[0]}-{DEFAULT_DOMAINS[1]}"
    low_text, _, high_text = text.strip().partition("-")
    try:
        low, high = int(low_text), int(high_text or low_text)
    except ValueError:
        raise DomainError(f"domains must be LO-HI or N (e.g. 40-99), got '{text}'") from None
    if not 0 <= low <= high <= MAX_DOMAIN:
        raise DomainError(f"domains must satisfy 0 <= LO <= HI <= {MAX_DOMAIN}, got '{text}'")
    return DomainRange(low, high)


def domain_lock_directory() -> Path:
    """Where this user's claims live (one lock file per domain id)."""
    return Path(tempfile.gettempdir()) / f"surge_sil-{os.getuid()}-domains"


@dataclass
class DomainClaim:
    """A claimed domain id, held until ``release`` (or until this process ends)."""

    domain: int
    lock: IO[bytes] = field(repr=False)

    def release(self) -> None:
        """Give the domain back."""
        self.lock.close()

    def __enter__(self) -> DomainClaim:
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()


def try_claim(domains: DomainRange, directory: Path | None = None) -> DomainClaim | None:
    """Claim the lowest free domain of the range now; None if every one is held."""
    directory = directory or domain_lock_directory()
    directory.mkdir(mode=0o700, parents=True, exist_ok=True)
    for domain in domains:
        lock = (directory / f"domain{domain}.lock").open("ab")
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            lock.close()
            continue
        return DomainClaim(domain, lock)
    return None


def claim_domain(
    domains: DomainRange,
    *,
    timeout_s: float = 600.0,
    stop: threading.Event | None = None,
    directory: Path | None = None,
) -> DomainClaim | None:
    """Wait until a domain of the range is free and claim it; None if ``stop`` was set meanwhile."""
    deadline = time.monotonic() + timeout_s
    while True:
        claim = try_claim(domains, directory)
        if claim is not None:
            return claim
        if stop is not None and stop.is_set():
            return None
        if time.monotonic() > deadline:
            raise DomainError(
                f"no ROS domain of {domains} became free within {timeout_s:g} s "
                f"(held by other campaigns or tests of this user; see {directory or domain_lock_directory()})"
            )
        time.sleep(POLL_S)
