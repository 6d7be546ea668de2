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

import math
from collections.abc import Mapping, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

from surge_sil.campaign.model import CampaignError, Entry, Plan, RunJob
from surge_sil.core.config import (
    CONFIG_FILES,
    SilConfig,
    default_config_files,
    load_config,
    load_yaml_file,
    read_parameter_file,
    read_yaml_text,
)
from surge_sil.core.config import short_repr as _shown  # a refusal quotes what it refuses, cut short
from surge_sil.core.errors import ConfigError, SurgeSilError, UnknownNameError
from surge_sil.core.safe_yaml import dump_parameter_yaml
from surge_sil.interface.ranges import (
    DURATION_RANGE_S,
    REAL_TIME_FACTOR_RANGE,
    SEED_RANGE,
    TIMEOUT_RANGE_S,
    out_of_range,
)
from surge_sil.paths import name_refused

__all__ = ["build_jobs", "load_campaign_file", "parse_entries", "parse_seeds", "parse_tolerances"]

#: The dotted-name prefix of every preset's parameters in a parameter file.
_PRESETS = "controllers."
#: The node that runs an entry's preset (unless the entry gives a ``command`` of its own).
CONTROLLER_NODE = "controller_node"
ENTRY_KEYS = {"name", "preset", "params_file", "params_files", "params", "command", "determinism"}
#: The type a plain campaign-file key must have, what that is in words, and its Plan value (ranges are
#: build_jobs's, which checks flags and files alike).
_PLAIN_KEYS: dict[str, tuple[tuple[type, ...], str, type]] = {
    "duration": ((int, float), "a number", float),
    "mode": ((str,), "a name", str),
    "compose": ((bool,), "true or false", bool),
    "discretization": ((str,), "a name", str),
    "real_time_factor": ((int, float), "a number", float),
    "step_timeout": ((int, float), "a number", float),
    "connect_timeout": ((int, float), "a number", float),
    "cpu_affinity": ((str,), "a name", str),
    "retries": ((int,), "a whole number", int),
    "run_timeout": ((int, float), "a number", float),
    "jobs": ((int,), "a whole number", int),
    "scheduler": ((str,), "an address", str),
    "domains": ((str,), "LO-HI", str),
}
#: Keys a campaign file may hold (anything else is refused, so a typo never passes silently).
FILE_KEYS = {
    "scenarios",
    "controllers",
    "seeds",
    "config_dir",
    "params_files",
    "require",
    "baseline",
    "tolerance",
    *_PLAIN_KEYS,
}
#: Runs a campaign may hold (scenarios x controllers x seeds): a matrix larger is a typo, not a plan.
MAX_RUNS = 20_000
#: Wall seconds a run may take beyond its connect timeout and twice its simulated time before it is hung.
RUN_TIMEOUT_MARGIN_S = 60.0


def _is_whole(value: Any) -> bool:
    """An int that is not a bool (YAML's true/false are bools)."""
    return isinstance(value, int) and not isinstance(value, bool)


def parse_seeds(text: str | int | Sequence[int]) -> tuple[int, ...]:
    """``A:B`` (A … B−1), ``0,3,7`` or one seed; a YAML list of ints is taken as it is."""
    if isinstance(text, str):
        seeds = _seeds_from_text(text)
    elif _is_whole(text):
        seeds = (text,)
    elif isinstance(text, Sequence) and len(text) <= MAX_RUNS and all(_is_whole(s) for s in text):
        seeds = tuple(text)
    else:
        raise CampaignError(f"seeds must be A:B, a comma list or a list of whole numbers, got {_shown(text)}")
    if not seeds:
        raise CampaignError(f"no seeds in {_shown(text)}")
    if len(seeds) > MAX_RUNS:
        raise CampaignError(f"{len(seeds)} seeds: a campaign holds at most {MAX_RUNS} runs")
    if len(set(seeds)) != len(seeds):
        raise CampaignError(f"seeds must be distinct, got {_shown(text)}")
    for seed in seeds:  # the nodes' seed parameters are int64s: a bigger seed would fail inside a run
        if reason := out_of_range("seed", seed, SEED_RANGE):
            raise CampaignError(reason)
    return seeds


