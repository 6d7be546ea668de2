"""Load the ROS 2 parameter-file YAML in config/ into typed, validated dataclasses.

The same files are passed to the nodes with ``--params-file``; this module is how the offline tools
read them, so both sides share one source of truth. Every refusal names the file and the key. Presets
are checked here by law and parameter names only; designing them (stability) is
``surge_sil.core.controllers.validate_designs``, which callers run explicitly.
"""

from __future__ import annotations

import math
import os
import reprlib
import sys
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from surge_sil.core.errors import ConfigError, DesignError, UnknownNameError
from surge_sil.core.laws import check_parameter_names
from surge_sil.core.safe_yaml import (
    MAX_YAML_BYTES,
    FileTooLargeError,
    NotRegularFileError,
    decode_text,
    load_parameter_yaml,
    read_regular,
)
from surge_sil.interface.ranges import DURATION_RANGE_S

CONFIG_FILES = ("plant.yaml", "scenarios.yaml", "controllers.yaml")
PACKAGE_NAME = "surge_sil"
#: The configuration every node shares (the offline tools read it, the bag's metadata records it): keys
#: under these namespaces, and the two name lists. A node's own parameters are everything else.
CONFIG_NAMESPACES = ("plant.", "reference.", "wave.", "noise.", "scenarios.", "controllers.")
CONFIG_NAMES = ("controller_names", "scenario_names")
#: The plant steps at 200 Hz in the study; 50x that is beyond any ROS 2 loop, and an offline run holds every
#: sample in memory (a 50 s scenario at 1e4 Hz is already 5e5 samples).
MAX_RATE_HZ = 1e4
#: The longest run plant_node accepts (its ``duration`` parameter's range): about 116 days.
MAX_DURATION_S = DURATION_RANGE_S[1]
#: A JONSWAP sea is sampled well by 64-256 harmonics; offline, d(t) is a samples x components array.
MAX_JONSWAP_COMPONENTS = 1024
#: Values in refusals are shown cut short, so a message never grows with the input.
_SHORT = reprlib.Repr()
_SHORT.maxlevel, _SHORT.maxlist, _SHORT.maxdict, _SHORT.maxstring, _SHORT.maxlong = 2, 4, 4, 40, 40


def short_repr(value: Any) -> str:
    """``repr(value)`` cut to a few dozen characters (bounded time, whatever the value holds)."""
    return _SHORT.repr(value)


def finite_float(value: Any) -> float | None:
    """``value`` as a finite float; None for a bool, a non-number, inf, nan or an int beyond float range."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return None
    try:
        number = float(value)
    except OverflowError:
        return None
    return number if math.isfinite(number) else None


def read_yaml_text(path: Path | str) -> str:
    """The text of a regular UTF-8 file of at most MAX_YAML_BYTES; a ConfigError naming it if not."""
    source = str(path)
    try:
        return decode_text(read_regular(path, MAX_YAML_BYTES))
    except FileNotFoundError:
        raise ConfigError("file not found", source=source) from None
    except OSError as error:
        raise ConfigError(f"not a readable YAML file ({error.strerror or error})", source=source) from None
    except (NotRegularFileError, FileTooLargeError, yaml.YAMLError) as error:
        raise ConfigError(f"not a readable YAML file ({error})", source=source) from None


def load_yaml_file(path: Path | str) -> Any:
    """The document of a YAML file, read in bounded time and memory; a ConfigError naming the file if not."""
    text = read_yaml_text(path)
    try:
        return load_parameter_yaml(text)
    except yaml.YAMLError as error:
        first = str(error).splitlines()[0]
        raise ConfigError(f"not a readable YAML file ({first})", source=str(path)) from None


@dataclass(frozen=True)
class Parameter:
    """One flattened parameter value and the file it came from (for error messages)."""

    value: Any
    source: str


ParameterTable = dict[str, Parameter]


def default_config_dir() -> Path:
    """Find config/: $SURGE_SIL_CONFIG_DIR, the ament share dir, sys.prefix/share, or the source checkout."""
    override = os.environ.get("SURGE_SIL_CONFIG_DIR")
    candidates: list[Path] = [Path(override)] if override else []
    try:
        from ament_index_python.packages import PackageNotFoundError, get_package_share_directory

        try:
            candidates.append(Path(get_package_share_directory(PACKAGE_NAME)) / "config")
        except (PackageNotFoundError, ValueError, LookupError, OSError):
            pass
    except ImportError:
        pass
    here = Path(__file__).resolve()
    candidates.append(here.parents[2] / "config")  # source checkout / editable install
    candidates.append(Path(sys.prefix) / "share" / PACKAGE_NAME / "config")  # wheel in a venv
    if len(here.parents) > 5:  # <prefix>/lib/pythonX.Y/site-packages/...: --prefix, unsourced colcon
        candidates.append(here.parents[5] / "share" / PACKAGE_NAME / "config")
    for candidate in candidates:
        if (candidate / CONFIG_FILES[0]).is_file():
            return candidate
    raise ConfigError(
        "cannot find the configuration directory; set SURGE_SIL_CONFIG_DIR",
        source=", ".join(str(c) for c in candidates),
    )


def default_config_files() -> list[Path]:
    """The package's own parameter files, in load order."""
    directory = default_config_dir()
    return [directory / name for name in CONFIG_FILES]


