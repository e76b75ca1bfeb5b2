"""On-disk caches that let a new process start fast.

- JAX's persistent compilation cache (`enable_compilation_cache`, switched on by the entry
  points: the `compare` command, the paper study, the benchmarks, the test suite; a library
  user calls it once): a new process loads the compiled solver instead of compiling it. The
  cache is bounded (`COMPILATION_CACHE_BYTES`): switching it on removes the entries used
  longest ago beyond the bound.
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

from compare.base.io import atomic_open

__all__ = ["COMPILATION_CACHE_BYTES", "ENV", "cache_root", "enable_compilation_cache",
           "prune", "table", "source_hash"]

ENV = "AGGFRAG_CACHE_DIR"
# the compilation cache's bound: the solver's dozen compilations per grid shape take about
# 10 kB each (11 MB for the paper study's every shape), so this keeps thousands of shapes
COMPILATION_CACHE_BYTES = 512 * 2**20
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


def enable_compilation_cache(max_bytes: int = COMPILATION_CACHE_BYTES) -> str | None:
    """Point JAX's persistent compilation cache at <root>/jax (every compilation cached,
    however short: the solver is a dozen compilations of ~0.3 s), after `prune`-ing it to
    max_bytes. Returns the directory (None: switched off). Once per process, in an entry
    point: it changes JAX's configuration for the whole process."""
    import jax

    if os.environ.get("JAX_COMPILATION_CACHE_DIR"):
        path = os.environ["JAX_COMPILATION_CACHE_DIR"]
    else:
        root = cache_root()
        if root is None:
            return None
        path = str(root / "jax")
        jax.config.update("jax_compilation_cache_dir", path)
    prune(Path(path), max_bytes)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    return path


def prune(folder: Path, max_bytes: int) -> int:
    """Remove the files of `folder` used longest ago (the later of their access and
    modification times) until the rest hold at most max_bytes; returns the bytes removed.
    A file another process removed first, or one that cannot be removed, is passed over."""
    entries = []
    try:
        for f in Path(folder).iterdir():
            try:
                st = f.stat()
            except OSError:
                continue
            if f.is_file():
                entries.append((max(st.st_atime, st.st_mtime), st.st_size, f))
    except OSError:
        return 0
    total = sum(size for _, size, _ in entries)
    removed = 0
    for _, size, f in sorted(entries, key=lambda e: e[0]):
        if total - removed <= max_bytes:
            break
        try:
            f.unlink()
        except OSError:
            continue
        removed += size
    return removed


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
