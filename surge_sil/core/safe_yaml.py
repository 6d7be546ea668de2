"""Untrusted YAML in bounded time and memory: regular files only, a size cap, no aliases, a depth limit.

The one home of these bounds for every YAML the package reads: parameter and campaign files
(``core.config``) and bag metadata (``bags.integrity``). ``open_regular`` refuses FIFOs, devices and
directories before a read can block; ``load_yaml`` refuses aliases (a 1 KB alias bomb expands to
gigabytes once built; rcl's parameter-file parser refuses aliases too) and deep nesting from the libyaml
event stream, before anything is constructed. Without aliases a document's tree is never larger than its
text, so the size cap bounds everything after it.
"""

from __future__ import annotations

import os
import stat
from pathlib import Path
from typing import Any, BinaryIO

import yaml

__all__ = [
    "MAX_YAML_BYTES",
    "MAX_YAML_DEPTH",
    "FileTooLargeError",
    "NotRegularFileError",
    "decode_text",
    "load_yaml",
    "open_regular",
    "read_regular",
]

#: The package's parameter files and bag metadata are a few KB; anything this large is not one of them.
MAX_YAML_BYTES = 4 * 2**20
MAX_YAML_DEPTH = 32  # parameter files nest 6 levels (/**.ros__parameters.scenarios.X.wave.K), metadata.yaml 5

_SAFE_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)  # libyaml when present: 10-30x faster
_OPEN = (yaml.SequenceStartEvent, yaml.MappingStartEvent)
_CLOSE = (yaml.SequenceEndEvent, yaml.MappingEndEvent)


class NotRegularFileError(ValueError):
    """A FIFO, device, directory or socket: reading it could block or never end."""

    def __init__(self, kind: str) -> None:
        super().__init__(f"is {kind}, not a regular file")
        self.kind = kind


class FileTooLargeError(ValueError):
    """A file larger than the caller's limit (refused from its size, before it is read)."""

    def __init__(self, size: int, limit: int) -> None:
        super().__init__(f"{size} bytes is too large (limit {limit})")
        self.size = size
        self.limit = limit


def _kind(mode: int) -> str:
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


def open_regular(path: Path | str) -> tuple[BinaryIO, int]:
    """Open ``path`` for reading if it is a regular file (never blocks on a FIFO); returns (file, size).

    Raises OSError when it cannot be opened, NotRegularFileError when it is not a regular file.
    """
    descriptor = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC)
    try:
        status = os.fstat(descriptor)
        if not stat.S_ISREG(status.st_mode):
            raise NotRegularFileError(_kind(status.st_mode))
        os.set_blocking(descriptor, True)
        return os.fdopen(descriptor, "rb"), status.st_size
    except BaseException:
        os.close(descriptor)
        raise


def read_regular(path: Path | str, limit: int = MAX_YAML_BYTES) -> bytes:
    """The whole of a regular file of at most ``limit`` bytes.

    Raises OSError, NotRegularFileError (a FIFO, a device) or FileTooLargeError, all before reading a byte.
    """
    stream, size = open_regular(path)
    with stream:
        if size > limit:
            raise FileTooLargeError(size, limit)
        return stream.read(limit + 1)[:limit]  # a file that grew since fstat is cut at the limit


def _check_events(text: str) -> None:
    """Refuse aliases and deep nesting from the event stream, before anything is constructed."""
    depth = 0
    for event in yaml.parse(text, Loader=_SAFE_LOADER):
        if isinstance(event, yaml.AliasEvent):
            raise yaml.YAMLError(f"alias '*{event.anchor}' refused: YAML aliases are not supported")
        if isinstance(event, _OPEN):
            depth += 1
            if depth > MAX_YAML_DEPTH:
                raise yaml.YAMLError(f"nested deeper than {MAX_YAML_DEPTH} levels: refused")
        elif isinstance(event, _CLOSE):
            depth -= 1


def decode_text(data: bytes) -> str:
    """``data`` as UTF-8 text (what YAML and ROS 2 parameter files are); a YAMLError saying where not."""
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as error:
        raise yaml.YAMLError(f"not UTF-8 text: {error.reason} at byte {error.start}") from None


def load_yaml(text: str | bytes) -> Any:
    """``yaml.safe_load`` in bounded time and memory (UTF-8 bytes or text); every refusal is a YAMLError."""
    if len(text) > MAX_YAML_BYTES:
        raise yaml.YAMLError(f"{len(text)} bytes of YAML is too large (limit {MAX_YAML_BYTES})")
    text = decode_text(text) if isinstance(text, bytes) else text
    try:
        _check_events(text)
        return yaml.load(text, Loader=_SAFE_LOADER)  # noqa: S506 - a safe loader
    except ValueError as error:  # an integer of more than sys.get_int_max_str_digits() digits
        raise yaml.YAMLError(str(error).splitlines()[0]) from None
