"""What `surge-sil run` hands its node processes: the package's Fast DDS profile, never over the user's."""

from __future__ import annotations

import xml.etree.ElementTree as ElementTree
from pathlib import Path

import pytest

from surge_sil.graph.launcher import FASTDDS_PROFILE_VARIABLES, fastdds_profile, node_environment

PROFILE = Path("/opt/surge_sil/fastdds_sil.xml")
NAMESPACE = {"dds": "http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"}


def test_nodes_get_the_profile_unbuffered_and_the_rest_of_the_environment_unchanged() -> None:
    base = {"ROS_DOMAIN_ID": "7", "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "PATH": "/bin"}
    env = node_environment(base, PROFILE)
    assert env == {**base, "PYTHONUNBUFFERED": "1", "FASTRTPS_DEFAULT_PROFILES_FILE": str(PROFILE)}
    assert base == {"ROS_DOMAIN_ID": "7", "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "PATH": "/bin"}


@pytest.mark.parametrize("variable", FASTDDS_PROFILE_VARIABLES)
def test_a_profile_the_user_set_is_kept(variable: str) -> None:
    env = node_environment({variable: "/home/me/my_profile.xml"}, PROFILE)
    assert env[variable] == "/home/me/my_profile.xml"
    assert str(PROFILE) not in env.values()


@pytest.mark.parametrize("rmw", ["rmw_cyclonedds_cpp", "rmw_connextdds"])
def test_other_rmw_implementations_get_no_fastdds_profile(rmw: str) -> None:
    env = node_environment({"RMW_IMPLEMENTATION": rmw}, PROFILE)
    assert not any(name in env for name in FASTDDS_PROFILE_VARIABLES)


def test_explicit_fastrtps_and_missing_profile() -> None:
    assert node_environment({"RMW_IMPLEMENTATION": "rmw_fastrtps_cpp"}, PROFILE)[
        "FASTRTPS_DEFAULT_PROFILES_FILE"
    ] == str(PROFILE)
    assert not any(name in node_environment({}, None) for name in FASTDDS_PROFILE_VARIABLES)


def test_the_package_profile_sets_two_reliable_writer_timings_and_the_announcement_period() -> None:
    profile = fastdds_profile()
    assert profile is not None and profile.name == "fastdds_sil.xml"
    root = ElementTree.parse(profile).getroot()
    writers = root.findall("dds:data_writer", NAMESPACE)
    assert [w.get("is_default_profile") for w in writers] == ["true"]
    assert [child.tag.split("}")[1] for child in root] == ["participant", "data_writer"]  # no transport
    (participant,) = root.findall("dds:participant", NAMESPACE)
    assert participant.get("is_default_profile") == "true"
    settings = [element.tag.split("}")[1] for element in participant.iter()]
    # one discovery timing: no discovery range, peers, domain or lease of ours (a robot needs the network)
    assert settings == [
        "participant",
        "rtps",
        "builtin",
        "discovery_config",
        "leaseAnnouncement",
        "sec",
        "nanosec",
    ]
    announcement = participant.find(".//dds:leaseAnnouncement", NAMESPACE)
    assert int(announcement.findtext("dds:sec", namespaces=NAMESPACE)) == 0
    assert int(announcement.findtext("dds:nanosec", namespaces=NAMESPACE)) == 250_000_000
    times = writers[0].find("dds:times", NAMESPACE)
    assert [child.tag.split("}")[1] for child in writers[0]] == ["times"]
    timings = {}
    for timing in times:
        seconds = int(timing.findtext("dds:sec", namespaces=NAMESPACE))
        nanoseconds = int(timing.findtext("dds:nanosec", namespaces=NAMESPACE))
        timings[timing.tag.split("}")[1]] = seconds + nanoseconds / 1e9
    assert timings == {"heartbeatPeriod": 0.05, "nackSupressionDuration": 0.05}
