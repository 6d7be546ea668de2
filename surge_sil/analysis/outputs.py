"""Output files of ``analyze`` (--plots DIR, --report FILE): checked before any work, written atomically.

Every problem with an output path is one line naming it: a directory where a file goes, a file where a
directory goes (or above one), two outputs on one path, an existing output without --force, a --plots
directory holding anything but figures. A file is written to a temporary name beside it and renamed over
the target, so a symlink (dangling or not) is replaced, never written through, and a failed write leaves
nothing half-written behind. --plots DIR holds one analysis's figures, never a mix of two: the figures
are all staged before any is renamed in, and figures of an earlier analysis that this one does not draw
are removed (only with --force, as any replacement). Directories made for outputs of an analysis that
then fails are removed again (``created_directories``, ``remove_empty``).
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Sequence
from pathlib import Path

from surge_sil.core.errors import SurgeSilError
from surge_sil.errors import ExitCode, OutputExistsError
from surge_sil.paths import creation_refused

__all__ = [
    "OutputExistsError",
    "OutputPathError",
    "check_outputs",
    "created_directories",
    "remove_empty",
    "write_atomic",
    "write_figures",
]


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
        _refuse_foreign_files(plots, figure_names, report)
        refused = creation_refused(plots)
        if refused:
            raise OutputPathError(f"--plots {plots}: {refused}")
        for name in figure_names:
            _check_file(plots / f"{name}.png", force, "--plots", probe_directory=False)  # probed above
            if report is not None and os.path.abspath(plots / f"{name}.png") == os.path.abspath(report):
                raise OutputPathError(f"--report {report} is a figure that --plots writes; choose another")


def _refuse_foreign_files(plots: Path, figure_names: Sequence[str], report: Path | None) -> None:
    """Refuse a --plots directory holding anything but figures (and this command's --report in it).

    A reader would take it all for one set; the same command run again (``--force``) is not refused.
    """
    try:
        held = sorted(p.name for p in plots.iterdir()) if plots.is_dir() else []
    except OSError:
        return  # unreadable: creation_refused says why
    ours = {f"{figure}.png" for figure in figure_names}
    if report is not None and report.parent.resolve() == plots.resolve():
        ours.add(report.name)
    foreign = [name for name in held if name not in ours]
    if foreign:
        shown = ", ".join(foreign[:3]) + (", …" if len(foreign) > 3 else "")
        raise OutputExistsError(
            f"--plots {plots}: holds {shown}, not figures of an analysis; choose a new or empty directory "
            "(a set of figures is never mixed with other files)"
        )


def created_directories(plots: Path | None, report: Path | None) -> list[Path]:
    """The outermost directories that outputs at ``plots`` and ``report`` would create (absent now)."""
    tops = []
    for directory in (plots, report.parent if report is not None else None):
        top = None
        while directory is not None and not os.path.lexists(directory):
            top, directory = directory, (directory.parent if directory.parent != directory else None)
        if top is not None:
            tops.append(top)
    return tops


def remove_empty(directories: Sequence[Path]) -> None:
    """Remove the directories that hold nothing but empty directories (rmdir never deletes a file)."""
    for top in directories:
        for root, _, _ in sorted(os.walk(top), key=lambda entry: -len(entry[0])):
            try:
                os.rmdir(root)
            except OSError:
                pass  # not empty, or gone: left as it is


def write_figures(directory: Path, figures: dict[str, bytes], figure_names: Sequence[str]) -> None:
    """Make ``directory`` hold just ``figures`` (name -> PNG): all staged, renamed in, earlier ones removed.

    A failure while staging leaves the directory as it was.
    """
    try:
        directory.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise OutputPathError(f"--plots {directory}: {error.strerror or error}") from None
    staged: list[tuple[str, Path]] = []
    try:
        for name, png in figures.items():
            staged.append((name, _stage(directory / f"{name}.png", png)))
    except BaseException:  # a write refused, a Ctrl-C: nothing staged stays behind
        for _, temporary in staged:
            temporary.unlink(missing_ok=True)
        raise
    for name, temporary in staged:
        _rename_in(temporary, directory / f"{name}.png")
    for name in figure_names:
        if name not in figures:
            (directory / f"{name}.png").unlink(missing_ok=True)  # an earlier analysis's: not this one's


def _stage(path: Path, data: bytes) -> Path:
    """``data`` in a new temporary file beside ``path`` (mode 0644), to be renamed over it."""
    try:
        descriptor, temporary = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    except OSError as error:
        raise OutputPathError(f"cannot write {path}: {error.strerror or error}") from None
    try:
        with os.fdopen(descriptor, "wb") as stream:
            stream.write(data)
        os.chmod(temporary, 0o644)
    except BaseException as error:
        Path(temporary).unlink(missing_ok=True)
        if isinstance(error, OSError):
            raise OutputPathError(f"cannot write {path}: {error.strerror or error}") from None
        raise
    return Path(temporary)


def write_atomic(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` via a temporary file and a rename (a symlink is replaced, not followed)."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise OutputPathError(f"cannot write {path}: {error.strerror or error}") from None
    _rename_in(_stage(path, data), path)


def _rename_in(temporary: Path, path: Path) -> None:
    """Rename a staged file over ``path``; on failure it is removed."""
    try:
        os.replace(temporary, path)
    except OSError as error:
        temporary.unlink(missing_ok=True)
        raise OutputPathError(f"cannot write {path}: {error.strerror or error}") from None
