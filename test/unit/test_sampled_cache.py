"""The nodes' disk cache of sampled systems: bit for bit what scipy computes, no scipy import on a hit.

A damaged, foreign, full or unwritable cache never changes a result.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from surge_sil.core import disk_cache, lti
from surge_sil.core.config import load_config
from surge_sil.core.controllers import design
from surge_sil.core.disk_cache import CACHE_DIR_VARIABLE
from surge_sil.core.lti import StateSpace, sample_system
from surge_sil.core.plant import plant_state_space
from surge_sil.core.sampled_cache import FORMAT, SampledCache, default_cache_dir

CONFIG = load_config()


def systems() -> list[tuple[StateSpace, str]]:
    """What the nodes sample: the plant (ZOH) and each preset's controller (Tustin, ZOH)."""
    plant = plant_state_space(CONFIG.plant)
    controllers = [design(spec, CONFIG.plant).realisation for spec in CONFIG.controllers.values()]
    return [(plant, "zoh"), *((c, m) for c in controllers for m in ("tustin", "zoh"))]


def same_bits(one: StateSpace, other: StateSpace) -> bool:
    return one.dt == other.dt and all(
        x.shape == y.shape and x.tobytes() == y.tobytes()
        for x, y in zip((one.a, one.b, one.c, one.d), (other.a, other.b, other.c, other.d), strict=True)
    )


def entries(directory: Path) -> list[Path]:
    return sorted(directory.glob("*.bin"))


def test_a_stored_result_is_bit_for_bit_what_scipy_computes(tmp_path: Path) -> None:
    dt = CONFIG.plant.dt
    for system, method in systems():
        direct = sample_system(system, dt, method)
        computed = SampledCache(tmp_path).sampled(system, dt, method, lti._sample)  # a miss: stored
        served = SampledCache(tmp_path).sampled(system, dt, method, _must_not_compute)  # a hit
        assert same_bits(computed, direct) and same_bits(served, direct)
    assert len(entries(tmp_path)) == len(systems())


def _must_not_compute(system: StateSpace, dt: float, method: str) -> StateSpace:
    raise AssertionError("a stored result was computed again")


def test_a_node_process_with_a_warm_cache_never_imports_scipy(tmp_path: Path) -> None:
    """What the fork server now relies on: plant and controller start without scipy once it is stored."""
    probe = (
        "import sys; from surge_sil.core import lti; from surge_sil.core.sampled_cache import SampledCache; "
        "from surge_sil.core.config import load_config; from surge_sil.core.plant import Plant; "
        "from surge_sil.core.controllers import design, discretize; "
        "lti.use_sampled_cache(SampledCache.from_environment()); c = load_config(); Plant(c.plant); "
        "discretize(design(c.controllers['mrc'], c.plant), c.plant.dt, 'tustin'); "
        "print('scipy' in sys.modules)"
    )
    env = {**os.environ, CACHE_DIR_VARIABLE: str(tmp_path)}
    runs = [
        subprocess.run([sys.executable, "-c", probe], env=env, capture_output=True, text=True, check=True)
        for _ in range(2)
    ]
    assert [run.stdout.strip() for run in runs] == ["True", "False"]  # cold: computed; warm: served


@pytest.mark.timeout(20)
@pytest.mark.parametrize(
    "damage", ["garbage", "checksum", "truncated", "other key", "other shapes", "fifo", "huge"]
)
def test_a_damaged_entry_is_a_miss_and_the_result_stays_exact(tmp_path: Path, damage: str) -> None:
    system, method = systems()[0]
    dt = CONFIG.plant.dt
    direct = sample_system(system, dt, method)
    SampledCache(tmp_path).sampled(system, dt, method, lti._sample)
    (path,) = entries(tmp_path)
    header, _, body = path.read_bytes().partition(b"\n")
    path.unlink()
    if damage == "garbage":
        path.write_bytes(os.urandom(300))
    elif damage == "checksum":
        path.write_bytes(header + b"\n" + bytes([body[0] ^ 1]) + body[1:])
    elif damage == "truncated":
        path.write_bytes(header + b"\n" + body[:-8])
    elif damage == "other key":
        path.write_bytes(header.replace(path.stem.encode(), b"0" * 64) + b"\n" + body)
    elif damage == "other shapes":
        path.write_bytes(header.replace(b"[[", b"[[1, ", 1) + b"\n" + body)
    elif damage == "fifo":
        os.mkfifo(path)  # would block a plain read forever
    else:
        path.write_bytes(header + b"\n" + body + b"\0" * disk_cache.MAX_ENTRY_BYTES)
    served = SampledCache(tmp_path).sampled(system, dt, method, lti._sample)
    assert same_bits(served, direct)


def test_a_cache_that_cannot_be_written_only_loses_the_speed_up(tmp_path: Path) -> None:
    blocked = tmp_path / "a_file"
    blocked.write_text("not a directory")
    system, method = systems()[0]
    served = SampledCache(blocked / FORMAT).sampled(system, CONFIG.plant.dt, method, lti._sample)
    assert same_bits(served, sample_system(system, CONFIG.plant.dt, method))


def test_a_full_cache_stores_nothing_more(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(disk_cache, "MAX_ENTRIES", 2)
    cache = SampledCache(tmp_path)
    for system, method in systems()[:4]:
        cache.sampled(system, CONFIG.plant.dt, method, lti._sample)
    assert len(entries(tmp_path)) == 2


def test_where_the_cache_lives_and_how_it_is_switched_off(tmp_path: Path) -> None:
    assert default_cache_dir({CACHE_DIR_VARIABLE: ""}) is None
    assert SampledCache.from_environment({CACHE_DIR_VARIABLE: ""}) is None
    assert default_cache_dir({CACHE_DIR_VARIABLE: str(tmp_path)}) == tmp_path / FORMAT
    assert default_cache_dir({"XDG_CACHE_HOME": str(tmp_path)}) == tmp_path / "surge_sil" / FORMAT
    assert default_cache_dir({}) == Path.home() / ".cache" / "surge_sil" / FORMAT


def test_without_a_cache_every_sampling_is_computed() -> None:
    """Offline tools (simulate, tune) never set one: a tuning loop's thousands of designs store nothing."""
    assert lti._cache is None
    with pytest.raises(ValueError, match="unknown sampling method 'foh'"):
        sample_system(systems()[0][0], CONFIG.plant.dt, "foh")
    assert np.isfinite(sample_system(systems()[0][0], CONFIG.plant.dt).a).all()
