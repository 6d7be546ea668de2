"""A disk cache of sampled systems, so that a node's start needs no scipy: the bytes scipy computed once.

Importing ``scipy.linalg`` costs ~0.25 s of CPU (most of it scipy's array-API layer importing numpy's
testing, f2py and masked-array modules), and the plant and controller nodes need it only to sample their
systems at their start, the same few systems run after run. ``SampledCache`` keeps each result under a
SHA-256 of everything it depends on: the method, ``dt`` and the exact bytes of the realisation, numpy's
version, the installed scipy's ``version.py`` and the CPU model (OpenBLAS picks its kernels by CPU). A hit
returns the stored bytes, so it is bit for bit what scipy computed and lockstep bags stay byte-identical.

Only node processes use it (``nodes.base.run_node``); offline tools sample directly. The files are the
package's disk cache (core.disk_cache: checked on read, written atomically, capped, switched off by an
empty ``$SURGE_SIL_CACHE_DIR``); a stored result that does not have the expected shapes is a miss too.
"""

from __future__ import annotations

import hashlib
import importlib.util
import os
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from surge_sil.core.disk_cache import cache_dir, read_entry, write_entry
from surge_sil.core.lti import Sampler, StateSpace

__all__ = ["FORMAT", "SampledCache", "default_cache_dir"]

#: Sub-directory of the format below: a new format gets a new one, and old files are never misread.
FORMAT = "sampled-v1"


def default_cache_dir(env: Mapping[str, str] = os.environ) -> Path | None:
    """The cache directory ``env`` names (None: switched off by an empty $SURGE_SIL_CACHE_DIR)."""
    return cache_dir(FORMAT, env)


class SampledCache:
    """Sampled systems stored in ``directory``, keyed by everything the result depends on."""

    def __init__(self, directory: Path) -> None:
        self.directory = directory
        self._environment = _environment_identity()

    @classmethod
    def from_environment(cls, env: Mapping[str, str] = os.environ) -> SampledCache | None:
        """The cache in ``default_cache_dir(env)``; None when switched off."""
        directory = default_cache_dir(env)
        return cls(directory) if directory is not None else None

    def sampled(self, system: StateSpace, dt: float, method: str, sample: Sampler) -> StateSpace:
        """``sample(system, dt, method)``: the stored bytes when they are there, else computed and stored."""
        key = self._key(system, dt, method)
        path = self.directory / f"{key}.bin"
        stored = _read(path, key, [m.shape for m in (system.a, system.b, system.c, system.d)])
        if stored is not None:
            return StateSpace(*stored, dt)
        result = sample(system, dt, method)
        matrices = (result.a, result.b, result.c, result.d)
        if all(m.dtype == np.float64 for m in matrices):
            body = b"".join(np.ascontiguousarray(m, dtype="<f8").tobytes() for m in matrices)
            write_entry(path, key, body, {"shapes": [list(m.shape) for m in matrices]})
        return result

    def _key(self, system: StateSpace, dt: float, method: str) -> str:
        digest = hashlib.sha256(f"{FORMAT}\n{self._environment}\n{method}\n{float(dt).hex()}\n".encode())
        for matrix in (system.a, system.b, system.c, system.d):
            digest.update(f"{matrix.dtype.str}{matrix.shape}".encode())
            digest.update(np.ascontiguousarray(matrix).tobytes())
        return digest.hexdigest()


def _read(path: Path, key: str, shapes: list[tuple[int, ...]]) -> tuple[np.ndarray, ...] | None:
    """The four matrices of a stored result that checks out (sampling keeps every shape), else None."""
    entry = read_entry(path, key)
    if entry is None:
        return None
    header, body = entry
    try:
        if [tuple(shape) for shape in header["shapes"]] != shapes:
            return None
    except (KeyError, TypeError):
        return None
    sizes = [int(np.prod(shape)) for shape in shapes]
    if sum(sizes) * 8 != len(body):
        return None
    values = np.frombuffer(body, dtype="<f8")
    ends = np.cumsum(sizes)
    return tuple(
        np.array(values[end - size : end].reshape(shape), dtype=np.float64)
        for end, size, shape in zip(ends, sizes, shapes, strict=True)
    )


def _environment_identity() -> str:
    """What else a result depends on: numpy's version, the scipy installed (found, not imported), the CPU."""
    parts = [f"numpy {np.__version__}"]
    spec = importlib.util.find_spec("scipy")
    for location in (spec.submodule_search_locations or []) if spec is not None else []:
        version = Path(location) / "version.py"
        try:
            parts.append(f"scipy {location} {hashlib.sha256(version.read_bytes()).hexdigest()}")
        except OSError:
            parts.append(f"scipy {location}")
    try:
        with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as cpuinfo:
            parts += [line.strip() for line in cpuinfo if line.startswith("model name")][:1]
    except OSError:
        pass
    return "\n".join(parts)