def _flatten(prefix: str, node: Any, source: str, out: ParameterTable) -> None:
    if isinstance(node, Mapping):
        for key, value in node.items():
            _flatten(f"{prefix}.{key}" if prefix else str(key), value, source, out)
    else:
        out[prefix] = Parameter(node, source)


def read_parameter_file(path: Path | str, node_name: str | None = None) -> ParameterTable:
    """Flatten one ROS 2 parameter file: the ``/**`` section, then ``node_name``'s, as dotted names.

    Without ``node_name`` the file is read for the whole graph (the offline tools, the launcher and the
    bag's metadata), which has one configuration: a node's section may set that node's own parameters,
    but a configuration value there is refused, since that node alone would run with it. A file of node
    sections only (``controller_node:``) is read as rcl reads it: it gives the other nodes nothing.
    """
    source = str(path)
    document = load_yaml_file(path)
    if not isinstance(document, Mapping):
        raise ConfigError("expected a ROS 2 parameter file: a mapping of node names", source=source)
    if not any(_holds_parameters(body) for body in document.values()):
        raise ConfigError(
            f"no 'ros__parameters' in any section (found: {short_repr(list(map(str, document)))}); a ROS 2 "
            "parameter file sets them under '/**: ros__parameters:' (every node) or '<node name>: "
            "ros__parameters:'",
            source=source,
        )
    if node_name is None:
        _refuse_node_configuration(document, source)
    table: ParameterTable = {}
    sections = [key for key in ("/**", node_name, f"/{node_name}") if key and key in document]
    for section in sections:
        body = document[section]
        if not isinstance(body, Mapping) or "ros__parameters" not in body:
            raise ConfigError("section has no 'ros__parameters'", source=source, key=str(section))
        _flatten("", body["ros__parameters"], source, table)
    if node_name is None:
        _refuse_misspelt_configuration(table, source)
    return table


def _holds_parameters(section: Any) -> bool:
    """Whether ``section`` is a node's section (``ros__parameters`` in it), or a namespace holding one."""
    return isinstance(section, Mapping) and (
        "ros__parameters" in section or any(_holds_parameters(body) for body in section.values())
    )


def _is_configuration_key(key: str) -> bool:
    """Whether ``key`` is the configuration every node shares (``CONFIG_NAMESPACES``, ``CONFIG_NAMES``)."""
    return key in CONFIG_NAMES or key.startswith(CONFIG_NAMESPACES)


def _refuse_misspelt_configuration(table: ParameterTable, source: str) -> None:
    """Refuse a key that is a configuration key misspelt (``contollers.mrc.wn``): it would set nothing.

    Keys outside the configuration are other nodes' parameters (a user's node reads ``/**`` too) and pass,
    unless their first name is one edit (``_one_edit_apart``) from a configuration namespace or name
    list; such a parameter of a node's own belongs in its node's section.
    """
    namespaces = [namespace.rstrip(".") for namespace in CONFIG_NAMESPACES]
    for key in table:
        if _is_configuration_key(key):
            continue
        head, dot, rest = key.partition(".")
        close = [name for name in (namespaces if dot else CONFIG_NAMES) if _one_edit_apart(head, name)]
        if close:
            raise _misspelt(key, f"{close[0]}{dot}{rest}", source)


def _misspelt(key: str, meant: str, source: str) -> ConfigError:
    """The refusal of ``key``, the configuration key ``meant`` misspelt."""
    return ConfigError(
        f"unknown parameter; did you mean '{meant}'? (a node's own parameter goes in its section)",
        source=source,
        key=key,
    )


