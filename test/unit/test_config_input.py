"""Hostile configuration files: refused in bounded time and memory, exit 2, one line naming the file."""

from __future__ import annotations

import os
import time
from pathlib import Path

import pytest
import yaml

from surge_sil.cli import main
from surge_sil.core.config import load_config, read_parameter_file
from surge_sil.core.errors import ConfigError, SimulationError
from surge_sil.core.scenarios import exogenous
from surge_sil.errors import ExitCode
from surge_sil.tuning.errors import TuningError
from surge_sil.tuning.settings import load_settings

SIMULATE = ["simulate", "--scenario", "nominal", "--controller", "mrc"]


def parameter_file(path: Path, params: dict) -> Path:
    path.write_text(yaml.safe_dump({"/**": {"ros__parameters": params}}))
    return path


def map_alias_bomb(levels: int = 10) -> str:
    """A ~1 KB parameter file whose shared mappings flatten to 9**levels parameters."""
    lines = ["/**:", "  ros__parameters:", "    junk:"]
    lines.append("      a0: &a0 {" + ", ".join(f"k{i}: 1" for i in range(9)) + "}")
    lines += [
        f"      a{n}: &a{n} {{" + ", ".join(f"k{i}: *a{n - 1}" for i in range(9)) + "}"
        for n in range(1, levels)
    ]
    return "\n".join(lines) + "\n"


def refusal(capsys, *argv: str) -> str:
    """The one stderr line of a command that must exit 2 without a traceback."""
    assert main(list(argv)) == ExitCode.USAGE
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    return err


def test_a_mapping_alias_bomb_in_a_parameter_file_is_refused_in_milliseconds(tmp_path, capsys):
    bomb = tmp_path / "bomb.yaml"
    bomb.write_text(map_alias_bomb())
    start = time.perf_counter()
    err = refusal(capsys, *SIMULATE, "--params-file", str(bomb))
    assert time.perf_counter() - start < 5
    assert f"{bomb}: not a readable YAML file (alias '*a0' refused" in err


def test_a_list_alias_bomb_in_a_number_field_is_refused_before_any_message_is_built(tmp_path):
    levels = ["a0: &a0 [x, x, x, x, x, x, x, x, x]"]
    levels += [f"a{i}: &a{i} [{', '.join([f'*a{i - 1}'] * 9)}]" for i in range(1, 10)]
    bomb = tmp_path / "bomb.yaml"
    bomb.write_text("/**:\n  ros__parameters:\n    " + "\n    ".join(levels) + "\n    plant: {mass: *a9}\n")
    with pytest.raises(ConfigError, match="alias"):
        load_config(extra=[bomb])


def test_a_huge_list_in_a_number_field_is_shown_cut_short(tmp_path):
    extra = parameter_file(tmp_path / "long.yaml", {"plant": {"mass": ["x"] * 100_000}})
    with pytest.raises(ConfigError, match="key 'plant.mass': expected a number") as caught:
        load_config(extra=[extra])
    assert len(str(caught.value)) < 300


@pytest.mark.parametrize("kind", ["fifo", "device", "directory"])
def test_a_file_that_is_not_a_regular_file_is_refused_without_reading_it(tmp_path, capsys, kind):
    if kind == "fifo":
        path = tmp_path / "fifo.yaml"
        os.mkfifo(path)
    else:
        path = Path("/dev/zero") if kind == "device" else tmp_path
    start = time.perf_counter()
    err = refusal(capsys, *SIMULATE, "--params-file", str(path))
    assert time.perf_counter() - start < 5 and "not a regular file" in err and str(path) in err
    if kind == "fifo":  # tune --evaluate takes a .yaml path for a preset file
        assert "is a FIFO, not a regular file" in refusal(capsys, "tune", "--evaluate", str(path))


def test_a_parameter_file_over_the_size_cap_is_refused_from_its_size(tmp_path):
    big = tmp_path / "big.yaml"
    with big.open("wb") as stream:
        stream.truncate(5 * 2**20)
    with pytest.raises(ConfigError, match="too large"):
        load_config(extra=[big])


