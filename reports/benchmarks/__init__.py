"""Benchmarks: `make bench` runs every module here; each prints ratios measured in one run."""

from __future__ import annotations

import importlib

MODULES = ("particle", "particle_run", "threads", "cluster_env", "smoluchowski",
           "smoluchowski_lowrank", "first_passage")


def run_all(only: str | None = None, out_dir=None) -> None:
    for name in MODULES:
        if only and name != only:
            continue
        module = importlib.import_module(f"reports.benchmarks.{name}")
        print(f"== benchmark: {name}", flush=True)
        module.main(out_dir)
