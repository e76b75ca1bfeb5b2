"""Benchmarks: `make bench` runs every module here; each prints ratios measured in one run."""

from __future__ import annotations

import importlib
from contextlib import contextmanager

MODULES = ("particle", "particle_run", "step_overhead", "threads", "cluster_env", "smoluchowski",
           "smoluchowski_lowrank", "first_passage")


def configure(*, meanfield: bool = True) -> None:
    """The settings a benchmark's entry point makes before any work (importing a benchmark
    makes none): how idle OpenMP threads wait, and the mean field's bounded compilation
    cache."""
    from compare.base.threads import set_wait_policy

    set_wait_policy()
    if meanfield:
        from smoluchowski_model.cache import enable_compilation_cache

        enable_compilation_cache()


@contextmanager
def one_numba_thread():
    """Numba on one thread for the duration (the setting it had is restored after)."""
    import numba

    threads = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        yield
    finally:
        numba.set_num_threads(threads)


def publish(text: str, out_dir, name: str) -> str:
    """Print a benchmark's page and, with an output folder, write it there as `name`."""
    print(text, flush=True)
    if out_dir is not None:
        from pathlib import Path

        from compare.base.io import write_text

        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        write_text(out / name, text + "\n")
    return text


def run_all(only: str | None = None, out_dir=None) -> None:
    for name in MODULES:
        if only and name != only:
            continue
        module = importlib.import_module(f"reports.benchmarks.{name}")
        print(f"== benchmark: {name}", flush=True)
        module.main(out_dir)