def test_a_file_that_is_not_utf8_is_refused_naming_it(tmp_path, capsys):
    binary = tmp_path / "binary.yaml"
    binary.write_bytes(b"\xff\xfe\x00garbage\x80")
    assert "binary.yaml: not a readable YAML file (not UTF-8 text" in refusal(
        capsys, *SIMULATE, "--params-file", str(binary)
    )
    assert "not UTF-8 text" in refusal(capsys, "tune", "--evaluate", str(binary))
    with pytest.raises(ConfigError, match="not UTF-8"):
        load_settings(extra=[binary])


def test_an_integer_beyond_float_range_is_refused_naming_the_key(tmp_path):
    """A node gets a string from rcl (strtol and strtod both overflow) and refuses it; so does the reader."""
    extra = parameter_file(tmp_path / "big.yaml", {"plant": {"mass": 10**400}})
    with pytest.raises(ConfigError, match="key 'plant.mass': expected a number, got '1000.*000'$"):
        load_config(extra=[extra])
    weights = parameter_file(
        tmp_path / "w.yaml", {"tuning": {"weights": {"itae": 10**400}, "budget": 10**400}}
    )
    with pytest.raises(TuningError, match="expected a finite number"):
        load_settings(extra=[weights])


def test_an_integer_longer_than_python_converts_is_refused_naming_the_key_in_milliseconds(tmp_path):
    long = tmp_path / "long.yaml"
    long.write_text("/**:\n  ros__parameters:\n    plant:\n      mass: " + "9" * 100_000 + "\n")
    started = time.perf_counter()
    with pytest.raises(ConfigError, match="long.yaml, key 'plant.mass': expected a number, got '999"):
        load_config(extra=[long])
    tiny = parameter_file(tmp_path / "tiny.yaml", {"plant": {"mass": "REPLACE"}})
    tiny.write_text(tiny.read_text().replace("REPLACE", "1e-99999999"))  # exact decimal: no 10**99999999
    with pytest.raises(ConfigError, match="key 'plant.mass': expected a number, got '1e-99999999'"):
        load_config(extra=[tiny])
    assert time.perf_counter() - started < 1.0


def test_nesting_deeper_than_the_shared_limit_is_refused_not_a_recursion_error(tmp_path):
    deep = tmp_path / "deep.yaml"
    deep.write_text("/**:\n  ros__parameters:\n    x: " + "{a: " * 995 + "1" + "}" * 995 + "\n")
    with pytest.raises(ConfigError, match="nested deeper than 32 levels"):
        load_config(extra=[deep])


@pytest.mark.parametrize(
    ("params", "key"),
    [
        ({"plant": {"mas": 5.0, "rate_hzz": 10.0}}, "plant.mas"),
        ({"scenarios": {"nominal": {"windw": 2.0}}}, "scenarios.nominal.windw"),
        ({"scenarios": {"nominal": {"wave": {"amplitde": 2.0}}}}, "scenarios.nominal.wave.amplitde"),
        ({"wave": {"modle": "jonswap"}}, "wave.modle"),
        ({"scenarios": {"nominl": {"duration": 5.0}}}, "scenarios.nominl"),
    ],
)
def test_an_unknown_key_in_a_section_the_config_reads_is_refused_listing_the_valid_ones(
    tmp_path, params, key
):
    extra = parameter_file(tmp_path / "typo.yaml", params)
    with pytest.raises(ConfigError, match="valid|listed: ") as caught:
        load_config(extra=[extra])
    assert str(caught.value).startswith(f"{extra}, key '{key}': ")


