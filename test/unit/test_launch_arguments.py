"""launch/sil.launch.py's checks and wiring, in pure Python (CI has no `launch`; the launch file calls these).

Every bad argument is refused before any node starts, named with what is wrong, all in one line; good
arguments give the RunSpec ``surge-sil run`` builds, and each node gets the parameters of the one table.
"""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import pytest

from surge_sil.core.config import default_config_files, load_config
from surge_sil.graph.launch_arguments import (
    LAUNCH_ARGUMENTS,
    LaunchArgumentError,
    error_lines,
    exit_reason,
    launch_environment,
    launch_parameters,
    run_spec_from_arguments,
)
from surge_sil.graph.launcher import (
    EXTERNAL_CONTROLLER,
    FASTDDS_PROFILE,
    LOCKSTEP_LOOKAHEAD,
    LOCKSTEP_TICK_PERIOD,
    NODES,
    RunSpec,
    node_parameters,
)
from surge_sil.interface import TOPIC_CLOCK, TOPIC_LOCKSTEP_TICKS

FILES = tuple(default_config_files())


def spec_of(tmp_path: Path, **values: str) -> RunSpec:
    """The RunSpec of these launch arguments (bag in tmp_path unless given)."""
    return run_spec_from_arguments({"bag": str(tmp_path / "bag"), **values}, FILES)


def refusal(tmp_path: Path, **values: str) -> str:
    """The one-line message the arguments are refused with."""
    with pytest.raises(LaunchArgumentError) as caught:
        spec_of(tmp_path, **values)
    message = str(caught.value)
    assert message.startswith("invalid launch arguments: ") and "\n" not in message
    return message


def test_the_defaults_are_the_runs_defaults(tmp_path: Path) -> None:
    spec = spec_of(tmp_path)
    assert (spec.scenario, spec.controller, spec.seed, spec.mode) == ("noise_wave", "mrc", 0, "lockstep")
    assert spec.nodes == NODES and spec.duration is None and spec.bag == tmp_path / "bag"
    assert {argument.name for argument in LAUNCH_ARGUMENTS} >= {"controller", "scenario", "seed", "bag"}


@pytest.mark.parametrize(
    ("values", "expected"),
    [
        ({"controller": "bogus"}, "controller:=bogus: unknown controller; valid: mrc"),
        ({"scenario": "nope"}, "scenario:=nope: unknown scenario 'nope'"),
        ({"seed": "-1"}, "seed:=-1: must be an integer >= 0"),
        ({"seed": "abc"}, "seed:=abc: not an integer"),
        ({"seed": "1.5"}, "seed:=1.5: not an integer"),
        ({"mode": "fast"}, "mode:=fast: valid: lockstep, realtime"),
        ({"duration": "-3"}, "duration:=-3: must be a number of seconds > 0"),
        ({"duration": "nan"}, "duration:=nan: must be a number of seconds > 0"),
        ({"duration": "ten"}, "duration:=ten: not a number"),
        ({"controller": "external", "controller_label": " "}, "controller_label:=: must not be empty"),
    ],
)
def test_a_bad_argument_is_named_with_what_is_wrong(tmp_path: Path, values: dict, expected: str) -> None:
    assert expected in refusal(tmp_path, **values)


def test_an_existing_bag_is_refused_and_every_problem_is_in_the_one_line(tmp_path: Path) -> None:
    (tmp_path / "bag").mkdir()
    message = refusal(tmp_path, seed="abc", controller="bogus")
    assert "bag:=" in message and "exists already" in message
    assert "seed:=abc" in message and "controller:=bogus" in message


