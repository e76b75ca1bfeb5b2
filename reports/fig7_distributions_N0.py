"""Fig. 7: steady size distributions for several N0, both models overlaid."""

from __future__ import annotations

from pathlib import Path

from reports import figures


def main(out_dir, *, scale: str = "reduced", **run_kwargs) -> Path:
    by_rule, _ = figures.sweep_comparisons("N0", scale, **run_kwargs)
    return figures.distributions_sweep(by_rule, "N0", Path(out_dir) / "fig7_distributions_N0.png")