def test_a_configuration_value_in_one_nodes_section_is_refused_its_own_parameters_pass(tmp_path, capsys):
    """That node alone would run with it: the bag's metadata recorded wn 5 while the controller ran wn 6."""
    path = tmp_path / "tuned.yaml"
    sections = {
        "/**": {"ros__parameters": {"controllers": {"mrc": {"wn": 5.0}}}},
        "/controller_node": {
            "ros__parameters": {"measurement_timeout": 0.02, "controllers": {"mrc": {"wn": 6.0}}}
        },
    }
    path.write_text(yaml.safe_dump(sections))
    with pytest.raises(ConfigError, match="in section '/controller_node'.*under '/[*][*]'") as caught:
        load_config(extra=[path])
    assert caught.value.key == "controllers.mrc.wn"
    assert "key 'controllers.mrc.wn'" in refusal(capsys, *SIMULATE, "--params-file", str(path))
    assert read_parameter_file(path, "controller_node")["controllers.mrc.wn"].value == 6.0  # a node's own
    del sections["/controller_node"]["ros__parameters"]["controllers"]
    path.write_text(yaml.safe_dump(sections))  # the node's own parameters only: read by that node alone
    assert load_config(extra=[path]).controller("mrc").params["wn"] == 5.0


@pytest.mark.parametrize(
    ("parameters", "key", "meant"),
    [
        ({"contollers": {"mrc": {"wn": 6.0}}}, "contollers.mrc.wn", "controllers.mrc.wn"),
        ({"plants": {"mass": 3.0}}, "plants.mass", "plant.mass"),
        ({"scenario_name": ["nominal"]}, "scenario_name", "scenario_names"),
        ({"controlers": {"mrc": {"wn": 6.0}}}, "controlers.mrc.wn", "controllers.mrc.wn"),
        ({"nosie": {"sigma": 0.1}}, "nosie.sigma", "noise.sigma"),
    ],
)
def test_a_misspelt_configuration_key_is_refused_with_the_one_meant(tmp_path, capsys, parameters, key, meant):
    """It would set nothing: every run would go on with the default, silently."""
    path = tmp_path / "typo.yaml"
    path.write_text(yaml.safe_dump({"/**": {"ros__parameters": parameters}}))
    with pytest.raises(ConfigError, match=f"did you mean '{meant}'") as caught:
        load_config(extra=[path])
    assert caught.value.key == key
    assert f"key '{key}': unknown parameter; did you mean '{meant}'?" in refusal(
        capsys, *SIMULATE, "--params-file", str(path)
    )


def test_other_nodes_parameters_under_every_node_still_load(tmp_path):
    """A user's own node reads '/**' too: its parameters are not the configuration's to refuse."""
    path = tmp_path / "mine.yaml"
    mine = {"my_gain": 3.0, "thruster": {"port": "/dev/ttyUSB0"}, "measurement_timeout": 0.2}
    mine.update(controller_gains=[1.0, 2.0], plan={"file": "a.yaml"}, save={"dir": "/tmp"}, noisy=True)
    path.write_text(yaml.safe_dump({"/**": {"ros__parameters": mine}}))
    assert load_config(extra=[path]).controller("mrc").params == load_config().controller("mrc").params


def test_every_shipped_file_and_node_only_keys_still_load():
    config_dir = load_config().files[0].rsplit("/", 1)[0]
    load_config(extra=[f"{config_dir}/rov_dropin.yaml", f"{config_dir}/tuning.yaml"])
    load_settings()


@pytest.mark.parametrize(
    ("tuning", "key", "valid"),
    [
        ({"weights": {"itea": 5.0}}, "tuning.weights.itea", "tuning.weights.itae"),
        ({"bogus_weight_typo": 3}, "tuning.bogus_weight_typo", "tuning.budget"),
        ({"pso": {"bogus_option": 3}}, "tuning.pso.bogus_option", "tuning.pso.inertia"),
        ({"de": {"bogus_option": 3}}, "tuning.de.bogus_option", "tuning.de.recombination"),
    ],
)
def test_an_unknown_tuning_key_is_refused_listing_the_valid_ones(tmp_path, capsys, tuning, key, valid):
    weights = parameter_file(tmp_path / "w.yaml", {"tuning": tuning})
    err = refusal(capsys, "tune", "--weights", str(weights), "--budget", "60", "--no-progress")
    assert f"key '{key}': unknown parameter; valid: " in err and valid in err