def _seeds_from_text(text: str) -> tuple[int, ...]:
    """``A:B`` or ``0,3,7``; a range is measured before it is expanded (``0:100000000`` is refused)."""
    try:
        if ":" in text:
            first, _, last = text.partition(":")
            start, stop = int(first), int(last)
            if stop - start > MAX_RUNS:
                raise CampaignError(
                    f"seeds {_shown(text)}: {stop - start} seeds; a campaign holds at most {MAX_RUNS} runs"
                )
            return tuple(range(start, stop))
        return tuple(int(s) for s in text.split(",") if s.strip())
    except ValueError:
        raise CampaignError(
            f"seeds must be A:B (e.g. 0:10), a comma list or a number, got {_shown(text)}"
        ) from None


def parse_names(text: str | Sequence[str], kind: str) -> tuple[str, ...]:
    """A comma-separated string or a list of names (``all`` is expanded by the caller)."""
    if isinstance(text, str):
        names = [n.strip() for n in text.split(",")]
    elif isinstance(text, list) and all(isinstance(n, str) for n in text):
        names = list(text)
    else:
        raise CampaignError(f"{kind}s must be names, comma-separated or a list, got {_shown(text)}")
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
        name = str(name).strip()
        scalar = isinstance(value, (str, int, float)) and not isinstance(value, bool)
        pair = f"{name}={value if scalar else _shown(value)}"
        try:
            number = float(value) if scalar else None
        except ValueError:
            number = None
        if number is None:
            raise CampaignError(f"tolerance must be metric=REL or REL (e.g. rms=0.05), got {_shown(pair)}")
        if not number >= 0:
            raise CampaignError(f"tolerance {_shown(pair)}: must be >= 0")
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
        elif isinstance(item, Mapping):
            entries.append(_entry(item, base))
        else:
            raise CampaignError(f"a controller entry must be a preset name or a mapping, got {_shown(item)}")
    labels = [entry.label for entry in entries]
    for label in labels:
        if name_refused(label, "controller name"):
            raise CampaignError(f"controller name {_shown(label)}: use letters, digits, '_', '.', '-' only")
    if len(set(labels)) != len(labels):
        raise CampaignError(f"controller names must be distinct, got {', '.join(labels)}")
    return tuple(entries)


def _entry(item: Mapping[Any, Any], base: Path | None) -> Entry:
    """One controller entry from its mapping, every key's type checked."""
    where = f"controller entry {_shown(dict(item))}"
    _refuse_unknown_keys(item, ENTRY_KEYS, where)
    for key in ("name", "preset", "params_file"):
        if key in item and not isinstance(item[key], str):
            raise CampaignError(f"{where}: {key} must be a string, got {_shown(item[key])}")
    preset = item.get("preset") or item.get("name")
    if not preset:
        raise CampaignError(f"{where} names no preset")
    files_key = "params_files" if item.get("params_files") else "params_file"
    files = _paths(item[files_key], f"{where}: {files_key}") if item.get(files_key) else ()
    params = item.get("params") or {}
    if not isinstance(params, Mapping) or not all(
        isinstance(k, str) and isinstance(v, (str, int, float)) for k, v in params.items()
    ):
        raise CampaignError(f"{where}: params must map parameter names to values, got {_shown(params)}")
    command = item.get("command") or []
    command = [command] if isinstance(command, str) else command
    if not isinstance(command, list) or not all(isinstance(word, (str, int, float)) for word in command):
        raise CampaignError(f"{where}: command must be a string or a list of words, got {_shown(command)}")
    determinism = item.get("determinism")
    if determinism is not None and not isinstance(determinism, bool):
        raise CampaignError(f"controller entry '{preset}': determinism must be true or false")
    return Entry(
        label=item.get("name") or preset,
        preset=preset,
        params_files=tuple(_resolve(path, base) for path in files),
        params=tuple(sorted(params.items())),
        command=tuple(str(word) for word in command),
        determinism=determinism,
    )


def _paths(value: Any, where: str) -> tuple[Path, ...]:
    """One path or a list of them (strings), as written in a campaign file."""
    paths = [value] if isinstance(value, str) else value
    if not isinstance(paths, list) or not all(isinstance(path, str) for path in paths):
        raise CampaignError(f"{where} must be a path or a list of paths, got {_shown(value)}")
    return tuple(Path(path) for path in paths)


