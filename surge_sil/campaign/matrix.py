"""The run matrix: seeds and name lists from flags, campaign files, and the per-run jobs they expand to.

A campaign file (YAML) holds what the flags hold, plus per-entry overrides; relative paths in it are
relative to the file. Example::

    scenarios: [nominal, noise_wave]
    seeds: "0:3"                  # 0, 1, 2 (a Python-style range), or a list [0, 3, 7]
    duration: 10.0                # optional: shorter than the scenario's
    controllers:
      - mrc                                                  # a preset as configured
      - {name: woa_tuned, preset: pid_woa, params_file: tuned.yaml}
      - {name: woa_kp130, preset: pid_woa, params: {kp: 130}}
    require: ["overshoot_pct<=25", "mean:rms<0.5"]
    baseline: ../baseline         # an earlier campaign's --out
    tolerance: {default: 0.02, rms: 0.05}
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import yaml

from surge_sil.campaign.model import CampaignError, Entry, Plan, RunJob
from surge_sil.core.config import CONFIG_FILES, SilConfig, default_config_files, load_config, load_yaml
from surge_sil.core.errors import SurgeSilError, UnknownNameError

__all__ = ["build_jobs", "load_campaign_file", "parse_entries", "parse_seeds", "parse_tolerances"]

_LABEL = re.compile(r"^[A-Za-z0-9_.-]+$")
#: Keys a campaign file may hold (anything else is refused, so a typo never passes silently).
FILE_KEYS = {
    "scenarios",
    "controllers",
    "seeds",
    "duration",
    "mode",
    "compose",
    "discretization",
    "real_time_factor",
    "step_timeout",
    "connect_timeout",
    "cpu_affinity",
    "config_dir",
    "params_files",
    "require",
    "baseline",
    "tolerance",
    "retries",
    "run_timeout",
    "jobs",
    "scheduler",
    "domains",
}
ENTRY_KEYS = {"name", "preset", "params_file", "params_files", "params", "command", "determinism"}
#: Wall seconds a run may take beyond its connect timeout and twice its simulated time before it is hung.
RUN_TIMEOUT_MARGIN_S = 60.0


def parse_seeds(text: str | int | Sequence[int]) -> tuple[int, ...]:
    """``A:B`` (A … B−1), ``0,3,7`` or one seed; a YAML list of ints is taken as it is."""
    if isinstance(text, bool):
        raise CampaignError(f"seeds must be A:B, a comma list or a number, got {text!r}")
    if isinstance(text, int):
        return (text,)
    if not isinstance(text, str):
        try:
            seeds = tuple(int(s) for s in text)
        except (TypeError, ValueError):
            raise CampaignError(f"seeds must be whole numbers, got {text!r}") from None
    else:
        try:
            if ":" in text:
                start, _, stop = text.partition(":")
                seeds = tuple(range(int(start), int(stop)))
            else:
                seeds = tuple(int(s) for s in text.split(",") if s.strip())
        except ValueError:
            raise CampaignError(
                f"seeds must be A:B (e.g. 0:10), a comma list or a number, got '{text}'"
            ) from None
    if not seeds:
        raise CampaignError(f"no seeds in {text!r}")
    if any(seed < 0 for seed in seeds) or len(set(seeds)) != len(seeds):
        raise CampaignError(f"seeds must be distinct and >= 0, got {text!r}")
    return seeds


def parse_names(text: str | Sequence[str], kind: str) -> tuple[str, ...]:
    """A comma-separated string or a list of names (``all`` is expanded by the caller)."""
    names = [n.strip() for n in text.split(",")] if isinstance(text, str) else [str(n) for n in text]
    names = [n for n in names if n]
    if not names:
        raise CampaignError(f"no {kind} given")
    return tuple(names)


def parse_tolerances(items: Sequence[str] | Mapping[str, Any]) -> tuple[dict[str, float], float | None]:
    """``metric=REL`` items (or a mapping) -> per-metric tolerances, and the default (a bare REL) if given."""
    from surge_sil.core.metrics import METRIC_KEYS

    pairs = list(items.items()) if isinstance(items, Mapping) else []
    if not isinstance(items, Mapping):
        for item in items:
            name, sep, value = str(item).partition("=")
            pairs.append((name, value) if sep else ("default", name))
    tolerances: dict[str, float] = {}
    default: float | None = None
    for name, value in pairs:
        try:
            number = float(value)
        except (TypeError, ValueError):
            raise CampaignError(
                f"tolerance must be metric=REL or REL (e.g. rms=0.05), got '{name}={value}'"
            ) from None
        if not number >= 0:
            raise CampaignError(f"tolerance {name}={value}: must be >= 0")
        name = str(name).strip()
        if name == "default":
            default = number
        elif name in METRIC_KEYS:
            tolerances[name] = number
        else:
            raise UnknownNameError("metric", name, [*METRIC_KEYS, "default"])
    return tolerances, default


def parse_entries(items: Sequence[Any], base: Path | None = None) -> tuple[Entry, ...]:
    """Controllers under test from names (``mrc``) or mappings (``{name, preset, params_file, …}``)."""
    entries: list[Entry] = []
    for item in items:
        if isinstance(item, str):
            entries.append(Entry(label=item, preset=item))
            continue
        if not isinstance(item, Mapping):
            raise CampaignError(f"a controller entry must be a preset name or a mapping, got {item!r}")
        _refuse_unknown_keys(item, ENTRY_KEYS, f"controller entry {dict(item)!r}")
        preset = item.get("preset") or item.get("name")
        if not preset:
            raise CampaignError(f"controller entry {dict(item)!r} names no preset")
        files = item.get("params_files") or ([item["params_file"]] if item.get("params_file") else [])
        params = item.get("params") or {}
        if not isinstance(params, Mapping):
            raise CampaignError(f"controller entry '{preset}': params must be a mapping, got {params!r}")
        command = item.get("command") or ()
        command = (command,) if isinstance(command, str) else tuple(str(word) for word in command)
        determinism = item.get("determinism")
        if determinism is not None and not isinstance(determinism, bool):
            raise CampaignError(f"controller entry '{preset}': determinism must be true or false")
        entries.append(
            Entry(
                label=str(item.get("name") or preset),
                preset=str(preset),
                params_files=tuple(_resolve(Path(f), base) for f in files),
                params=tuple(sorted((str(k), v) for k, v in params.items())),
                command=command,
                determinism=determinism,
            )
        )
    labels = [entry.label for entry in entries]
    for label in labels:
        if not _LABEL.match(label):
            raise CampaignError(f"controller name '{label}': use letters, digits, '_', '.', '-' only")
    if len(set(labels)) != len(labels):
        raise CampaignError(f"controller names must be distinct, got {', '.join(labels)}")
    return tuple(entries)


def _refuse_unknown_keys(mapping: Mapping[str, Any], valid: set[str], where: str) -> None:
    """Raise naming every key of ``mapping`` not in ``valid`` (``where``: what the mapping is)."""
    unknown = set(mapping) - valid
    if unknown:
        raise CampaignError(
            f"{where}: unknown key(s) {', '.join(sorted(unknown))}; valid: {', '.join(sorted(valid))}"
        )


def _resolve(path: Path, base: Path | None) -> Path:
    return path if path.is_absolute() or base is None else base / path


def load_campaign_file(path: Path) -> dict[str, Any]:
    """The campaign file as Plan fields (paths resolved against its directory); refuses unknown keys."""
    try:
        data = load_yaml(path.read_text())
    except OSError as error:
        raise CampaignError(f"{path}: cannot read the campaign file ({error.strerror})") from None
    except yaml.YAMLError as error:
        raise CampaignError(f"{path}: not valid YAML ({str(error).splitlines()[0]})") from None
    if not isinstance(data, Mapping):
        raise CampaignError(f"{path}: a campaign file is a mapping (scenarios:, controllers:, seeds:, …)")
    _refuse_unknown_keys(data, FILE_KEYS, str(path))
    base = path.resolve().parent
    fields: dict[str, Any] = {}
    for key, value in data.items():
        if key == "controllers":
            fields["entries"] = parse_entries(value if isinstance(value, list) else [value], base)
        elif key == "scenarios":
            fields["scenarios"] = parse_names(value, "scenario")
        elif key == "seeds":
            fields["seeds"] = parse_seeds(value)
        elif key == "params_files":
            fields["params_files"] = tuple(_resolve(Path(p), base) for p in value)
        elif key in ("config_dir", "baseline"):
            fields[key] = _resolve(Path(value), base)
        elif key == "require":
            fields["require"] = tuple(str(r) for r in (value if isinstance(value, list) else [value]))
        elif key == "tolerance":
            tolerances, default = parse_tolerances(value if isinstance(value, Mapping) else [value])
            fields["tolerances"] = tuple(sorted(tolerances.items()))
            if default is not None:
                fields["default_tolerance"] = default
        else:
            fields[key] = value
    return fields


def _texts(paths: Sequence[Path]) -> tuple[tuple[str, str], ...]:
    out = []
    for index, path in enumerate(paths):
        try:
            out.append((f"{index:02d}_{path.name}", path.read_text()))
        except OSError as error:
            raise CampaignError(f"{path}: cannot read the parameter file ({error.strerror})") from None
    return tuple(out)


def _inline_file(entry: Entry) -> tuple[str, str]:
    """An entry's inline ``params`` as a parameter file that overrides its preset."""
    text = yaml.safe_dump(
        {"/**": {"ros__parameters": {"controllers": {entry.preset: dict(entry.params)}}}}, sort_keys=True
    )
    return f"entry_{entry.label}.yaml", text


