"""The figure of a sweep (`compare sweep`): alpha_inf and tau_inf against the swept value,
the particles with error bars of one standard error over their realizations, the mean field
as a line, one colour per rule. Numeric values on a logarithmic axis where they span a
decade or more; other values (rules, closures) as categories."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from reports import plots
from reports.figures import save

QUANTITIES = (("alpha", r"$\alpha_\infty$ (primaries, Eq. 25)"),
              ("tau", r"$\tau_\infty$ ($\tau_f$, Eq. 24)"))


def draw_sweep(summary):
    """The two panels of a sweep summary (`compare.analysis.sweep.summarise`)."""
    models = summary.attrs.get("models", "particle smoluchowski").split()
    values = summary["value"].values
    numeric = np.issubdtype(values.dtype, np.number)
    x = values.astype(float) if numeric else np.arange(values.size, dtype=float)
    rules = [str(r) for r in summary["rule"].values]
    fig, axes = plots.subplots(1, 2, figsize=(9.0, 3.6))
    for ax, (q, label) in zip(axes, QUANTITIES):
        shown = []
        for k, rule in enumerate(rules):
            colour = f"C{k}" if len(rules) > 1 else plots.PARTICLE_COLOUR
            at = summary.sel(rule=rule)
            suffix = f", {rule}" if len(rules) > 1 else ""
            if "particle" in models:
                y, se = at[f"{q}_particle"].values, at[f"{q}_particle_se"].values
                ax.errorbar(x, y, yerr=np.where(np.isfinite(se), se, 0.0), fmt="o",
                            color=colour, capsize=3, ms=4, label=f"particles{suffix}")
                shown.append(y)
            if "smoluchowski" in models:
                y = at[f"{q}_smoluchowski"].values
                mf_colour = colour if len(rules) > 1 else plots.MEANFIELD_COLOUR
                ax.plot(x, y, ls="--", marker="s", ms=3, color=mf_colour,
                        label=f"mean field{suffix}")
                shown.append(y)
        ax.set_ylabel(label)
        ax.set_xlabel(summary.attrs["parameter"])
        if numeric:
            plots.log_if_decades(ax, "x", x)
        else:
            ax.set_xticks(x, [str(v) for v in values])
        if q == "alpha" and shown:
            plots.log_if_decades(ax, "y", np.concatenate(shown))
        plots.legend(ax)
    fig.suptitle(f"sweep of {summary.attrs['parameter']} on scene {summary.attrs['base']}",
                 fontsize=9)
    return fig


def save_sweep_figure(summary, path: Path) -> Path:
    """`draw_sweep`, saved at `path` (PNG)."""
    return save(draw_sweep(summary), path)
