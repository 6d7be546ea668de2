"""What a bag can be trusted with: regular files only, bounded YAML, and a record of what was checked or lost.

Every byte the reader looks at comes through here first: ``open_regular`` refuses FIFOs, devices,
directories and symlink loops before a read can block; ``load_yaml`` refuses aliases (a 3 KB alias bomb
expands to gigabytes) and oversized documents (both from ``surge_sil.core.safe_yaml``, the bounds every
YAML file of the package shares). ``Integrity`` collects what the checks found — chunk CRCs held, absent
or failed, the data-section CRC, damaged records skipped, messages read against the counts the bag
declares — so the analyzer can say it in one line per finding and never stay silent.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import BinaryIO, Literal

import yaml

from surge_sil.bags.errors import NotABagError
from surge_sil.core import safe_yaml
from surge_sil.core.safe_yaml import MAX_YAML_BYTES, FileTooLargeError, NotRegularFileError

__all__ = [
    "MAX_YAML_BYTES",
    "Damage",
    "DamagePolicy",
    "Integrity",
    "load_yaml",
    "open_regular",
    "read_regular",
]

DamagePolicy = Literal["refuse", "skip"]


def open_regular(path: Path) -> tuple[BinaryIO, int]:
    """Open ``path`` for reading if it is a regular file (never blocks on a FIFO); returns (file, size)."""
    try:
        return safe_yaml.open_regular(path)
    except NotRegularFileError as error:
        raise NotABagError(f"{path}: is {error.kind}, not a bag file") from None
    except OSError as error:
        raise NotABagError(f"{path}: cannot open: {error.strerror or error}") from None


def read_regular(path: Path, limit: int) -> bytes:
    """The whole of a regular file of at most ``limit`` bytes (metadata.yaml)."""
    try:
        return safe_yaml.read_regular(path, limit)
    except NotRegularFileError as error:
        raise NotABagError(f"{path}: is {error.kind}, not a bag file") from None
    except FileTooLargeError as error:
        too_large = f"{error.size} bytes is too large for bag metadata (limit {limit})"
        raise NotABagError(f"{path}: {too_large}") from None
    except OSError as error:
        raise NotABagError(f"{path}: cannot read: {error.strerror or error}") from None


def load_yaml(text: str | bytes, source: str) -> object:
    """Parse bag metadata YAML safely and in bounded time/memory; ValueError names ``source`` and why."""
    try:
        return safe_yaml.load_yaml(text)
    except yaml.YAMLError as error:
        first = str(error).splitlines()[0] if str(error) else type(error).__name__
        raise ValueError(f"{source}: unreadable YAML: {first}") from None


@dataclass
class Damage:
    """One damaged stretch of a bag: where, what, and the messages per topic it held (when indexed)."""

    offset: int
    what: str
    lost: dict[str, int] = field(default_factory=dict)

    def describe(self, path: Path) -> str:
        """One line for the user."""
        held = ", ".join(f"{count} on {topic}" for topic, count in self.lost.items())
        return f"{path}: offset {self.offset}: {self.what}" + (f"; it held {held} messages" if held else "")


@dataclass
class Integrity:
    """What the reader checked in one bag and what it found."""

    chunks: int = 0
    chunks_crc_checked: int = 0
    data_crc: Literal["ok", "absent", "failed", "not reached"] = "not reached"
    damage: list[Damage] = field(default_factory=list)
    declared: dict[str, int] = field(default_factory=dict)
    read: dict[str, int] = field(default_factory=dict)
    dropped_messages: dict[str, int] = field(default_factory=dict)

    def shortfalls(self) -> dict[str, tuple[int, int]]:
        """Topic -> (messages read, messages declared) wherever the two differ."""
        return {
            topic: (count, self.declared[topic])
            for topic, count in self.read.items()
            if topic in self.declared and count != self.declared[topic]
        }

    def summary(self) -> str:
        """One line: what was verified (for the report and the notes)."""
        if not self.chunks:
            crc = "no chunks"
        elif self.chunks_crc_checked == self.chunks:
            crc = f"all {self.chunks} chunk CRCs hold"
        elif self.chunks_crc_checked == 0:
            crc = f"no chunk CRCs written ({self.chunks} chunks; damage inside them is undetectable)"
        else:
            crc = f"{self.chunks_crc_checked} of {self.chunks} chunk CRCs checked and held"
        return f"{crc}; data-section CRC {self.data_crc}; {len(self.damage)} damaged region(s)"