def entry_config(plan: Plan, entry: Entry) -> tuple[SilConfig, tuple[tuple[str, str], ...], int]:
    """The entry's configuration (validated: names exist, its preset designs) and its files' texts."""
    from surge_sil.core.controllers import validate_spec

    base = [plan.config_dir / name for name in CONFIG_FILES] if plan.config_dir else default_config_files()
    files = _texts([*base, *plan.params_files, *entry.params_files])
    if entry.params:
        files += (_inline_file(entry),)
    try:
        import tempfile

        with tempfile.TemporaryDirectory(prefix="surge_sil_campaign_") as scratch:
            paths = []
            for name, text in files:
                (Path(scratch) / name).write_text(text)
                paths.append(Path(scratch) / name)
            config = load_config(paths[: len(base)], extra=paths[len(base) :])
        spec = config.controller(entry.preset)
        for scenario in plan.scenarios:
            config.scenario(scenario)
        validate_spec(spec, config.plant)
    except CampaignError:
        raise
    except SurgeSilError as error:
        where = f"controller '{entry.label}': " if entry.label != entry.preset or entry.params_files else ""
        raise CampaignError(f"{where}{error}") from None
    return config, files, len(base)


def expand_all(plan: Plan) -> Plan:
    """``all`` among the controllers or scenarios -> every configured preset / scenario."""
    if not any(e.label == "all" for e in plan.entries) and "all" not in plan.scenarios:
        return plan
    config = load_config(
        [plan.config_dir / n for n in CONFIG_FILES] if plan.config_dir else None,
        extra=plan.params_files,
    )
    entries: list[Entry] = []
    for entry in plan.entries:
        entries += [Entry(p, p) for p in config.controllers] if entry.label == "all" else [entry]
    scenarios: list[str] = []
    for scenario in plan.scenarios:
        scenarios += list(config.scenarios) if scenario == "all" else [scenario]
    labels = [entry.label for entry in entries]
    if len(set(labels)) != len(labels):
        raise CampaignError(f"controller names must be distinct, got {', '.join(labels)}")
    return replace(plan, entries=tuple(entries), scenarios=tuple(dict.fromkeys(scenarios)))


