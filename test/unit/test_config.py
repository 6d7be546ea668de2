"""Configuration: the shipped files load, impossible values are refused naming file and key."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from surge_sil.core.config import CONFIG_FILES, config_from_mapping, default_config_dir, load_config
from surge_sil.core.controllers import validate_designs
from surge_sil.core.errors import ConfigError


def copy_config(tmp_path: Path, edit) -> list[Path]:
    """The shipped config with one edit applied to the parsed parameters of the named file."""
    paths = []
    for name in CONFIG_FILES:
        document = yaml.safe_load((default_config_dir() / name).read_text())
        edit(name, document["/**"]["ros__parameters"])
        path = tmp_path / name
        path.write_text(yaml.safe_dump(document))
        paths.append(path)
    return paths


def test_shipped_config_loads():
    config = load_config()
    assert list(config.controllers) == ["mrc", "mrc_r", "imc", "pid_pso", "pid_de", "pid_woa"]
    assert list(config.scenarios) == ["nominal", "noise", "wave", "noise_wave"]
    assert config.plant.dt == 0.005 and config.plant.dt_ns == 5_000_000
    assert config.scenario("nominal").window == 8.0 and config.scenario("noise_wave").window == 50.0
    assert config.scenario("noise").wave is None and config.scenario("noise").noise_std == 0.12


def _set(file, path, value):
    def edit(name, params):
        if name == file:
            node = params
            for key in path[:-1]:
                node = node[key]
            node[path[-1]] = value

    return edit


@pytest.mark.parametrize(
    ("file", "path", "value", "key", "fragment"),
    [
        ("plant.yaml", ("plant", "mass"), -2.0, "plant.mass", "must be > 0"),
        ("plant.yaml", ("plant", "rate_hz"), 0.0, "plant.rate_hz", "must be > 0"),
        ("plant.yaml", ("plant", "thruster_num"), "abc", "plant.thruster_num", "list of numbers"),
        ("controllers.yaml", ("controllers", "mrc", "tau_f"), 0.0, "controllers.mrc", "tau_f must be > 0"),
        ("controllers.yaml", ("controllers", "imc", "lambda"), -0.2, "controllers.imc", "lambda must be > 0"),
        ("controllers.yaml", ("controllers", "pid_de", "kd"), 1000.0, "controllers.pid_de", "unstable"),
        (
            "controllers.yaml",
            ("controllers", "pid_de", "law"),
            "lqr",
            "controllers.pid_de",
            "unknown controller law",
        ),
        ("scenarios.yaml", ("scenarios", "nominal", "window"), 80.0, "scenarios.nominal.window", "exceeds"),
        ("scenarios.yaml", ("noise", "std"), -1.0, "noise.std", "must be >= 0"),
    ],
)
def test_impossible_values_name_file_and_key(tmp_path, file, path, value, key, fragment):
    if path[-1] == "kd":
        edit = _set(file, ("controllers", "pid_de", "tf"), 0.005)
        paths = copy_config(tmp_path, lambda n, p: (edit(n, p), _set(file, path, value)(n, p)))
    else:
        paths = copy_config(tmp_path, _set(file, path, value))
    with pytest.raises(ConfigError) as caught:
        validate_designs(load_config(paths))
    message = str(caught.value)
    assert str(tmp_path / file) in message and f"key '{key}'" in message and re.search(fragment, message)


@pytest.mark.parametrize(
    ("path", "value", "fragment"),
    [
        (("controllers", "imc", "law"), "lqr", "unknown controller law 'lqr'; valid: imc, mrc, pid"),
        (
            ("controllers", "imc", "gain"),
            1.0,
            r"imc: unknown parameter\(s\) gain for law 'imc'; valid: lambda, order",
        ),
    ],
)
def test_law_and_parameter_names_are_refused_when_the_config_is_read(tmp_path, path, value, fragment):
    paths = copy_config(tmp_path, _set("controllers.yaml", path, value))
    with pytest.raises(ConfigError, match=fragment) as caught:
        load_config(paths)
    assert str(caught.value).startswith(f"{tmp_path / 'controllers.yaml'}, key 'controllers.imc': ")


def test_reading_the_config_designs_nothing(tmp_path):
    """An undesignable preset loads and validate_designs refuses it; loading never imports the designs."""
    config = load_config(
        copy_config(tmp_path, _set("controllers.yaml", ("controllers", "mrc", "tau_f"), 0.0))
    )
    assert config.controller("mrc").params["tau_f"] == 0.0
    with pytest.raises(ConfigError, match="key 'controllers.mrc': mrc: tau_f must be > 0"):
        validate_designs(config)
    code = (
        "import sys; from surge_sil.core.config import load_config; load_config(); "
        "print(sorted(m for m in sys.modules if m.startswith(('surge_sil.core.controllers', 'scipy'))))"
    )
    loaded = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert loaded.stdout.strip() == "[]"


def test_not_yaml_and_missing_file(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("plant: [unclosed\n")
    with pytest.raises(ConfigError, match="bad.yaml: not a readable YAML"):
        load_config([bad])
    with pytest.raises(ConfigError, match="missing.yaml: file not found"):
        load_config([tmp_path / "missing.yaml"])


def test_extra_preset_file_adds_a_preset(tmp_path):
    extra = tmp_path / "tuned.yaml"
    extra.write_text(
        yaml.safe_dump(
            {
                "/**": {
                    "ros__parameters": {
                        "controller_names": ["pid_tuned"],
                        "controllers": {
                            "pid_tuned": {"law": "pid", "kp": 100.0, "ki": 50.0, "kd": 0.0, "tf": 1.0}
                        },
                    }
                }
            }
        )
    )
    config = load_config(extra=[extra])
    assert "pid_tuned" in config.controllers and "mrc" in config.controllers


def test_config_from_mapping_accepts_dotted_ros_parameters():
    document = {}
    for name in CONFIG_FILES:
        document.update(yaml.safe_load((default_config_dir() / name).read_text())["/**"]["ros__parameters"])
    flat = {"plant.mass": 3.0}
    config = config_from_mapping(document | flat)
    assert config.plant.mass == 3.0
