"""On-disk caches that let a new process start fast.

- JAX's persistent compilation cache (`enable_compilation_cache`, switched on when the
  package is imported): a new process loads the compiled solver instead of compiling it.
- `table`: arrays that depend on the flow only and cost seconds to compute (the ghost
  kernel's flux factor, the crossing probability's table), stored by a hash of what they
  depend on and of the source of the code that computes them, so an edit of that code
  never serves a stale table.

Location: $AGGFRAG_CACHE_DIR, else $XDG_CACHE_HOME/aggfrag-compare, else
~/.cache/aggfrag-compare; AGGFRAG_CACHE_DIR = "off" (or "0", "none") switches both caches
off. Where JAX_COMPILATION_CACHE_DIR is set, JAX's own setting is kept. A cache that cannot
be written is skipped silently: it only ever saves time.
"""

from __future__ import annotations

import hashlib
import json
import os
from functools import lru_cache
from pathlib import Path
from typing import Callable

import numpy as np

from compare.io import atomic_open

__all__ = ["ENV", "cache_root", "enable_compilation_cache", "table", "source_hash"]

ENV = "AGGFRAG_CACHE_DIR"
_OFF = {"off", "0", "none", "false", "no"}


def cache_root() -> Path | None:
    """The cache directory, or None when switched off."""
    value = os.environ.get(ENV)
    if value is not None:
        if value.strip().lower() in _OFF or not value.strip():
            return None
        return Path(value).expanduser()
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "aggfrag-compare"


def enable_compilation_cache() -> str | None:
    """Point JAX's persistent compilation cache at <root>/jax (every compilation cached,
    however short: the solver is a dozen compilations of ~0.3 s). Returns the directory."""
    import jax

    if os.environ.get("JAX_COMPILATION_CACHE_DIR"):
        path = os.environ["JAX_COMPILATION_CACHE_DIR"]
    else:
        root = cache_root()
        if root is None:
            return None
        path = str(root / "jax")
        jax.config.update("jax_compilation_cache_dir", path)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    return path


@lru_cache(maxsize=64)
def source_hash(*modules: str) -> str:
    """Hash of the source files of the named modules (what a table was computed with)."""
    import importlib

    h = hashlib.sha256()
    for name in modules:
        h.update(Path(importlib.import_module(name).__file__).read_bytes())
    return h.hexdigest()[:16]


def _key_hash(name: str, key: dict) -> str:
    text = json.dumps({"name": name, **key}, sort_keys=True, default=_jsonable)
    return hashlib.sha256(text.encode()).hexdigest()[:24]


def _jsonable(value):
    if isinstance(value, np.ndarray):
        return hashlib.sha256(np.ascontiguousarray(value, dtype=float).tobytes()).hexdigest()
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    raise TypeError(f"cannot key a table by {type(value).__name__}")


def table(name: str, key: dict, compute: Callable[[], dict]) -> dict:
    """compute() -> {name: array}, stored under <root>/tables by (name, key); key: a dict
    of plain values and arrays (hashed by content). Loaded instead where stored."""
    root = cache_root()
    if root is None:
        return compute()
    path = root / "tables" / f"{name}-{_key_hash(name, key)}.npz"
    if path.is_file():
        try:
            with np.load(path) as data:
                return {k: data[k] for k in data.files}
        except (OSError, ValueError, KeyError):
            pass                                   # unreadable: compute and overwrite
    out = compute()
    try:
        with atomic_open(path, "wb") as f:
            np.savez(f, **{k: np.asarray(v) for k, v in out.items()})
    except OSError:
        pass                                       # a cache that cannot be written: go on
    return out