def build_jobs(plan: Plan) -> list[RunJob]:
    """One job per cell of the matrix, in matrix order; every name and design is checked first."""
    from surge_sil.graph.launcher import CPU_AFFINITIES, MODES

    if plan.mode not in MODES:
        raise UnknownNameError("mode", plan.mode, MODES)
    if plan.cpu_affinity not in CPU_AFFINITIES:
        raise UnknownNameError("CPU affinity", plan.cpu_affinity, CPU_AFFINITIES)
    if plan.duration is not None and not plan.duration > 0:
        raise CampaignError(f"duration must be > 0, got {plan.duration}")
    if plan.retries < 0:
        raise CampaignError(f"retries must be >= 0, got {plan.retries}")
    if plan.compose and any(entry.command for entry in plan.entries):
        raise CampaignError("--compose runs our nodes in one process: it cannot start an external controller")
    jobs: list[RunJob] = []
    prepared = {entry.label: (entry, *entry_config(plan, entry)) for entry in plan.entries}
    for key in plan.keys():
        entry, config, files, base_files = prepared[key.label]
        scenario = config.scenario(key.scenario)
        duration = plan.duration if plan.duration is not None else scenario.duration
        samples = round(duration / config.plant.dt) + 1
        pace = duration / plan.real_time_factor if plan.real_time_factor > 0 else 0.0
        simulated_wall = duration if plan.mode == "realtime" else pace
        timeout = plan.run_timeout or RUN_TIMEOUT_MARGIN_S + plan.connect_timeout + 2 * max(
            duration, simulated_wall
        )
        determinism = entry.determinism if entry.determinism is not None else not entry.command
        jobs.append(
            RunJob(
                key=key,
                preset=entry.preset,
                files=files,
                base_files=base_files,
                samples=samples,
                mode=plan.mode,
                compose=plan.compose,
                duration=plan.duration,
                discretization=plan.discretization,
                real_time_factor=plan.real_time_factor,
                step_timeout=plan.step_timeout,
                connect_timeout=plan.connect_timeout,
                cpu_affinity=plan.cpu_affinity,
                command=entry.command,
                determinism=determinism and plan.mode == "lockstep",
                retries=plan.retries,
                run_timeout=float(timeout),
            )
        )
    return jobs
