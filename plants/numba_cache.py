"""Numba's on-disk cache, keyed by the compiled sources.

Numba invalidates a cached function only when its own file changes, not when a function it calls (and
inlined) changes: after editing models/imro.py alone, workers/rollout.py would load stale machine code. So the
cache lives in a directory named after a hash of every module with compiled code; any edit starts a fresh one.
NUMBA_CACHE_DIR, when set, wins.
"""
from __future__ import annotations

import functools
import hashlib
import os
from pathlib import Path

import numba

_ROOT = Path(__file__).resolve().parents[1]
_SOURCES = ("plants", "models", "workers/rollout.py")


@functools.cache
def configure() -> str | None:
    """Point numba's cache at ``<cache>/grn-control/numba/<hash>``; returns the directory (None if preset)."""
    if os.environ.get("NUMBA_CACHE_DIR"):
        return None
    digest = hashlib.sha256(numba.__version__.encode())
    for entry in _SOURCES:
        path = _ROOT / entry
        for f in sorted(path.glob("*.py")) if path.is_dir() else [path]:
            digest.update(f.name.encode())
            digest.update(f.read_bytes())
    base = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "grn-control" / "numba"
    target = base / digest.hexdigest()[:16]
    numba.config.CACHE_DIR = str(target)
    return str(target)


def kernels_cached() -> bool:
    """True when the compiled rollout is in the cache (a run then starts in about a second, not a minute)."""
    configure()
    return any(Path(numba.config.CACHE_DIR).glob("workers_*/rollout.*.nbi"))