def _refuse_unknown_keys(mapping: Mapping[Any, Any], valid: set[str], where: str) -> None:
    """Raise naming every key of ``mapping`` not in ``valid`` (``where``: what the mapping is)."""
    unknown = sorted(_shown(key) if not isinstance(key, str) else key for key in mapping if key not in valid)
    if unknown:
        raise CampaignError(
            f"{where}: unknown key(s) {', '.join(unknown)}; valid: {', '.join(sorted(valid))}"
        )


def _resolve(path: Path, base: Path | None) -> Path:
    return path if path.is_absolute() or base is None else base / path


def load_campaign_file(path: Path) -> dict[str, Any]:
    """The campaign file as Plan fields (paths resolved against its directory); refuses unknown keys."""
    try:
        data = load_yaml_file(path)
    except ConfigError as error:
        raise CampaignError(f"{error} (the campaign file)") from None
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
            fields["params_files"] = tuple(_resolve(p, base) for p in _paths(value, f"{path}: params_files"))
        elif key in ("config_dir", "baseline"):
            if not isinstance(value, str):
                raise CampaignError(f"{path}: {key} must be a path, got {_shown(value)}")
            fields[key] = _resolve(Path(value), base)
        elif key == "require":
            require = [value] if isinstance(value, str) else value
            if not isinstance(require, list) or not all(isinstance(gate, str) for gate in require):
                raise CampaignError(f"{path}: require must be a gate or a list of gates, got {_shown(value)}")
            fields["require"] = tuple(require)
        elif key == "tolerance":
            if isinstance(value, bool) or not isinstance(value, (Mapping, int, float, str)):
                raise CampaignError(
                    f"{path}: tolerance must be REL or {{metric: REL, …}}, got {_shown(value)}"
                )
            tolerances, default = parse_tolerances(value if isinstance(value, Mapping) else [value])
            fields["tolerances"] = tuple(sorted(tolerances.items()))
            if default is not None:
                fields["default_tolerance"] = default
        else:
            types, kind, convert = _PLAIN_KEYS[key]
            if not isinstance(value, types) or (isinstance(value, bool) and bool not in types):
                quote = " (YAML, as rcl, reads off, no, on, yes unquoted as true or false: write 'off')"
                hint = quote if isinstance(value, bool) and str in types else ""
                raise CampaignError(f"{path}: {key} must be {kind}, got {_shown(value)}{hint}")
            fields[key] = convert(value)
    return fields


def _texts(paths: Sequence[Path]) -> tuple[tuple[str, str], ...]:
    """(name, text) of each parameter file, in load order (a run's worker writes them out again)."""
    try:
        return tuple((f"{index:02d}_{path.name}", read_yaml_text(path)) for index, path in enumerate(paths))
    except ConfigError as error:
        raise CampaignError(f"{error} (a parameter file)") from None


def _inline_file(entry: Entry) -> tuple[str, str]:
    """An entry's inline ``params`` as a parameter file that overrides its preset."""
    text = dump_parameter_yaml(
        {"/**": {"ros__parameters": {"controllers": {entry.preset: dict(entry.params)}}}}, sort_keys=True
    )
    return f"entry_{entry.label}.yaml", text


def _base_files(plan: Plan) -> list[Path]:
    """The plant/scenarios/controllers files every run loads first."""
    return [plan.config_dir / name for name in CONFIG_FILES] if plan.config_dir else default_config_files()


def _refuse_files_without_preset(entry: Entry, paths: Sequence[Path]) -> None:
    """An entry's params_file(s) (``paths``, its copies) must set its preset, or they ran the stock one.

    An external controller (``command``) is exempt: its files may hold that node's own parameters only; so
    are files of nodes' sections only (``controller_node: …``), which set the entry's nodes, not its preset.
    """
    if not paths or entry.command:
        return
    tables = [read_parameter_file(path) for path in paths]
    if not any(tables):
        return
    defined = sorted({key.split(".")[1] for table in tables for key in table if key.startswith(_PRESETS)})
    if entry.preset in defined:
        return
    files = ", ".join(str(path) for path in entry.params_files)
    if defined:
        found = f"it defines preset{'s' if len(defined) > 1 else ''} {', '.join(defined)}"
        hint = f"did you mean preset: {' or '.join(defined)}?"
    else:
        found, hint = "it defines no preset", f"set controllers.{entry.preset} in it"
    raise CampaignError(
        f"controller entry '{entry.label}': {files} does not set preset '{entry.preset}' ({found}); {hint}"
    )


