"""``surge-sil campaign``: scenarios × controllers × seeds on the node graph, in parallel, gated for CI."""

from __future__ import annotations

import argparse
import sys
from dataclasses import fields
from pathlib import Path
from typing import Any

from surge_sil.cli.arguments import add_format_argument
from surge_sil.core.laws import DISCRETIZATION_METHODS
from surge_sil.errors import ExitCode, exit_code_epilog
from surge_sil.formatting import render_results
from surge_sil.graph.launcher import CPU_AFFINITIES, MODES

#: The codes ``surge-sil campaign`` ends with (its --help lists them).
EXIT_CODES = (
    ExitCode.OK,
    ExitCode.CHECK_FAILED,
    ExitCode.USAGE,
    ExitCode.OUTPUT_EXISTS,
    ExitCode.INTERRUPTED,
)


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``campaign`` subcommand."""
    parser = subparsers.add_parser(
        "campaign",
        help="run a matrix of scenarios x controllers x seeds on the node graph and gate on the metrics",
        description="Run every scenario x controller x seed through the real node graph (one bag per run "
        "under --out), N at once (--jobs) or on a Dask cluster (--scheduler), each in its own ROS domain; "
        "print mean ± std per scenario x controller; write campaign.json, junit.xml and report.html; "
        "exit 1 if a gate fails (--require, --baseline, determinism, a run that failed every retry). "
        "Rerunning the same command with the same --out resumes: complete runs are not run again.",
        epilog=exit_code_epilog(EXIT_CODES),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("file", nargs="?", type=Path, help="campaign file (YAML); flags override its values")
    parser.add_argument(
        "--controller", default=None, help="presets, comma-separated, or 'all' (default: mrc)"
    )
    parser.add_argument(
        "--scenario", default=None, help="scenarios, comma-separated, or 'all' (default: nominal)"
    )
    parser.add_argument("--seeds", default=None, help="A:B (seeds A … B-1), 0,3,7, or one seed (default: 0)")
    parser.add_argument("--out", type=Path, default=None, help="output directory (default: campaign/)")
    parser.add_argument(
        "--jobs", type=int, default=None, help="graphs run at once on this machine (default 1)"
    )
    parser.add_argument(
        "--scheduler", default=None, metavar="ADDRESS", help="Dask scheduler, e.g. tcp://host:8786"
    )
    parser.add_argument(
        "--domains",
        default=None,
        metavar="LO-HI",
        help="ROS domain ids runs claim from (default: $SURGE_SIL_CAMPAIGN_DOMAINS, else 40-99)",
    )
    parser.add_argument(
        "--require",
        action="append",
        default=[],
        metavar="GATE",
        help="'metric<=X' on every run, 'mean:metric<=X' on the mean over seeds (<, <=, >, >=); repeatable",
    )
    parser.add_argument(
        "--baseline", type=Path, default=None, help="an earlier campaign's --out to compare with"
    )
    parser.add_argument(
        "--tolerance",
        action="append",
        default=[],
        metavar="METRIC=REL",
        help="allowed relative worsening vs --baseline, per metric; a bare REL sets the default (0.02)",
    )
    parser.add_argument("--retries", type=int, default=None, help="retries of a run that failed (default 1)")
    parser.add_argument("--mode", choices=MODES, default=None, help="default: lockstep")
    parser.add_argument("--compose", action="store_true", default=None, help="each run in one process")
    parser.add_argument(
        "--duration", type=float, default=None, help="simulated time [s] (default: the scenario's)"
    )
    parser.add_argument("--real-time-factor", type=float, default=None, help="lockstep pacing (0 = flat out)")
    parser.add_argument(
        "--run-timeout", type=float, default=None, help="wall seconds before a run counts as hung"
    )
    parser.add_argument("--cpu-affinity", choices=CPU_AFFINITIES, default=None, help="as for `surge-sil run`")
    parser.add_argument("--config-dir", type=Path, default=None, help="plant/scenarios/controllers directory")
    parser.add_argument(
        "--params-file",
        type=Path,
        action="append",
        default=[],
        metavar="FILE",
        help="extra ROS 2 parameter file for every run (e.g. a tuned preset); repeatable",
    )
    parser.add_argument(
        "--discretization", choices=DISCRETIZATION_METHODS, default=None, help="default: tustin"
    )
    parser.add_argument(
        "--progress",
        choices=("auto", "bar", "lines"),
        default="auto",
        help="stderr progress: a tqdm bar (auto: on a terminal) or one line per run",
    )
    add_format_argument(parser)
    parser.set_defaults(func=handle)


def plan_from_args(args: argparse.Namespace) -> Any:
    """The Plan the flags and the campaign file describe (flags win; --require/--params-file add up)."""
    from surge_sil.campaign import Plan, load_campaign_file, parse_entries, parse_seeds, parse_tolerances
    from surge_sil.campaign.matrix import parse_names

    values: dict[str, Any] = load_campaign_file(args.file) if args.file else {}
    if args.controller is not None:
        values["entries"] = parse_entries(parse_names(args.controller, "controller"))
    if args.scenario is not None:
        values["scenarios"] = parse_names(args.scenario, "scenario")
    if args.seeds is not None:
        values["seeds"] = parse_seeds(args.seeds)
    values.setdefault("entries", parse_entries(["mrc"]))
    values.setdefault("scenarios", ("nominal",))
    values.setdefault("seeds", (0,))
    simple = {
        "out": args.out,
        "jobs": args.jobs,
        "scheduler": args.scheduler,
        "domains": args.domains,
        "baseline": args.baseline,
        "retries": args.retries,
        "mode": args.mode,
        "compose": args.compose,
        "duration": args.duration,
        "real_time_factor": args.real_time_factor,
        "run_timeout": args.run_timeout,
        "cpu_affinity": args.cpu_affinity,
        "config_dir": args.config_dir,
        "discretization": args.discretization,
    }
    values.update({k: v for k, v in simple.items() if v is not None})
    values.setdefault("out", Path("campaign"))
    values["params_files"] = (*values.get("params_files", ()), *args.params_file)
    values["require"] = (*values.get("require", ()), *args.require)
    if args.tolerance:
        tolerances, default = parse_tolerances(args.tolerance)
        values["tolerances"] = tuple(sorted({**dict(values.get("tolerances", ())), **tolerances}.items()))
        if default is not None:
            values["default_tolerance"] = default
    known = {f.name for f in fields(Plan)}
    return Plan(**{k: v for k, v in values.items() if k in known})


class _Progress:
    """Runs done, failures and ETA on stderr: a tqdm bar on a terminal, else one line per finished run."""

    def __init__(self, mode: str) -> None:
        self.bar_wanted = mode == "bar" or (mode == "auto" and sys.stderr.isatty())
        self.bar: Any = None
        self.failures = 0
        self.done = 0
        self.total = 0

    def start(self, total: int, complete: int) -> None:
        self.total, self.done = total, complete
        if complete:
            print(
                f"surge-sil campaign: {complete} of {total} runs already complete in --out", file=sys.stderr
            )
        if self.bar_wanted:
            from tqdm import tqdm

            class Bar(tqdm):  # updated at every run's end: no monitor thread, so the report may fork
                monitor_interval = 0

            self.bar = Bar(total=total, initial=complete, unit="run", file=sys.stderr, dynamic_ncols=True)
            self.bar.set_postfix(failures=0)

    def result(self, result: Any) -> None:
        self.done += 1
        self.failures += result.status == "failed"
        retried = (
            f" after {len(result.attempts)} failed attempt(s)"
            if result.attempts and result.status == "ok"
            else ""
        )
        line = (
            f"{result.key.name}: {result.status}{retried} in {result.wall_s:.1f} s (domain {result.domain})"
        )
        if self.bar is not None:
            if result.attempts:
                self.bar.write(line + "".join(f"\n  {a}" for a in result.attempts))
            self.bar.update(1)
            self.bar.set_postfix(failures=self.failures)
        else:
            print(f"[{self.done}/{self.total}] {line}", file=sys.stderr)
            for attempt in result.attempts:
                print(f"  {attempt}", file=sys.stderr)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def handle(args: argparse.Namespace) -> int:
    """Run the campaign, print the summary, list every gate failure; 0 pass, 1 a gate failed, 130 Ctrl-C."""
    from surge_sil.campaign import run_campaign

    plan = plan_from_args(args)
    progress = _Progress(args.progress)
    try:
        outcome = run_campaign(plan, on_start=progress.start, on_result=progress.result)
    finally:
        progress.close()
    print(render_results(outcome.summary, args.format))
    for note in outcome.notes:
        print(f"note: {note}", file=sys.stderr)
    for failure in outcome.failures:
        print(failure.line(), file=sys.stderr)
    print(
        f"surge-sil campaign: {len(outcome.results)} runs ({outcome.ran} run now), "
        f"{len(outcome.failures)} gate failure(s); {outcome.junit}, {outcome.report}",
        file=sys.stderr,
    )
    if outcome.interrupted:
        print("surge-sil campaign: interrupted; rerun the same command to resume", file=sys.stderr)
        return ExitCode.INTERRUPTED
    return ExitCode.CHECK_FAILED if outcome.failures else ExitCode.OK
