"""Fig. 8: alpha_inf and tau_inf against df, both models overlaid."""

from __future__ import annotations

from pathlib import Path

from reports import figures


def main(out_dir, *, scale: str = "reduced", **run_kwargs) -> Path:
    by_rule, _ = figures.sweep_comparisons("df", scale, **run_kwargs)
    return figures.alpha_tau_sweep(by_rule, "df", Path(out_dir) / "fig8_df.png")