def entry_config(plan: Plan, entry: Entry) -> tuple[SilConfig, tuple[tuple[str, str], ...], int]:
    """The entry's configuration and its files' texts, validated (names, design, the node's safety values)."""
    from surge_sil.core.controllers import validate_spec

    base = _base_files(plan)
    given = [*base, *plan.params_files, *entry.params_files]
    files = _texts(given)
    names = [str(path) for path in given]  # what a refusal calls each file: as given, not our copy of it
    if entry.params:
        files += (_inline_file(entry),)
        names.append(f"the params of controller entry '{entry.label}'")
    import tempfile

    with tempfile.TemporaryDirectory(prefix="surge_sil_campaign_") as scratch:
        paths = [Path(scratch) / name for name, _ in files]
        try:
            for path, (_, text) in zip(paths, files, strict=True):
                path.write_text(text)
            config = load_config(paths[: len(base)], extra=paths[len(base) :])
            own = len(base) + len(plan.params_files)
            _refuse_files_without_preset(entry, paths[own : own + len(entry.params_files)])
            if not entry.command:
                from surge_sil.core.safety import check_safety_files

                check_safety_files(paths, CONTROLLER_NODE, "so every run would fail")
            spec = config.controller(entry.preset)
            for scenario in plan.scenarios:
                config.scenario(scenario)
            validate_spec(spec, config.plant)
        except CampaignError:
            raise
        except SurgeSilError as error:
            where = (
                f"controller '{entry.label}': " if entry.label != entry.preset or entry.params_files else ""
            )
            message = str(error)
            for copy, name in zip(paths, names, strict=True):
                message = message.replace(str(copy), name)
            raise CampaignError(f"{where}{message}") from None
    return config, files, len(base)


def expand_all(plan: Plan) -> Plan:
    """``all`` among the controllers or scenarios -> every configured preset / scenario."""
    if not any(e.label == "all" for e in plan.entries) and "all" not in plan.scenarios:
        return plan
    base = _base_files(plan)
    _texts([*base, *plan.params_files])  # refuses a FIFO, a device or an oversized file before it is read
    config = load_config(base, extra=plan.params_files)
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


def _check_range(name: str, value: float, bounds: tuple[float, float], *, above_low: bool = False) -> None:
    """Refuse a run setting outside its range (the CLI's check, raised as a CampaignError)."""
    reason = out_of_range(name, value, bounds, above_low=above_low)
    if reason is not None:
        raise CampaignError(reason)


def build_jobs(plan: Plan) -> list[RunJob]:
    """One job per cell of the matrix, in matrix order; every name and design is checked first."""
    from surge_sil.core.laws import DISCRETIZATION_METHODS
    from surge_sil.graph.launcher import CPU_AFFINITIES, MODES

    if plan.mode not in MODES:
        raise UnknownNameError("mode", plan.mode, MODES)
    if plan.cpu_affinity not in CPU_AFFINITIES:
        raise UnknownNameError("CPU affinity", plan.cpu_affinity, CPU_AFFINITIES)
    if plan.discretization not in DISCRETIZATION_METHODS:
        raise UnknownNameError("discretization", plan.discretization, DISCRETIZATION_METHODS)
    if plan.duration is not None:
        _check_range("duration", plan.duration, DURATION_RANGE_S, above_low=True)
    _check_range("real_time_factor", plan.real_time_factor, REAL_TIME_FACTOR_RANGE)
    for name in ("step_timeout", "connect_timeout"):
        _check_range(name, getattr(plan, name), TIMEOUT_RANGE_S)
    if plan.run_timeout is not None:
        _check_range("run_timeout", plan.run_timeout, (0.0, math.inf), above_low=True)
    if plan.retries < 0:
        raise CampaignError(f"retries must be >= 0, got {plan.retries}")
    for kind, items in (("controller", plan.entries), ("scenario", plan.scenarios), ("seed", plan.seeds)):
        if not items:  # an empty matrix would pass vacuously
            raise CampaignError(f"no {kind} given")
    runs = len(plan.scenarios) * len(plan.entries) * len(plan.seeds)
    if runs > MAX_RUNS:
        raise CampaignError(
            f"{runs} runs (scenarios x controllers x seeds); a campaign holds at most {MAX_RUNS}"
        )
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
        timeout = (
            plan.run_timeout
            if plan.run_timeout is not None
            else RUN_TIMEOUT_MARGIN_S + plan.connect_timeout + 2 * max(duration, simulated_wall)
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