def test_readers_of_your_own_are_waited_for_as_surge_sil_run_waits_for_them(tmp_path: Path) -> None:
    """wait_for_reader:= gives the spec --wait-for-reader gives: the publishers wait for one more reader."""
    plain = launch_parameters(spec_of(tmp_path))
    spec = spec_of(tmp_path, wait_for_reader=f" /surge/true_speed, {TOPIC_CLOCK},/surge/true_speed")
    assert spec.outside_readers == {"/surge/true_speed": 2, TOPIC_CLOCK: 1}
    waiting = launch_parameters(spec)["plant_node"]
    assert waiting["expected_subscribers"] == plain["plant_node"]["expected_subscribers"] + 2
    assert waiting["expected_clock_subscribers"] == plain["plant_node"]["expected_clock_subscribers"] + 1
    assert "wait_for_reader:=/nope: unknown topic '/nope'" in refusal(tmp_path, wait_for_reader="/nope")
    external = refusal(tmp_path, controller=EXTERNAL_CONTROLLER, wait_for_reader="/surge/thrust_cmd")
    assert "cannot wait for a reader of /surge/thrust_cmd" in external


def test_the_external_mode_starts_no_controller_node_and_records_the_label(tmp_path: Path) -> None:
    spec = spec_of(tmp_path, controller=EXTERNAL_CONTROLLER, controller_label="my_pi", scenario="nominal")
    assert "controller_node" not in spec.nodes and spec.external_controller
    recorder = launch_parameters(spec)["recorder_node"]
    assert recorder["controller"] == "my_pi"
    assert json.loads(recorder["controller_params"]) == {"law": EXTERNAL_CONTROLLER}


def test_each_node_gets_the_shared_and_its_own_sections_of_the_one_table(tmp_path: Path) -> None:
    """What the launch file passes is exactly node_parameters' (shared sections, then the node's own)."""
    spec = spec_of(tmp_path, scenario="nominal", seed="7", duration="3.5", mode="realtime")
    table = node_parameters(spec, report_file=None)
    shared = {k: v for key, section in table.items() if key not in NODES for k, v in section.items()}
    assert shared  # every node's section (use_sim_time, scenario, name lists)
    given = launch_parameters(spec)
    assert set(given) == set(NODES)
    for name in NODES:
        assert given[name] == {**shared, **table[name]}
    assert given["sensor_node"]["seed"] == 7 and given["plant_node"]["mode"] == "realtime"
    assert given["plant_node"]["duration"] == 3.5


def test_a_launch_bag_carries_the_run_metadata_surge_sil_run_writes(tmp_path: Path) -> None:
    """Window, dt, reference and the preset's parameters: analyze then scores a launch bag like a run's."""
    spec = spec_of(tmp_path, scenario="nominal", controller="imc")
    recorder = launch_parameters(spec)["recorder_node"]
    config = load_config(FILES)
    preset = config.controller("imc")
    assert float(recorder["window"]) == config.scenario("nominal").window
    assert recorder["dt"] == config.plant.dt and recorder["expected_samples"] == spec.samples
    assert json.loads(recorder["controller_params"]) == {"law": preset.law, **preset.params}
    assert {"reference", "discretization", "mode", "seed", "scenario", "version"} <= set(recorder)


def test_a_failing_nodes_reason_is_its_last_error_line_or_the_signal() -> None:
    """What the launch file quotes when a node exits non-zero (its stderr, colour codes stripped)."""
    text = (
        "\x1b[0m[INFO] [1.0] [controller_node]: starting\x1b[0m\n"
        "controller_node: error: unknown controller 'bogus'; valid: mrc\n"
        "[INFO] [2.0] [controller_node]: bye\n"
    )
    (line,) = error_lines(text)
    assert line == "controller_node: error: unknown controller 'bogus'; valid: mrc"
    assert exit_reason(7, line) == line
    assert exit_reason(-9, None) == "killed by SIGKILL"
    assert exit_reason(2, None) == "no error line on stderr"


def test_the_recorder_waits_for_writers_this_package_does_not_run_in_lockstep_only(tmp_path: Path) -> None:
    """A user's controller waits for no reader; the recorder then holds t = 0 through its /clock reader."""

    def waits(spec: RunSpec) -> bool:
        return node_parameters(spec, report_file=None)["recorder_node"]["wait_for_publishers"]

    assert not waits(spec_of(tmp_path))  # every writer is ours and waits for the recorder itself
    assert waits(spec_of(tmp_path, controller="external"))
    assert not waits(spec_of(tmp_path, controller="external", mode="realtime"))  # no lockstep t = 0 to hold
    own_command = replace(spec_of(tmp_path), executables={"controller_node": ["my_controller"]})
    assert waits(own_command)


