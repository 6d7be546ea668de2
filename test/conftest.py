"""Shared fixtures: an isolated loopback ROS 2 domain per test, and node processes that are always stopped.

Every test runs with ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST and its own ROS_DOMAIN_ID, drawn in turn
from the range in $SURGE_SIL_TEST_DOMAINS ("lo-hi", default 10-39), starting at an offset taken from
the process id so that two pytest runs side by side rarely share a domain. The nodes' cache of sampled
systems is the session's own ($SURGE_SIL_CACHE_DIR in a temporary directory).
"""

from __future__ import annotations

import itertools
import os
import signal
import subprocess
import sys
from collections.abc import Callable, Iterator, Mapping
from pathlib import Path

import pytest

from surge_sil.core.disk_cache import CACHE_DIR_VARIABLE

DOMAINS_VARIABLE = "SURGE_SIL_TEST_DOMAINS"
DEFAULT_DOMAINS = (10, 39)


def _domain_range() -> tuple[int, int]:
    text = os.environ.get(DOMAINS_VARIABLE, "")
    if not text:
        return DEFAULT_DOMAINS
    low, _, high = text.partition("-")
    return int(low), int(high or low)


_next_domain = itertools.count(os.getpid())


def next_domain_id() -> int:
    """The next ROS_DOMAIN_ID of the test range (cycling)."""
    low, high = _domain_range()
    return low + next(_next_domain) % (high - low + 1)


@pytest.fixture(scope="session", autouse=True)
def sampled_cache_dir(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Path]:
    """The nodes' cache of sampled systems for this session (cold at its first run), not the user's."""
    directory = tmp_path_factory.mktemp("sampled_cache")
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv(CACHE_DIR_VARIABLE, str(directory))
        yield directory


@pytest.fixture(autouse=True)
def ros_domain_id(monkeypatch: pytest.MonkeyPatch) -> int:
    """This test's ROS_DOMAIN_ID (also set, with LOCALHOST discovery, in os.environ for its children)."""
    domain = next_domain_id()
    monkeypatch.setenv("ROS_DOMAIN_ID", str(domain))
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    return domain


@pytest.fixture
def ros_env(ros_domain_id: int) -> dict[str, str]:
    """Environment for a child process of this test (its domain, loopback discovery)."""
    return dict(os.environ)


@pytest.fixture
def other_ros_env(ros_env: dict[str, str]) -> dict[str, str]:
    """``ros_env`` with a second domain of its own, for a second graph running beside this test's."""
    return {**ros_env, "ROS_DOMAIN_ID": str(next_domain_id())}


@pytest.fixture(scope="module")
def module_ros_env() -> dict[str, str]:
    """Environment with a domain of its own for processes a whole test module shares (expensive runs)."""
    return {
        **os.environ,
        "ROS_DOMAIN_ID": str(next_domain_id()),
        "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
    }


#: multiprocessing's helper of this pytest process (a Dask LocalCluster test starts it): it lives until
#: pytest exits with the domain of the test that started it, which the cycle of domains hands out again.
_RESOURCE_TRACKER = b"from multiprocessing.resource_tracker import main"


def processes_in_domain(domain: int) -> list[int]:
    """PIDs of live processes (other than this one and its resource tracker) with ROS_DOMAIN_ID=domain."""
    marker = f"ROS_DOMAIN_ID={domain}".encode()
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit() or int(entry.name) == os.getpid():
            continue
        try:
            stat = (entry / "stat").read_text()
            state, parent = stat[stat.rfind(")") + 2 :].split()[:2]
            if state == "Z":
                continue
            environment = (entry / "environ").read_bytes().split(b"\0")
            if int(parent) == os.getpid() and _RESOURCE_TRACKER in (entry / "cmdline").read_bytes():
                continue
        except OSError:
            continue
        if marker in environment:
            found.append(int(entry.name))
    return found


@pytest.fixture
def leftover_processes(ros_domain_id: int) -> Callable[[], list[int]]:
    """Callable listing processes still running in this test's domain (a clean run leaves none)."""
    return lambda: processes_in_domain(ros_domain_id)


@pytest.fixture
def node_processes(tmp_path: Path) -> Iterator[object]:
    """A ProcessGroup for node processes (logs in tmp_path/logs); everything is stopped at teardown."""
    from surge_sil.graph.processes import ProcessGroup

    log_dir = tmp_path / "logs"
    log_dir.mkdir()
    group = ProcessGroup(log_dir)
    try:
        yield group
    finally:
        group.close()


@pytest.fixture(scope="session")
def domain_processes() -> Callable[[int], list[int]]:
    """The ``processes_in_domain`` scan, for module-scoped runs that use ``module_ros_env``."""
    return processes_in_domain


def fastdds_segments() -> set[str]:
    """Fast DDS shared-memory segments on this machine (one per live participant; port files aside)."""
    shm = Path("/dev/shm")
    return {p.name for p in shm.glob("fastrtps_*") if "port" not in p.name} if shm.is_dir() else set()


@pytest.fixture(scope="session")
def shm_segments() -> Callable[[], set[str]]:
    """The ``fastdds_segments`` scan: what a participant that is not destroyed leaves in /dev/shm."""
    return fastdds_segments


def default_sigint() -> None:
    """``preexec_fn`` of a child a test Ctrl-Cs: SIGINT at its default, as in a terminal.

    A shell's ``cmd &`` (a suite started in the background) starts every process with SIGINT ignored,
    and Python then installs no KeyboardInterrupt handler: the signal would do nothing.
    """
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def run_surge_sil(
    *argv: str, env: Mapping[str, str] | None = None, timeout: float = 300.0, cwd: Path | None = None
) -> subprocess.CompletedProcess[str]:
    """``surge-sil ARGV`` in a child process, as a user runs it; output captured, exit code not checked."""
    return subprocess.run(
        [sys.executable, "-m", "surge_sil.cli", *argv],
        cwd=cwd,
        env=None if env is None else dict(env),
        capture_output=True,
        text=True,
        timeout=timeout,
        check=False,
    )


@pytest.fixture(scope="session")
def surge_sil() -> Callable[..., subprocess.CompletedProcess[str]]:
    """The ``run_surge_sil`` command runner (session-scoped, so module fixtures can use it too)."""
    return run_surge_sil
