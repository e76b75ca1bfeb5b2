"""Fig. 3: fragments per break-up event, both models overlaid."""

from __future__ import annotations

from pathlib import Path

from reports import figures


def main(out_dir, *, scale: str = "reduced", **run_kwargs) -> Path:
    comps = figures.rule_comparisons(scale, **run_kwargs)
    return figures.fragments_by_rule(comps, Path(out_dir) / "fig3_fragments.png")