def _refuse_short_namespace_misses(table: ParameterTable) -> None:
    """Refuse ``plnt.mass`` or ``wav.amplitude``: a short namespace a letter short or off, before its key.

    ``_one_edit_apart`` lets such a name pass (``plan.file``, ``save.dir`` are a user's own); followed by a
    key the configuration has (``plant.mass``, here from plant.yaml), it is a typo that would set nothing.
    """
    namespaces = [namespace.rstrip(".") for namespace in CONFIG_NAMESPACES]
    for key, entry in table.items():
        head, dot, rest = key.partition(".")
        if not dot or _is_configuration_key(key):
            continue
        for namespace in namespaces:
            meant = f"{namespace}.{rest}"
            if meant in table and _one_edit_apart(head, namespace, short_too=True):
                raise _misspelt(key, meant, entry.source)


def _one_edit_apart(word: str, other: str, *, short_too: bool = False) -> bool:
    """Whether ``word`` is ``other`` misspelt: a letter extra, two neighbours swapped, one missing or changed.

    The last two only for names of six letters or more (unless ``short_too``): a short name one letter short
    or off is often a word of its own (``plan``, ``save``, not ``plant``, ``wave``).
    """
    if word == other or abs(len(word) - len(other)) > 1:
        return False
    start = 0
    while start < min(len(word), len(other)) and word[start] == other[start]:
        start += 1
    a, b = word[start:], other[start:]
    long = short_too or len(other) >= 6
    return (
        a[1:] == b  # extra
        or (len(a) >= 2 and a[0] == b[1] and a[1] == b[0] and a[2:] == b[2:])  # swapped
        or (long and (a[1:] == b[1:] or a == b[1:]))  # changed, missing
    )


def _refuse_node_configuration(document: Mapping[Any, Any], source: str) -> None:
    """Refuse a configuration key (``CONFIG_NAMESPACES``) in a section other than ``/**``."""
    for section, body in document.items():
        if (
            section == "/**"
            or not isinstance(body, Mapping)
            or not isinstance(body.get("ros__parameters"), Mapping)
        ):
            continue
        table: ParameterTable = {}
        _flatten("", body["ros__parameters"], source, table)
        for key in table:
            if _is_configuration_key(key):
                raise ConfigError(
                    f"a configuration value in section '{section}': that node alone would run with it "
                    "(every node, and the bag's metadata, has one configuration); put it under '/**'",
                    source=source,
                    key=key,
                )


def read_parameter_files(paths: Iterable[Path | str], node_name: str | None = None) -> ParameterTable:
    """Merge parameter files in order; a later file overrides an earlier one key by key."""
    table: ParameterTable = {}
    for path in paths:
        table.update(read_parameter_file(path, node_name))
    return table


class _Reader:
    """Typed, validated access to a flattened parameter table; remembers every key asked for."""

    def __init__(self, table: ParameterTable) -> None:
        self.table = table
        self.asked: set[str] = set()

    def has(self, key: str) -> bool:
        return key in self.table

    def source(self, key: str) -> str | None:
        entry = self.table.get(key)
        return entry.source if entry else None

    def raw(self, key: str, default: Any = ...) -> Any:
        self.asked.add(key)
        if key in self.table:
            return self.table[key].value
        if default is ...:
            sources = sorted({p.source for p in self.table.values()})
            raise ConfigError("missing required parameter", source=", ".join(sources) or None, key=key)
        return default

    def error(self, key: str, message: str) -> ConfigError:
        return ConfigError(message, source=self.source(key), key=key)

    def refuse_unknown(self, prefix: str) -> None:
        """Refuse a key under ``prefix`` that nothing asked for: a typo would silently leave the default."""
        unknown = sorted(k for k in self.table if k.startswith(prefix) and k not in self.asked)
        if unknown:
            also = f" (also unknown: {', '.join(unknown[1:])})" if unknown[1:] else ""
            valid = sorted(k for k in self.asked if k.startswith(prefix))
            raise self.error(unknown[0], f"unknown parameter{also}; valid: {', '.join(valid)}")

    def number(
        self,
        key: str,
        default: Any = ...,
        *,
        positive: bool = False,
        non_negative: bool = False,
        maximum: float | None = None,
    ) -> float:
        value = self.raw(key, default)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.error(key, f"expected a number, got {short_repr(value)}")
        number = finite_float(value)
        if number is None:
            raise self.error(key, f"must be a finite float, got {short_repr(value)}")
        if positive and number <= 0:
            raise self.error(key, f"must be > 0, got {number:g}")
        if non_negative and number < 0:
            raise self.error(key, f"must be >= 0, got {number:g}")
        if maximum is not None and number > maximum:
            raise self.error(key, f"must be <= {maximum:g}, got {number:g}")
        return number

    def boolean(self, key: str, default: Any = ...) -> bool:
        value = self.raw(key, default)
        if not isinstance(value, bool):
            raise self.error(key, f"expected true or false, got {short_repr(value)}")
        return value

    def string(self, key: str, default: Any = ...) -> str:
        value = self.raw(key, default)
        if not isinstance(value, str):
            raise self.error(key, f"expected a string, got {short_repr(value)}")
        return value

    def numbers(self, key: str) -> tuple[float, ...]:
        value = self.raw(key)
        if not isinstance(value, (list, tuple)) or not value:
            raise self.error(key, f"expected a non-empty list of numbers, got {short_repr(value)}")
        numbers = tuple(finite_float(v) for v in value)
        if None in numbers:
            raise self.error(key, f"expected finite numbers, got {short_repr(value)}")
        return numbers

    def strings(self, key: str) -> tuple[str, ...]:
        value = self.raw(key)
        if not isinstance(value, (list, tuple)) or not all(isinstance(v, str) for v in value):
            raise self.error(key, f"expected a list of names, got {short_repr(value)}")
        return tuple(value)


