"""Axes-level plots shared by the report figures (both models overlaid)."""

from __future__ import annotations

import matplotlib

matplotlib.use("agg")
import matplotlib.pyplot as plt  # noqa: E402,F401
import numpy as np  # noqa: E402

from compare import observables as ob  # noqa: E402
from compare.physics import names  # noqa: E402

PARTICLE = dict(color="tab:blue")
MEANFIELD = dict(color="tab:red", ls="--")


def mean_size(ax, comp, *, label: str = "") -> None:
    """<a>(t): each realization's running mean, the realization mean, the mean field."""
    window = comp.scene.run.window
    for run in comp.particle:
        t = run[names.TIME].values
        y = ob.running_mean(t, run[names.MEAN_SIZE].values, window)
        ax.plot(t, y, lw=0.6, alpha=0.5, **PARTICLE)
    win = comp.windows[0] if comp.windows else None
    if win is not None:
        ax.axvspan(win.start, win.end, color="0.9", zorder=0)
    ax.axhline(comp.alpha_particle.value, lw=1.2, label=f"particles {label}".strip(),
               **PARTICLE)
    if comp.meanfield is not None:
        mf = comp.meanfield
        ax.plot(mf[names.TIME].values, mf[names.MEAN_SIZE].values,
                label=f"mean field {label}".strip(), **MEANFIELD)
    ax.set_xlabel(r"$t / \tau_f$")
    ax.set_ylabel(r"$\langle a \rangle$ (running mean)")


def distribution(ax, comp, *, label: str = "", normalise: bool = False) -> None:
    """Steady number of aggregates against radius, shared bins, both models."""
    edges = comp.edges
    centres = np.sqrt(edges[1:] * edges[:-1])
    p = comp.dist_particle
    if normalise and p.sum() > 0:
        p = p / p.sum()
    ax.step(centres, p, where="mid", label=f"particles {label}".strip(), **PARTICLE)
    if comp.dist_meanfield is not None:
        m = comp.dist_meanfield
        if normalise and m.sum() > 0:
            m = m / m.sum()
        ax.plot(centres, m, label=f"mean field {label}".strip(), **MEANFIELD)
    log_radius_axis(ax)
    ax.set_ylabel("aggregates per box" if not normalise else "fraction of aggregates")


def log_radius_axis(ax) -> None:
    """Logarithmic radius axis with labels at the decades only (minor labels collide)."""
    from matplotlib.ticker import NullFormatter

    ax.set_xscale("log")
    ax.xaxis.set_minor_formatter(NullFormatter())
    ax.set_xlabel(r"radius $r / l_f$")


def fragments(ax, runs, *, label: str = "", offset: float = 0.0, width: float = 0.8) -> None:
    """Percentage of break-up events with n fragments (paper Fig. 3), summed over runs."""
    F = max([2, *(int(r[names.FRAGMENTS].values.max()) for r in runs
                  if r.sizes[names.FRAGMENTS])])
    n = np.arange(2, F + 1)
    total = np.zeros(n.size)
    for r in runs:
        total[r[names.FRAGMENTS].values - 2] += r[names.FRAGMENTS_PER_EVENT].values
    pct = ob.fragments_histogram(n, total)
    ax.bar(n + offset, pct, width=width, label=label)
    ax.set_xlabel("fragments per break-up event")
    ax.set_ylabel("% of events")
