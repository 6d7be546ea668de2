"""`surge-sil analyze` at the edges: values past float64's range, Markdown in labels, mixed sources, plots."""

from __future__ import annotations

import json
import math
import tempfile
import warnings
from pathlib import Path

import numpy as np

from surge_sil.analysis.analyzer import AnalysisOptions, analyze_bag
from surge_sil.analysis.synthetic import write_signal_bag
from surge_sil.cli import main
from surge_sil.errors import ExitCode

SAMPLES = 400
STAMPS = np.arange(SAMPLES, dtype=np.int64) * 5_000_000


def _bag(
    path: Path,
    speed: np.ndarray | None = None,
    command: np.ndarray | None = None,
    disturbance: bool = False,
    **custom: str,
) -> Path:
    """A 2 s bag at 200 Hz: a step response (or ``speed``), a command, a reference of 1, a disturbance."""
    signals = {
        "/surge/true_speed": 1 - np.exp(-np.arange(SAMPLES) / 40) if speed is None else speed,
        "/surge/thrust_cmd": np.full(SAMPLES, 10.0) if command is None else command,
        "/surge/reference": np.ones(SAMPLES),
    }
    if disturbance:
        signals["/surge/disturbance"] = np.sin(np.arange(SAMPLES) / 20)
    return write_signal_bag(
        path, STAMPS, signals, custom_data={f"surge_sil.{k}": v for k, v in custom.items()}
    )


def test_sums_past_the_float64_range_are_inf_with_one_note_and_no_raw_warning(tmp_path: Path, capsys) -> None:
    speed = 1 - np.exp(-np.arange(SAMPLES) / 40)
    speed[200:] = 1e308
    command = np.full(SAMPLES, 10.0)
    command[300::2] = -1e308
    bag = _bag(tmp_path / "huge", speed, command, controller="mrc")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        run = analyze_bag(bag, AnalysisOptions())
    assert [str(w.message) for w in caught] == []  # was: numpy's "overflow encountered in square", ...
    for key in ("overshoot_pct", "rms", "mae", "iae", "itae", "u2", "du2"):
        assert run.metrics[key] == math.inf, key  # rms and u2 were NaN (inf - inf in the trapezoid)
    assert [note for note in run.warnings if "float64" in note] == [
        f"{bag}: overshoot_pct, rms, mae, iae, itae, u2, du2 exceed the float64 range (|/surge/true_speed| "
        "up to 1e+308, |/surge/thrust_cmd| up to 1e+308, |/surge/reference| up to 1): shown as inf"
    ]
    assert main(["analyze", str(bag), "--plots", str(tmp_path / "plots")]) == ExitCode.USAGE
    err = capsys.readouterr().err
    assert "Warning" not in err and err.count("\n") == 2  # the note, then the figures refused in one line
    assert f"cannot draw the figures: {bag}: its speed reaches 1e+308, beyond what a figure's axes" in err


def test_labels_from_bags_are_escaped_so_each_stays_one_cell_of_its_table(tmp_path: Path, capsys) -> None:
    bags = [
        _bag(tmp_path / "pipe|x", scenario="noise_wave"),
        _bag(tmp_path / "b", controller="my_*pi*|`x`", scenario="noise_wave"),
        _bag(tmp_path / "c", controller="new\nline_ctl", scenario="noise_wave"),
        _bag(tmp_path / "d", controller="pid_woa", scenario="noise_wave"),
    ]
    assert main(["analyze", *map(str, bags), "--format", "markdown"]) == 0
    rows = capsys.readouterr().out.splitlines()[2:8]
    assert [row.split(" | ")[0] for row in rows[2:]] == [
        r"| pid_woa",  # an underscore inside a word starts no emphasis: left as it is
        r"| pipe\|x",
        r"| my\_\*pi\*\|\`x\`",
        "| new<br>line_ctl",  # was: a row cut in two, and 'x' a column of its own
    ]
    assert all(row.count(" | ") == 9 for row in [rows[0], *rows[2:]])
    assert main(["analyze", *map(str, bags)]) == 0
    text = capsys.readouterr().out.splitlines()
    assert len(text) == 1 + 2 + 4 + 2 and text[6].startswith(r"new\nline_ctl ")