@dataclass(frozen=True)
class NonlinearConfig:
    """Optional nonlinear surge balance behind T(s): (m + X_udot) v' + D1 v + D2 v|v| = F."""

    enabled: bool = False
    added_mass: float = 0.0
    linear_drag: float = 0.0
    quadratic_drag: float = 0.0


@dataclass(frozen=True)
class ActuatorConfig:
    """Optional command-side actuator limits of the plant (off in the paper presets)."""

    saturation_enabled: bool = False
    max_force: float = 51.5
    min_force: float = -39.9
    deadband: float = 0.0
    rate_limit: float = 0.0

    @property
    def active(self) -> bool:
        """True when any limit changes the command."""
        return self.saturation_enabled or self.deadband > 0 or self.rate_limit > 0


@dataclass(frozen=True)
class PlantConfig:
    """The identified plant G(s) = T(s)/(m s) and its stepping rate."""

    mass: float
    thruster_num: tuple[float, ...]
    thruster_den: tuple[float, ...]
    rate_hz: float = 200.0
    nonlinear: NonlinearConfig = field(default_factory=NonlinearConfig)
    actuator: ActuatorConfig = field(default_factory=ActuatorConfig)

    @property
    def dt(self) -> float:
        """Sample period [s]."""
        return 1.0 / self.rate_hz

    @property
    def dt_ns(self) -> int:
        """Sample period in integer nanoseconds (the header-stamp grid)."""
        return round(1e9 / self.rate_hz)

    @property
    def is_linear(self) -> bool:
        """True when the plant is exactly the LTI G(s) (the paper's setting)."""
        return not self.nonlinear.enabled and not self.actuator.active


@dataclass(frozen=True)
class WaveConfig:
    """Wave force at the plant input: regular sine or a seeded JONSWAP irregular sea."""

    model: str = "regular"
    amplitude: float = 8.0
    frequency: float = 0.03
    phase: float = 0.0
    jonswap_hs_force: float = 8.0
    jonswap_peak_frequency: float = 0.03
    jonswap_gamma: float = 3.3
    jonswap_components: int = 64


@dataclass(frozen=True)
class ScenarioConfig:
    """One scenario: reference step, which exogenous inputs are on, duration and evaluation window."""

    name: str
    reference: float
    duration: float
    window: float
    wave: WaveConfig | None
    noise_std: float

    def samples(self, dt: float) -> int:
        """Number of samples N on the grid t_k = k dt, k = 0 … N-1 (both ends included)."""
        return round(self.duration / dt) + 1


@dataclass(frozen=True)
class ControllerSpec:
    """A named controller preset: a law name and its parameters."""

    name: str
    law: str
    params: Mapping[str, float]
    source: str | None = None


@dataclass(frozen=True)
class SilConfig:
    """Everything the offline tools and the nodes read from config/."""

    plant: PlantConfig
    scenarios: Mapping[str, ScenarioConfig]
    controllers: Mapping[str, ControllerSpec]
    files: tuple[str, ...] = ()

    def scenario(self, name: str) -> ScenarioConfig:
        """Look up a scenario; unknown names list the valid ones."""
        if name not in self.scenarios:
            raise UnknownNameError("scenario", name, list(self.scenarios))
        return self.scenarios[name]

    def controller(self, name: str) -> ControllerSpec:
        """Look up a controller preset; unknown names list the valid ones."""
        if name not in self.controllers:
            raise UnknownNameError("controller preset", name, list(self.controllers))
        return self.controllers[name]


