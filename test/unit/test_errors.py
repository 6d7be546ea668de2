"""One table of exit codes: README shows it, every error class takes its code from it, the CLI exits so."""

from __future__ import annotations

import importlib
import pkgutil
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

from conftest import default_sigint

import surge_sil
from surge_sil.errors import EXIT_CODE_MEANINGS, ExitCode, SurgeSilError, exit_code_table

README = Path(__file__).resolve().parents[2] / "README.md"
# ``python -m surge_sil.cli`` runs the CLI when imported.
NOT_IMPORTED = re.compile(r"\.__main__$")


def readme_exit_code_table() -> str:
    """The Markdown table under README's "## Exit codes" heading."""
    section = README.read_text(encoding="utf-8").split("## Exit codes\n", 1)[1]
    lines = section.strip().splitlines()
    end = next(index for index, line in enumerate(lines) if not line.startswith("|"))
    return "\n".join(lines[:end])


def test_readme_exit_code_table_is_the_enum() -> None:
    assert readme_exit_code_table() == exit_code_table()
    assert list(EXIT_CODE_MEANINGS) == sorted(ExitCode), "every code has a meaning, in code order"


def all_error_classes() -> set[type[SurgeSilError]]:
    """Every SurgeSilError subclass defined in the package (the nodes' included)."""
    for module in pkgutil.walk_packages(surge_sil.__path__, "surge_sil."):
        if not NOT_IMPORTED.search(module.name):
            importlib.import_module(module.name)
    found, pending = set(), [SurgeSilError]
    while pending:
        for subclass in pending.pop().__subclasses__():
            if subclass.__module__.startswith("surge_sil.") and subclass not in found:
                found.add(subclass)
                pending.append(subclass)
    return found


def test_every_error_class_exits_with_a_code_of_the_table() -> None:
    classes = all_error_classes()
    assert len(classes) > 10
    loose = {cls.__qualname__: cls.exit_code for cls in classes if not isinstance(cls.exit_code, ExitCode)}
    assert loose == {}, "give exit codes as ExitCode members"
    assert {cls.__name__ for cls in classes if cls.exit_code == ExitCode.GRAPH_FAILED} >= {"GraphError"}
    assert all(error.exit_code == ExitCode.OUTPUT_EXISTS for error in classes if "Exists" in error.__name__)


def test_sigint_ends_the_cli_with_the_interrupted_code() -> None:
    process = subprocess.Popen(
        [sys.executable, "-m", "surge_sil.cli", "reproduce", "--runs", "100000"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=default_sigint,
    )
    try:
        time.sleep(3.0)  # past the imports, into the simulations
        process.send_signal(signal.SIGINT)
        _, stderr = process.communicate(timeout=60)
    finally:  # never leave 100,000 simulations running behind the suite
        process.kill()
        process.wait()
    assert process.returncode == ExitCode.INTERRUPTED == 130
    assert stderr.strip() == "surge-sil reproduce: interrupted"


def test_a_full_standard_output_is_one_line_and_exit_2_and_a_closed_pipe_is_quiet() -> None:
    """Printing the table into /dev/full was an OSError traceback (exit 1)."""
    command = [
        sys.executable,
        "-m",
        "surge_sil.cli",
        "simulate",
        "--scenario",
        "nominal",
        "--controller",
        "all",
    ]
    with open("/dev/full", "w") as full:
        result = subprocess.run(
            command, stdout=full, stderr=subprocess.PIPE, text=True, timeout=120, check=False
        )
    assert result.returncode == ExitCode.USAGE
    assert result.stderr.splitlines() == [
        "surge-sil simulate: error: cannot write to standard output: No space left on device"
    ]
    piped = subprocess.run(
        f"{' '.join(command)} | head -1", shell=True, capture_output=True, text=True, check=False
    )
    assert piped.stdout == "nominal\n" and piped.stderr == "", piped.stderr
