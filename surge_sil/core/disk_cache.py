"""The package's disk cache: small results that are costly at a node's start, kept for the next process.

Each kind of result (sampled systems, bag schemas) has a sub-directory named after its format, so a new
format never misreads an old file. An entry is one file: a JSON header line (at least the entry's key and
the SHA-256 of the body) and the body. A file that does not check out (another key, a bad checksum, not a
regular file, too large) is a miss; a directory that cannot be written only loses the speed-up. At most
``MAX_ENTRIES`` entries per kind: delete the directory to start afresh. ``$SURGE_SIL_CACHE_DIR`` moves it;
set empty, it is off.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from surge_sil.core.safe_yaml import read_regular

__all__ = ["CACHE_DIR_VARIABLE", "MAX_ENTRIES", "MAX_ENTRY_BYTES", "cache_dir", "read_entry", "write_entry"]

#: Where the cache lives (default: $XDG_CACHE_HOME/surge_sil, else ~/.cache/surge_sil); empty: no cache.
CACHE_DIR_VARIABLE = "SURGE_SIL_CACHE_DIR"
#: Entries one kind may hold; past this, new results are computed and not stored.
MAX_ENTRIES = 512
#: Every entry is a short header and a small body: anything larger is not one.
MAX_ENTRY_BYTES = 64 * 1024


def cache_dir(kind: str, env: Mapping[str, str] = os.environ) -> Path | None:
    """The directory of ``kind``'s entries that ``env`` names (None: switched off by an empty variable)."""
    chosen = env.get(CACHE_DIR_VARIABLE)
    if chosen is not None:
        return Path(chosen) / kind if chosen else None
    base = env.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "surge_sil" / kind


def read_entry(path: Path, key: str) -> tuple[dict[str, Any], bytes] | None:
    """The header and body of the entry at ``path`` if it is one stored under ``key`` intact, else None."""
    try:
        line, _, body = read_regular(path, MAX_ENTRY_BYTES).partition(b"\n")
        header = json.loads(line)
        if not isinstance(header, dict) or header.get("key") != key:
            return None
        if hashlib.sha256(body).hexdigest() != header.get("sha256"):
            return None
    except (OSError, ValueError):  # safe_yaml's refusals and json's are ValueErrors
        return None
    return header, body


def write_entry(path: Path, key: str, body: bytes, header: Mapping[str, Any] | None = None) -> None:
    """Store ``body`` under ``key`` at ``path``, atomically (a reader sees a whole file or none)."""
    data = json.dumps({**(header or {}), "key": key, "sha256": hashlib.sha256(body).hexdigest()}).encode()
    if len(data) + 1 + len(body) > MAX_ENTRY_BYTES:  # it could never be read back
        return
    scratch = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        path.parent.mkdir(mode=0o700, parents=True, exist_ok=True)
        with os.scandir(path.parent) as entries:
            if sum(1 for _ in entries) >= MAX_ENTRIES:
                return
        scratch.write_bytes(data + b"\n" + body)
        os.replace(scratch, path)
    except OSError:
        with contextlib.suppress(OSError):  # e.g. a file where the directory should be
            scratch.unlink(missing_ok=True)
