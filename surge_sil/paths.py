"""Output paths checked before any work: a run, campaign, tuning or save is refused up front, not after."""

from __future__ import annotations

import os
import re
import tempfile
from pathlib import Path

__all__ = ["PLAIN_NAME", "creation_refused", "name_refused", "new_file_refused"]

#: A name that becomes one path part (a controller label, a campaign entry): no separator, no dot-only name.
PLAIN_NAME = re.compile(r"^(?!\.{1,2}$)[A-Za-z0-9_.-]+$")


def creation_refused(directory: Path) -> str | None:
    """Why nothing can be created in ``directory`` (made first, with its parents); None when it can.

    Permissions alone do not tell (root passes every check, yet /proc refuses a new entry), so the check
    makes and removes an empty directory there.
    """
    try:
        directory.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        return f"{directory} is not a directory"
    except OSError as error:
        return f"cannot create the directory {error.filename or directory}: {error.strerror or error}"
    try:
        os.rmdir(tempfile.mkdtemp(dir=directory, prefix=".surge_sil-probe-"))
    except OSError as error:
        return f"cannot create anything in {directory}: {error.strerror or error}"
    return None


def new_file_refused(path: Path) -> str | None:
    """Why the file ``path`` could not be created in its directory, which must exist; None when it could."""
    parent = path.parent
    if not parent.is_dir():
        return f"{parent} {'is not a directory' if os.path.lexists(parent) else 'does not exist'}"
    return creation_refused(parent)


def name_refused(name: str, what: str) -> str | None:
    """Why ``name`` cannot be one directory name of an output (``PLAIN_NAME``); None when it can."""
    if PLAIN_NAME.match(name):
        return None
    return f"{what} {name!r}: use letters, digits, '_', '.', '-' only, not '.' or '..' (it names a directory)"