@pytest.mark.parametrize(
    ("params", "key", "limit"),
    [
        ({"plant": {"rate_hz": 1e9}}, "plant.rate_hz", "must be <= 10000"),
        ({"scenarios": {"nominal": {"duration": 1e9}}}, "scenarios.nominal.duration", "must be <= 1e+07"),
        (
            {"wave": {"model": "jonswap", "jonswap_components": 1e12}},
            "wave.jonswap_components",
            "must be <= 1024",
        ),
    ],
)
def test_sizes_beyond_their_caps_are_refused_not_allocated(tmp_path, capsys, params, key, limit):
    extra = parameter_file(tmp_path / "size.yaml", params)
    err = refusal(
        capsys, "simulate", "--scenario", "wave", "--controller", "mrc", "--params-file", str(extra)
    )
    assert f"key '{key}': {limit}" in err


def test_an_offline_run_longer_than_memory_allows_is_refused(tmp_path):
    extra = parameter_file(tmp_path / "long.yaml", {"scenarios": {"nominal": {"duration": 1e7}}})
    config = load_config(extra=[extra])
    with pytest.raises(SimulationError, match="more than an offline run holds"):
        exogenous(config.scenario("nominal"), config.plant.dt, [0])


def test_a_file_of_node_sections_only_loads_and_one_of_no_parameters_says_how_to_write_it(tmp_path, capsys):
    """A user's controller_node-only file was refused (`no '/**' section`), though rcl and the nodes read it.

    A file of no section at all still is, saying how to write one.
    """
    path = tmp_path / "node_only.yaml"
    sections = {"controller_node": {"ros__parameters": {"measurement_timeout": 0.2, "my_gain": 3.0}}}
    path.write_text(yaml.safe_dump({**sections, "ns": {"plant_node": {"ros__parameters": {"x": 1}}}}))
    assert load_config(extra=[path]).controller("mrc").params == load_config().controller("mrc").params
    assert read_parameter_file(path, "controller_node")["my_gain"].value == 3.0
    assert read_parameter_file(path, "sensor_node") == {}
    sections["controller_node"]["ros__parameters"]["plant"] = {"mass": 3.0}
    path.write_text(yaml.safe_dump(sections))
    assert "in section 'controller_node'" in refusal(capsys, *SIMULATE, "--params-file", str(path))
    path.write_text(yaml.safe_dump({"plant": {"mass": 3.0}}))  # the '/**: ros__parameters:' forgotten
    assert (
        f"{path}: no 'ros__parameters' in any section (found: ['plant']); a ROS 2 parameter file sets "
        in (refusal(capsys, *SIMULATE, "--params-file", str(path)))
    )


@pytest.mark.parametrize(
    ("parameters", "key", "meant"),
    [
        ({"plnt": {"mass": 3.0}}, "plnt.mass", "plant.mass"),
        ({"wav": {"amplitude": 2.0}}, "wav.amplitude", "wave.amplitude"),
        ({"nois": {"std": 0.1}}, "nois.std", "noise.std"),
        ({"plamt": {"actuator": {"max_force": 9.0}}}, "plamt.actuator.max_force", "plant.actuator.max_force"),
    ],
)
def test_a_short_namespace_a_letter_off_before_its_key_is_refused(tmp_path, capsys, parameters, key, meant):
    """`plnt.mass` and `wav.amplitude` passed, setting nothing; `plan.file`, `wav.height` are no such miss."""
    path = parameter_file(tmp_path / "typo.yaml", parameters)
    assert f"{path}, key '{key}': unknown parameter; did you mean '{meant}'?" in refusal(
        capsys, *SIMULATE, "--params-file", str(path)
    )
    own = {"plan": {"file": "a.yaml", "rate_hz_cap": 3.0}, "save": {"dir": "/tmp"}, "wav": {"height": 2.0}}
    assert load_config(extra=[parameter_file(tmp_path / "own.yaml", own)]).plant == load_config().plant