def plant_from_table(table: ParameterTable) -> PlantConfig:
    """Build and validate the plant section (``plant.*``)."""
    read = _Reader(table)
    num = read.numbers("plant.thruster_num")
    den = read.numbers("plant.thruster_den")
    if den[0] == 0:
        raise read.error("plant.thruster_den", "leading coefficient must be non-zero")
    if len(num) > len(den):
        raise read.error("plant.thruster_num", "T(s) must be proper (numerator degree <= denominator degree)")
    nonlinear = NonlinearConfig(
        enabled=read.boolean("plant.nonlinear.enabled", False),
        added_mass=read.number("plant.nonlinear.added_mass", 0.0, non_negative=True),
        linear_drag=read.number("plant.nonlinear.linear_drag", 0.0, non_negative=True),
        quadratic_drag=read.number("plant.nonlinear.quadratic_drag", 0.0, non_negative=True),
    )
    actuator = ActuatorConfig(
        saturation_enabled=read.boolean("plant.actuator.saturation_enabled", False),
        max_force=read.number("plant.actuator.max_force", 51.5),
        min_force=read.number("plant.actuator.min_force", -39.9),
        deadband=read.number("plant.actuator.deadband", 0.0, non_negative=True),
        rate_limit=read.number("plant.actuator.rate_limit", 0.0, non_negative=True),
    )
    if actuator.min_force >= actuator.max_force:
        raise read.error("plant.actuator.min_force", "must be below plant.actuator.max_force")
    plant = PlantConfig(
        mass=read.number("plant.mass", positive=True),
        thruster_num=num,
        thruster_den=den,
        rate_hz=read.number("plant.rate_hz", 200.0, positive=True, maximum=MAX_RATE_HZ),
        nonlinear=nonlinear,
        actuator=actuator,
    )
    read.refuse_unknown("plant.")
    return plant


def wave_from_table(table: ParameterTable, prefix: str = "wave") -> WaveConfig:
    """Build and validate the wave settings under ``prefix``; a key there that is not one is refused."""
    read = _Reader(table)
    wave = _wave(read, prefix)
    read.refuse_unknown(f"{prefix}.")
    return wave


def _wave(read: _Reader, prefix: str) -> WaveConfig:
    model = read.string(f"{prefix}.model", "regular")
    if model not in ("regular", "jonswap"):
        raise read.error(f"{prefix}.model", f"unknown wave model '{model}'; valid: jonswap, regular")
    components = read.number(
        f"{prefix}.jonswap_components", 64, positive=True, maximum=MAX_JONSWAP_COMPONENTS
    )
    if components != int(components):
        raise read.error(f"{prefix}.jonswap_components", "must be a whole number")
    return WaveConfig(
        model=model,
        amplitude=read.number(f"{prefix}.amplitude", 8.0, non_negative=True),
        frequency=read.number(f"{prefix}.frequency", 0.03, positive=True),
        phase=read.number(f"{prefix}.phase", 0.0),
        jonswap_hs_force=read.number(f"{prefix}.jonswap_hs_force", 8.0, non_negative=True),
        jonswap_peak_frequency=read.number(f"{prefix}.jonswap_peak_frequency", 0.03, positive=True),
        jonswap_gamma=read.number(f"{prefix}.jonswap_gamma", 3.3, positive=True),
        jonswap_components=int(components),
    )