def test_with_a_users_controller_the_reference_starts_only_once_its_first_samples_are_acknowledged(
    tmp_path: Path,
) -> None:
    """A user's controller holds the latest reference, so r_0 must be there by t = 0; ours waits for it."""

    def acked(spec: RunSpec) -> bool:
        return node_parameters(spec, report_file=None)["reference_node"]["start_when_acked"]

    assert not acked(spec_of(tmp_path))  # controller_node takes r_k by stamp
    assert acked(spec_of(tmp_path, controller="external"))
    assert acked(replace(spec_of(tmp_path), executables={"controller_node": ["my_controller"]}))
    assert not acked(spec_of(tmp_path, controller="external", mode="realtime"))  # no lookahead in real time


def test_in_lockstep_the_packages_sources_keep_their_lookahead_by_the_plants_sparse_ticks(
    tmp_path: Path,
) -> None:
    """Wave and reference read the plant's ticks, which t = 0 waits for; a user's source reads /clock."""

    def wiring(spec: RunSpec) -> tuple:
        table = node_parameters(spec, report_file=None)
        plant = table["plant_node"]
        ticks = {name: table[name]["tick_topic"] for name in ("wave_node", "reference_node")}
        counts = plant["tick_period"], plant["expected_tick_subscribers"], plant["expected_clock_subscribers"]
        return ticks, counts, {table[name]["lookahead"] for name in ticks}

    ticked = dict.fromkeys(("wave_node", "reference_node"), TOPIC_LOCKSTEP_TICKS)
    assert LOCKSTEP_LOOKAHEAD >= 2 * LOCKSTEP_TICK_PERIOD  # a tick's worth out before the consumer needs it
    # /clock: only the recorder is left to wait for
    assert wiring(spec_of(tmp_path)) == (ticked, (LOCKSTEP_TICK_PERIOD, 2, 1), {LOCKSTEP_LOOKAHEAD})
    clock = dict.fromkeys(ticked, TOPIC_CLOCK)
    assert wiring(spec_of(tmp_path, mode="realtime")) == (clock, (0, 0, 3), {0})
    users_wave = replace(spec_of(tmp_path), executables={"wave_node": ["my_wave"]})
    mixed = {"wave_node": TOPIC_CLOCK, "reference_node": TOPIC_LOCKSTEP_TICKS}
    assert wiring(users_wave) == (mixed, (LOCKSTEP_TICK_PERIOD, 1, 2), {LOCKSTEP_LOOKAHEAD})


def test_the_launch_gives_its_nodes_the_profile_surge_sil_run_gives_unless_the_user_set_one(
    tmp_path: Path,
) -> None:
    config_dir = tmp_path / "config"
    config_dir.mkdir()
    (config_dir / FASTDDS_PROFILE).write_text("<profiles/>")
    profile = str(config_dir / FASTDDS_PROFILE)
    added = launch_environment({"ROS_DOMAIN_ID": "7"}, config_dir)
    assert added == {"FASTRTPS_DEFAULT_PROFILES_FILE": profile, "PYTHONUNBUFFERED": "1"}
    own = {"FASTRTPS_DEFAULT_PROFILES_FILE": "/mine.xml", "PYTHONUNBUFFERED": "1"}
    assert launch_environment(own, config_dir) == {}  # a profile of the user's stays theirs
    cyclone = {"RMW_IMPLEMENTATION": "rmw_cyclonedds_cpp"}
    assert launch_environment(cyclone, config_dir) == {"PYTHONUNBUFFERED": "1"}
    assert "FASTRTPS_DEFAULT_PROFILES_FILE" not in launch_environment({}, tmp_path)  # no profile installed
