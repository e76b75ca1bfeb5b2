"""Benchmarks: `make bench` runs every module here; each prints ratios measured in one run."""

from __future__ import annotations

import importlib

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


def run_all(only: str | None = None, out_dir=None) -> None:
    for name in MODULES:
        if only and name != only:
            continue
        module = importlib.import_module(f"reports.benchmarks.{name}")
        print(f"== benchmark: {name}", flush=True)
        module.main(out_dir)