def scenarios_from_table(table: ParameterTable) -> dict[str, ScenarioConfig]:
    """Build every scenario listed in ``scenario_names``; a key no scenario reads is refused."""
    read = _Reader(table)
    names = read.strings("scenario_names")
    reference = read.number("reference.step")
    wave = _wave(read, "wave")
    noise_std = read.number("noise.std", non_negative=True)
    scenarios: dict[str, ScenarioConfig] = {}
    for name in names:
        key = f"scenarios.{name}"
        if not any(k.startswith(key + ".") for k in table):
            raise ConfigError(
                "listed in scenario_names but not defined", source=read.source("scenario_names"), key=key
            )
        duration = read.number(f"{key}.duration", positive=True, maximum=MAX_DURATION_S)
        window = read.number(f"{key}.window", duration, positive=True)
        if window > duration + 1e-12:
            raise read.error(
                f"{key}.window", f"evaluation window {window:g} s exceeds the duration {duration:g} s"
            )
        overrides_wave = any(k.startswith(f"{key}.wave.") for k in table)
        scenario_wave = _wave(read, f"{key}.wave") if overrides_wave else wave
        scenario_noise_std = read.number(f"{key}.noise_std", noise_std, non_negative=True)
        scenarios[name] = ScenarioConfig(
            name=name,
            reference=read.number(f"{key}.reference", reference),
            duration=duration,
            window=window,
            wave=scenario_wave if read.boolean(f"{key}.wave_enabled") else None,
            noise_std=scenario_noise_std if read.boolean(f"{key}.noise_enabled") else 0.0,
        )
    unlisted = sorted(k for k in table if k.startswith("scenarios.") and k.split(".")[1] not in names)
    if unlisted:
        raise ConfigError(
            f"defined but not in scenario_names; listed: {', '.join(names)}",
            source=read.source(unlisted[0]),
            key=".".join(unlisted[0].split(".")[:2]),
        )
    for prefix in ("reference.", "wave.", "noise.", *(f"scenarios.{name}." for name in names)):
        read.refuse_unknown(prefix)
    return scenarios


def controllers_from_table(table: ParameterTable) -> dict[str, ControllerSpec]:
    """Build every preset listed in ``controller_names``: a known law and numeric parameters it accepts."""
    read = _Reader(table)
    names: list[str] = []
    for name in read.strings("controller_names"):
        if name not in names:
            names.append(name)
    presets: dict[str, ControllerSpec] = {}
    for name in names:
        prefix = f"controllers.{name}."
        keys = [k for k in table if k.startswith(prefix)]
        if not keys:
            raise ConfigError(
                "listed in controller_names but not defined",
                source=read.source("controller_names"),
                key=f"controllers.{name}",
            )
        law = read.string(prefix + "law")
        params = {k[len(prefix) :]: read.number(k) for k in keys if k != prefix + "law"}
        source = read.source(prefix + "law")
        try:
            check_parameter_names(law, params, name)
        except (DesignError, UnknownNameError) as error:
            raise ConfigError(str(error), source=source, key=f"controllers.{name}") from None
        presets[name] = ControllerSpec(name=name, law=law, params=params, source=source)
    return presets


def merge_name_lists(tables: Sequence[ParameterTable], key: str) -> list[str]:
    """Union of a name-list parameter over already-read files, in order (extra preset files add names)."""
    names: list[str] = []
    for table in tables:
        value = table[key].value if key in table else None
        if isinstance(value, list):
            names += [v for v in value if isinstance(v, str) and v not in names]
    return names


def config_from_table(table: ParameterTable, *, files: Sequence[str] = ()) -> SilConfig:
    """Build and validate a SilConfig from flattened parameters (presets not designed)."""
    return SilConfig(
        plant=plant_from_table(table),
        scenarios=scenarios_from_table(table),
        controllers=controllers_from_table(table),
        files=tuple(files),
    )


def config_from_mapping(params: Mapping[str, Any], source: str = "ROS parameters") -> SilConfig:
    """Build a SilConfig from a nested ``ros__parameters`` mapping (what the nodes hold as parameters).

    Dotted keys (``plant.mass``) and nested mappings are both accepted.
    """
    table: ParameterTable = {}
    _flatten("", params, source, table)
    return config_from_table(table, files=(source,))


def load_config(
    paths: Sequence[Path | str] | None = None,
    *,
    extra: Sequence[Path | str] = (),
) -> SilConfig:
    """Load and validate the package config (or ``paths``), then ``extra`` files such as tuned presets.

    Later files override earlier ones key by key; ``controller_names`` and ``scenario_names`` are
    merged so that an extra preset file adds presets instead of hiding the built-in ones. The presets
    are read, not designed (``surge_sil.core.controllers.validate_designs`` does that).
    """
    files = [Path(p) for p in (paths if paths is not None else default_config_files())] + [
        Path(p) for p in extra
    ]
    tables = [read_parameter_file(path) for path in files]  # each file parsed once
    table: ParameterTable = {}
    for one in tables:
        table.update(one)
    for key in ("controller_names", "scenario_names"):
        merged = merge_name_lists(tables, key)
        if merged:
            table[key] = Parameter(merged, table[key].source)
    _refuse_short_namespace_misses(table)
    return config_from_table(table, files=[str(f) for f in files])
