"""Output files of ``analyze`` (--plots DIR, --report FILE): checked before any work, written atomically.

Every problem with an output path is one line naming it: a directory where a file goes, a file where a
directory goes (or above one), two outputs on one path, an existing output without --force. A file is
written to a temporary name beside it and renamed over the target, so a symlink (dangling or not) is
replaced, never written through, and a failed write leaves nothing half-written behind.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Sequence
from pathlib import Path

from surge_sil.core.errors import SurgeSilError
from surge_sil.errors import ExitCode, OutputExistsError
from surge_sil.paths import creation_refused

__all__ = ["OutputExistsError", "OutputPathError", "check_outputs", "write_atomic"]


class OutputPathError(SurgeSilError):
    """An output path that cannot be written as asked (a directory, under a file, two outputs on one path)."""

    exit_code = ExitCode.USAGE


def _require_directory_possible(path: Path, what: str) -> None:
    """Every existing ancestor of ``path`` must be a directory (else mkdir/open would fail later)."""
    for parent in path.parents:
        if os.path.lexists(parent):
            if not parent.is_dir():
                raise OutputPathError(f"{what} {path}: {parent} is not a directory")
            return


def _check_file(path: Path, force: bool, what: str, *, probe_directory: bool = True) -> None:
    """``probe_directory``: whether the file's directory still needs ``creation_refused``."""
    _require_directory_possible(path, what)
    refused = creation_refused(path.parent) if probe_directory else None  # e.g. /proc takes no file
    if refused:
        raise OutputPathError(f"{what} {path}: {refused}")
    if path.is_dir():
        raise OutputPathError(f"{what} {path}: is a directory; give a file name")
    if os.path.lexists(path):
        if not force:
            raise OutputExistsError(f"{path}: exists already; refusing to overwrite it (use --force)")
        if not (path.is_file() or path.is_symlink()):
            raise OutputPathError(f"{what} {path}: exists and is not a regular file; not replacing it")


def check_outputs(plots: Path | None, report: Path | None, figure_names: Sequence[str], force: bool) -> None:
    """Refuse, before any work, every output that cannot be written (or would overwrite without --force)."""
    if plots is not None and report is not None and os.path.abspath(plots) == os.path.abspath(report):
        raise OutputPathError(f"--plots and --report are the same path ({plots}); give two different ones")
    if report is not None:
        _check_file(report, force, "--report")
    if plots is not None:
        _require_directory_possible(plots, "--plots")
        if os.path.lexists(plots) and not plots.is_dir():
            raise OutputPathError(f"--plots {plots}: exists and is not a directory")
        refused = creation_refused(plots)
        if refused:
            raise OutputPathError(f"--plots {plots}: {refused}")
        for name in figure_names:
            _check_file(plots / f"{name}.png", force, "--plots", probe_directory=False)  # probed above
            if report is not None and os.path.abspath(plots / f"{name}.png") == os.path.abspath(report):
                raise OutputPathError(f"--report {report} is a figure that --plots writes; choose another")


def write_atomic(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` via a temporary file and a rename (a symlink is replaced, not followed)."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        descriptor, temporary = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    except OSError as error:
        raise OutputPathError(f"cannot write {path}: {error.strerror or error}") from None
    try:
        with os.fdopen(descriptor, "wb") as stream:
            stream.write(data)
        os.chmod(temporary, 0o644)
        os.replace(temporary, path)
    except OSError as error:
        Path(temporary).unlink(missing_ok=True)
        raise OutputPathError(f"cannot write {path}: {error.strerror or error}") from None
