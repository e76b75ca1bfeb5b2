"""The study's figures, drawn from its data alone."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from compare.base import names
from reports.study.data import Data, primary_closure
from reports.study.definition import (
    CLOSURES,
)


def _legend(ax, **kwargs) -> None:
    if ax.get_legend_handles_labels()[0]:   # nothing to label before any row is in
        ax.legend(**kwargs)


def study_figures(data: Data, out: Path) -> list[Path]:
    """Every figure of the study's page, written into `out`."""
    from reports.figures import save

    return [save(fig, out / name) for name, fig in draw_study_figures(data).items()]


def _outside_legend(ax, **kwargs) -> None:
    """The legend beside the axes, to their right, where it covers no data."""
    _legend(ax, loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0.0, **kwargs)


def draw_study_figures(data: Data) -> dict:
    """{file name: Figure} of the study's page."""
    import matplotlib

    matplotlib.use("agg")
    import matplotlib.pyplot as plt

    from reports import plots
    from reports.figures import SWEEP_LABELS

    study = data.study
    variants = [v for v in study.variants]
    styles = dict(zip(CLOSURES, (":", "-.", "--", "-")))
    primary = primary_closure(study)
    figs = {}

    # Fig. 2: <a>(t) at the base point
    fig, axes = plt.subplots(1, len(variants), figsize=(4.2 * len(variants), 3.6))
    for ax, var in zip(np.atleast_1d(axes), variants):
        p = data.point(var.name)
        for i, (_, s) in enumerate(data.particle_rows(p) if p else []):
            ax.plot(s["time"], s["mean_size"], lw=0.7, alpha=0.6, color="tab:blue",
                    label="particles (each seed)" if i == 0 else None)
        v = data.view(p, primary)
        if v is not None and v.alpha_particle is not None:
            ax.axhline(v.alpha_particle.value, color="tab:blue", lw=1.2,
                       label=r"particles $\alpha_\infty$")
        for c in study.closures:
            m = data.meanfield_row(p, c) if p else None
            if m is not None and len(m[1]["time"]):
                ax.plot(m[1]["time"], m[1]["mean_size"], color="tab:red", ls=styles.get(c, "--"),
                        label=f"mean field, {c}")
        ax.set_title(var.label, fontsize=9)
        ax.set_xlabel(r"$t / \tau_f$")
    np.atleast_1d(axes)[0].set_ylabel(r"$\langle a \rangle$ (block means)")
    _legend(np.atleast_1d(axes)[0], fontsize=7)
    figs["fig2_mean_size.png"] = fig

    # Fig. 3: fragments per break-up event (particles)
    fig, ax = plt.subplots(figsize=(7, 4))
    width = 0.8 / len(variants)
    for i, var in enumerate(variants):
        v = data.view(data.point(var.name), primary)
        runs = v.particle if v else []
        if runs and any(r.sizes[names.FRAGMENTS] for r in runs):
            plots.fragments(ax, runs, label=var.label, offset=(i - (len(variants) - 1) / 2)
                            * width, width=width, colour=f"C{i}")
    ax.set_yscale("log")
    ax.set_xlim(1.5, 20.5)
    _legend(ax, fontsize=8)
    ax.set_title("fragments per break-up event, base point (particles)")
    ax.set_xlabel("fragments per break-up event")
    ax.set_ylabel("% of events")
    figs["fig3_fragments.png"] = fig

    # Figs. 4, 6, 8 (alpha and tau against a parameter) and 5, 7, 9 (distributions)
    for group, num in (("gamma", 4), ("N0", 6), ("df", 8)):
        values = next(v for g, _, v in study.groups if g == group)
        fig, axes = plt.subplots(2, len(variants), figsize=(4.0 * len(variants), 6.4),
                                 sharex=True)
        for j, var in enumerate(variants):
            pts = [(x, data.point(var.name, **{group: x})) for x in values]
            for row, q in enumerate(("alpha", "tau")):
                ax = axes[row, j]
                views = [(x, data.view(p, primary)) for x, p in pts]
                xp = [(x, getattr(v, f"{q}_particle")) for x, v in views
                      if v is not None and getattr(v, f"{q}_particle") is not None]
                if xp:
                    ax.errorbar([x for x, _ in xp], [e.value for _, e in xp],
                                yerr=[e.stderr for _, e in xp], fmt="o-", color="tab:blue",
                                capsize=3, label="particles (mean ± se)")
                # a point where realizations ran away: marked, with how many
                away = [(x, v.runaway) for x, v in views if v is not None and v.runaway]
                for k, (x, n) in enumerate(away):
                    ax.axvline(x, color="0.35", ls=":", lw=1.0,
                               label="runaway growth (realizations left out)" if k == 0
                               else None)
                    ax.annotate(f"{n} ran away", (x, 0.97), xycoords=("data", "axes fraction"),
                                ha="center", va="top", fontsize=6, color="0.25",
                                rotation=90)
                for c in study.closures:
                    xm = [(x, data.meanfield_row(p, c)) for x, p in pts if p is not None]
                    xm = [(x, m[0][f"{q}_inf"]) for x, m in xm if m is not None]
                    if xm:
                        ax.plot([x for x, _ in xm], [y for _, y in xm], "s",
                                ls=styles.get(c, "--"), color="tab:red", mfc="none",
                                label=f"mean field, {c}")
                if group == "N0":
                    plots.log_axis(ax, "x", min(values) / 1.2, max(values) * 1.2)
                if q == "alpha":
                    # plain labels at 1, 2, 5 of each decade, none on the minor ticks
                    ys = [e.value for _, e in xp] + [
                        m[0]["alpha_inf"] for p in (p for _, p in pts if p is not None)
                        for m in (data.meanfield_row(p, c) for c in study.closures)
                        if m is not None]
                    ys = [y for y in ys if np.isfinite(y) and y > 0]
                    if ys:
                        plots.log_axis(ax, "y", min(ys) / 1.3, max(ys) * 1.3)
                    else:
                        ax.set_yscale("log")
                    ax.set_title(var.label, fontsize=9)
                else:
                    ax.set_xlabel(SWEEP_LABELS[group])
        axes[0, 0].set_ylabel(r"$\alpha_\infty$ (Eq. 25)")
        axes[1, 0].set_ylabel(r"$\tau_\infty / \tau_f$ (Eq. 24)")
        # one legend for every panel, the union of their entries
        handles = {}
        for ax in axes.ravel():
            for h, lab in zip(*ax.get_legend_handles_labels()):
                handles.setdefault(lab, h)
        if handles:
            axes[0, -1].legend(handles.values(), handles.keys(), fontsize=6, loc="upper left",
                               bbox_to_anchor=(1.02, 1.0), borderaxespad=0.0)
        figs[f"fig{num}_{group}.png"] = fig

        fig, axes = plt.subplots(1, len(variants), figsize=(4.2 * len(variants), 3.6))
        cmap = plt.get_cmap("viridis")
        for ax, var in zip(np.atleast_1d(axes), variants):
            drawn = []                    # (edges, dN/d ln r) of every line
            for k, x in enumerate(values):
                v = data.view(data.point(var.name, **{group: x}), primary)
                if v is None:
                    continue
                colour = cmap(k / max(1, len(values) - 1))
                # dN/d ln r on the drawn bin edges (the bins' widths in ln r differ)
                if v.dist_particle is not None:
                    drawn.append((v.edges, plots.per_log_radius(v.dist_particle, v.edges)))
                    ax.stairs(drawn[-1][1], v.edges, color=colour,
                              label=f"particles, {group} = {x:g}")
                if v.dist_meanfield is not None:
                    drawn.append((v.edges, plots.per_log_radius(v.dist_meanfield, v.edges)))
                    ax.stairs(drawn[-1][1], v.edges, color=colour, ls="--", lw=0.9)
            # the radius axis over the bins where some line is above the density floor
            spans = [(e[idx[0]], e[idx[-1] + 1]) for e, d in drawn
                     for idx in [np.flatnonzero(np.nan_to_num(d) > 1e-2)] if idx.size]
            ax.set_xlabel(plots.RADIUS_LABEL)
            if spans:
                plots.log_axis(ax, "x", min(a for a, _ in spans), max(b for _, b in spans))
            else:
                plots.log_radius_axis(ax)
            ax.set_yscale("log")
            ax.set_ylim(bottom=1e-2)
            ax.set_title(f"{var.label}\n(solid: particles, dashed: mean field {primary})",
                         fontsize=8)
        np.atleast_1d(axes)[0].set_ylabel(plots.DENSITY_LABEL)
        _outside_legend(np.atleast_1d(axes)[-1], fontsize=7)
        figs[f"fig{num + 1}_distributions_{group}.png"] = fig
    return figs
