"""An on-disk cache of constraint sets, keyed by a hash of every input.

The key hashes the set's name, every field of the limits and of the set options (exact
float reprs), and the source of every module that computes sets, so a changed input or
a changed algorithm never reads a stale result. Entries are ``.npz`` files written
atomically (temporary file, then rename); an unreadable entry is recomputed and
replaced, and the caller is told (``CachedSet.note``).

The directory is ``$FBMPC_GS_CACHE`` if set, else ``$XDG_CACHE_HOME/fbmpc-groundstation``,
else ``~/.cache/fbmpc-groundstation``.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

import controllers
from controllers.constraint_sets import SetOptions, build_constraint_set
from controllers.limits import InputLimits
from controllers.polytope import Polytope

_SET_MODULES = (
    "approximation.py",
    "boxes.py",
    "constraint_sets.py",
    "flatness.py",
    "input_sets.py",
    "inscribed.py",
    "limits.py",
    "polytope.py",
    "zonotope.py",
)
_FORMAT = 1


@dataclass(frozen=True)
class CachedSet:
    """A constraint set and how it was obtained.

    Attributes
    ----------
    polytope
        The set.
    compute_time_s
        Wall time of the computation that produced it (when it was first computed).
    cached
        Whether it was read from the cache.
    path
        The cache entry.
    note
        Anything the caller should tell the user (e.g. a corrupt entry was replaced).
    """

    polytope: Polytope
    compute_time_s: float
    cached: bool
    path: Path
    note: str = ""


def default_cache_dir() -> Path:
    """The user cache directory (see the module docstring)."""
    if explicit := os.environ.get("FBMPC_GS_CACHE"):
        return Path(explicit)
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "fbmpc-groundstation"


def cache_key(name: str, limits: InputLimits, options: SetOptions) -> str:
    """Hex SHA-256 of every input of the set and of the code that computes it."""
    digest = hashlib.sha256()
    spec = {
        "format": _FORMAT,
        "name": name,
        "limits": {k: repr(v) for k, v in dataclasses.asdict(limits).items()},
        "options": repr(dataclasses.astuple(options)),
    }
    digest.update(json.dumps(spec, sort_keys=True).encode())
    package = Path(controllers.__file__).parent
    for module in _SET_MODULES:
        digest.update((package / module).read_bytes())
    return digest.hexdigest()


def cached_constraint_set(
    name: str,
    limits: InputLimits,
    options: SetOptions,
    cache_dir: Path | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> CachedSet:
    """The set ``name`` from the cache, or computed (and stored) when absent or unreadable."""
    cache_dir = default_cache_dir() if cache_dir is None else cache_dir
    path = cache_dir / f"{name}-{cache_key(name, limits, options)[:32]}.npz"
    note = ""
    if path.exists():
        try:
            return _read(path)
        except (OSError, ValueError, KeyError) as exc:
            note = f"cache entry {path} was unreadable ({exc}); recomputed"
    start = time.perf_counter()
    polytope = build_constraint_set(name, limits, options=options, progress=progress)
    elapsed = time.perf_counter() - start
    try:
        _write(path, polytope, elapsed)
    except OSError as exc:
        note = f"could not write the cache entry {path} ({exc}); the set was computed"
    return CachedSet(polytope, elapsed, False, path, note)


def _read(path: Path) -> CachedSet:
    with np.load(path, allow_pickle=False) as data:
        polytope = Polytope(
            A=data["A"], b=data["b"], vertices=data["vertices"], volume=float(data["volume"])
        )
        elapsed = float(data["compute_time_s"])
    return CachedSet(polytope, elapsed, True, path)


def _write(path: Path, polytope: Polytope, elapsed: float) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as handle:
            np.savez(
                handle,
                A=polytope.A,
                b=polytope.b,
                vertices=polytope.vertices,
                volume=polytope.volume,
                compute_time_s=elapsed,
            )
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
