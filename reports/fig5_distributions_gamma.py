"""Fig. 5: steady size distributions for several gamma, both models overlaid."""

from __future__ import annotations

from pathlib import Path

from reports import figures


def main(out_dir, *, scale: str = "reduced", **run_kwargs) -> Path:
    by_rule, _ = figures.sweep_comparisons("gamma", scale, **run_kwargs)
    path = Path(out_dir) / "fig5_distributions_gamma.png"
    return figures.distributions_sweep(by_rule, "gamma", path)