def test_a_table_of_sil_and_foreign_bags_says_which_row_comes_from_which(tmp_path: Path, capsys) -> None:
    sil = _bag(tmp_path / "sil", controller="imc", mode="lockstep")
    vehicle = _bag(tmp_path / "vehicle")  # no surge_sil metadata: e.g. `ros2 bag record` on the vehicle
    said = (
        "the rows come from different kinds of source, whose clocks and timing may differ: imc: surge_sil "
        "run, mode lockstep; vehicle: not a surge_sil run (no surge_sil metadata; e.g. a real vehicle)"
    )
    assert main(["analyze", str(sil), str(vehicle)]) == 0
    assert capsys.readouterr().out.splitlines()[-1] == said  # was: nothing told the rows apart
    assert (
        main(["analyze", str(sil), str(vehicle), "--format", "json", "--report", str(tmp_path / "r.html")])
        == 0
    )
    out, err = capsys.readouterr()
    assert sorted(json.loads(out)["bag"]) == ["imc", "vehicle"]  # the JSON keeps simulate's shape
    assert err == f"surge-sil analyze: warning: {said}\n"
    page = (tmp_path / "r.html").read_text()
    assert (
        said[1:] in page and "<th>source</th><td style='text-align:left'>surge_sil run, mode lockstep" in page
    )
    assert main(["analyze", str(sil), str(_bag(tmp_path / "other", controller="mrc", mode="lockstep"))]) == 0
    assert "kinds of source" not in capsys.readouterr().out  # one kind: nothing to say


def test_plots_dir_holds_one_analysiss_figures_and_a_failed_one_leaves_nothing(
    tmp_path: Path, monkeypatch, capsys
) -> None:
    plots = tmp_path / "plots"
    waves, calm = _bag(tmp_path / "waves", disturbance=True), _bag(tmp_path / "calm")
    assert main(["analyze", str(waves), "--plots", str(plots)]) == 0
    assert sorted(p.name for p in plots.iterdir()) == [
        "command.png",
        "disturbance.png",
        "error.png",
        "speed.png",
    ]
    assert main(["analyze", str(calm), "--plots", str(plots), "--force"]) == 0
    assert sorted(p.name for p in plots.iterdir()) == [
        "command.png",
        "error.png",
        "speed.png",
    ]  # was: + waves'
    before = {p.name: p.read_bytes() for p in plots.iterdir()}
    mkstemp, made = tempfile.mkstemp, []

    def second_fails(*args: object, **kwargs: object) -> tuple[int, str]:
        made.append(1)
        if len(made) == 2:
            raise OSError(28, "No space left on device")
        return mkstemp(*args, **kwargs)

    monkeypatch.setattr(tempfile, "mkstemp", second_fails)
    assert main(["analyze", str(waves), "--plots", str(plots), "--force"]) == ExitCode.USAGE
    monkeypatch.undo()
    assert "No space left on device" in capsys.readouterr().err
    assert {p.name: p.read_bytes() for p in plots.iterdir()} == before  # was: one new figure among the old
    (plots / "notes.txt").write_text("mine")
    assert main(["analyze", str(calm), "--plots", str(plots), "--force"]) == ExitCode.OUTPUT_EXISTS
    assert (
        "--plots " + str(plots) + ": holds notes.txt, not figures of an analysis" in capsys.readouterr().err
    )
    assert (plots / "notes.txt").read_text() == "mine" and (plots / "speed.png").read_bytes() == before[
        "speed.png"
    ]
    new = ["--plots", str(tmp_path / "new" / "plots"), "--report", str(tmp_path / "pages" / "r.html")]
    assert main(["analyze", str(calm), *new, "--window", "100"]) == ExitCode.USAGE
    assert not (tmp_path / "new").exists() and not (tmp_path / "pages").exists()  # was: left, empty


def test_the_same_command_with_its_report_among_the_figures_runs_again_with_force(tmp_path: Path) -> None:
    """``--plots out --report out/report.html`` typed again with ``--force``: its report is no stranger."""
    plots, bag = tmp_path / "out", _bag(tmp_path / "calm")
    command = ["analyze", str(bag), "--plots", str(plots), "--report", str(plots / "report.html")]
    assert main(command) == 0
    assert main([*command, "--force"]) == 0
    assert sorted(p.name for p in plots.iterdir()) == ["command.png", "error.png", "report.html", "speed.png"]
