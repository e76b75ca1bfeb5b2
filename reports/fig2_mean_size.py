"""Fig. 2: mean size against time for the three rules, both models overlaid."""

from __future__ import annotations

from pathlib import Path

from reports import figures


def main(out_dir, *, scale: str = "reduced", **run_kwargs) -> Path:
    comps = figures.rule_comparisons(scale, **run_kwargs)
    return figures.mean_size_by_rule(comps, Path(out_dir) / "fig2_mean_size.png")
