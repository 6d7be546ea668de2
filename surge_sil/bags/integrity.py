"""What a bag can be trusted with: regular files only, bounded YAML, and a record of what was checked or lost.

Every byte the reader looks at comes through here first: ``open_regular`` refuses FIFOs, devices,
directories and symlink loops before a read can block; ``load_yaml`` refuses aliases (a 3 KB alias bomb
expands to gigabytes) and oversized documents. ``Integrity`` collects what the checks found — chunk CRCs
held, absent or failed, the data-section CRC, damaged records skipped, messages read against the counts
the bag declares — so the analyzer can say it in one line per finding and never stay silent.
"""

from __future__ import annotations

import os
import stat
from dataclasses import dataclass, field
from pathlib import Path
from typing import BinaryIO, Literal

import yaml

from surge_sil.bags.errors import NotABagError

__all__ = [
    "MAX_YAML_BYTES",
    "Damage",
    "DamagePolicy",
    "Integrity",
    "file_kind",
    "load_yaml",
    "open_regular",
    "read_regular",
]

#: metadata.yaml and the embedded rosbag2 metadata are a few KB; anything this large is not one.
MAX_YAML_BYTES = 4 * 2**20
MAX_YAML_DEPTH = 32  # metadata.yaml nests 5 levels deep

DamagePolicy = Literal["refuse", "skip"]


def file_kind(mode: int) -> str:
    """What a file that is not regular is (``mode``: its ``st_mode``), for a refusal."""
    for test, name in (
        (stat.S_ISDIR, "a directory"),
        (stat.S_ISFIFO, "a FIFO"),
        (stat.S_ISCHR, "a character device"),
        (stat.S_ISBLK, "a block device"),
        (stat.S_ISSOCK, "a socket"),
    ):
        if test(mode):
            return name
    return "not a regular file"


def open_regular(path: Path) -> tuple[BinaryIO, int]:
    """Open ``path`` for reading if it is a regular file (never blocks on a FIFO); returns (file, size)."""
    try:
        descriptor = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC)
    except OSError as error:
        raise NotABagError(f"{path}: cannot open: {error.strerror or error}") from None
    try:
        status = os.fstat(descriptor)
        if not stat.S_ISREG(status.st_mode):
            raise NotABagError(f"{path}: is {file_kind(status.st_mode)}, not a bag file")
        os.set_blocking(descriptor, True)
        return os.fdopen(descriptor, "rb"), status.st_size
    except BaseException:
        os.close(descriptor)
        raise


def read_regular(path: Path, limit: int) -> bytes:
    """The whole of a regular file of at most ``limit`` bytes (metadata.yaml)."""
    stream, size = open_regular(path)
    with stream:
        if size > limit:
            raise NotABagError(f"{path}: {size} bytes is too large for bag metadata (limit {limit})")
        try:
            return stream.read(limit + 1)[:limit]
        except OSError as error:
            raise NotABagError(f"{path}: cannot read: {error.strerror or error}") from None


_SAFE_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)  # libyaml when present: 30x faster
_OPEN = (yaml.SequenceStartEvent, yaml.MappingStartEvent)
_CLOSE = (yaml.SequenceEndEvent, yaml.MappingEndEvent)


def _check_events(text: str | bytes) -> None:
    """Refuse aliases and deep nesting from the event stream, before anything is constructed."""
    depth = 0
    for event in yaml.parse(text, Loader=_SAFE_LOADER):
        if isinstance(event, yaml.AliasEvent):
            raise yaml.YAMLError(f"alias '*{event.anchor}' refused (bag metadata never needs one)")
        if isinstance(event, _OPEN):
            depth += 1
            if depth > MAX_YAML_DEPTH:
                raise yaml.YAMLError(f"nested deeper than {MAX_YAML_DEPTH} levels: refused")
        elif isinstance(event, _CLOSE):
            depth -= 1


def load_yaml(text: str | bytes, source: str) -> object:
    """Parse bag metadata YAML safely and in bounded time/memory; ValueError names ``source`` and why."""
    if len(text) > MAX_YAML_BYTES:
        raise ValueError(f"{source}: {len(text)} bytes of YAML is too large for bag metadata")
    try:
        _check_events(text)  # without aliases the document's tree is never larger than its text
        return yaml.load(text, Loader=_SAFE_LOADER)  # noqa: S506 - a safe loader
    except (yaml.YAMLError, UnicodeDecodeError, RecursionError) as error:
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
