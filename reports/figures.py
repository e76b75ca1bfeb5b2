"""Figure builders shared by the paper-figure modules (each module is one figure)."""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from compare.analysis.sweep import get_scale, get_sweep, rule_scenes
from compare.base.scene import RULES
from reports import plots
from reports.results import comparisons

SWEEP_LABELS = {"gamma": r"aggregate strength $\gamma$", "N0": r"primaries $N_0$",
                "df": r"fractal dimension $d_f$"}


def rule_comparisons(scale: str, **run_kwargs) -> dict:
    """{rule: SceneComparison} at the scale's base (Figs. 2, 3)."""
    sc = get_scale(scale)
    scenes = rule_scenes(sc, gamma=sc.fig2_gamma)
    comps = comparisons(list(scenes.values()), desc="rules", **run_kwargs)
    return {rule: c for rule, c in zip(scenes, comps) if c is not None}


def sweep_comparisons(which: str, scale: str, **run_kwargs) -> tuple[dict, object]:
    """{rule: [(value, SceneComparison)]} for the gamma, N0 or df sweep."""
    spec = get_sweep(which, scale)
    points = spec.scenes()
    comps = comparisons([s for _, _, s in points], desc=f"sweep {which}", **run_kwargs)
    out: dict = {rule: [] for rule in spec.rules}
    for (rule, value, _), comp in zip(points, comps):
        if comp is not None:
            out[rule].append((value, comp))
    return out, spec


def finish(fig):
    """The layout every saved figure gets: tight, and no tick labels that collide."""
    fig.tight_layout()
    plots.declutter_ticks(fig)
    return fig


def save(fig, path: Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    finish(fig)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _rule_colours() -> dict:
    return {rule: f"C{k}" for k, rule in enumerate(RULES)}


def draw_mean_size_by_rule(comps: dict):
    """Fig. 2: <a>(t) per rule, both models, each realization's steady window."""
    fig, axes = plots.subplots(1, len(comps), figsize=(4.6 * len(comps), 4.2), sharey=False,
                             squeeze=False)
    for ax, (rule, comp) in zip(axes[0], comps.items()):
        plots.mean_size(ax, comp)
        ax.set_title(f"{rule}, gamma = {comp.scene.aggregates.gamma:g}", fontsize=9)
        plots.legend(ax, fontsize=6)
    return fig


def mean_size_by_rule(comps: dict, path: Path) -> Path:
    return save(draw_mean_size_by_rule(comps), path)


def draw_fragments_by_rule(comps: dict):
    """Fig. 3: % of break-up events with n fragments per rule: particle bars with error bars
    from the realizations, the mean field's expected share (shared cascade law) as markers."""
    fig, ax = plots.subplots(figsize=(7.5, 4.2))
    width = 0.8 / max(1, len(comps))
    colours = _rule_colours()
    for i, (rule, comp) in enumerate(comps.items()):
        offset = (i - (len(comps) - 1) / 2) * width
        colour = colours.get(rule, f"C{i}")
        plots.fragments(ax, comp.particle, label=rule, offset=offset, width=width,
                         colour=colour, meanfield=plots.meanfield_fragments(comp),
                         meanfield_colour=colour)
    plots.legend(ax, fontsize=7, ncol=2)
    ax.set_title("fragments per break-up event (bars: particles, whole run; "
                 "circles: mean field, steady state)", fontsize=9)
    return fig


def fragments_by_rule(comps: dict, path: Path) -> Path:
    return save(draw_fragments_by_rule(comps), path)


def draw_alpha_tau_sweep(by_rule: dict, which: str):
    """Figs. 4, 6, 8: alpha_inf and tau_inf against a parameter, both models per rule."""
    fig, axes = plots.subplots(1, 2, figsize=(10, 4.2))
    colours = _rule_colours()
    xs, ys = [], {"alpha": [], "tau": []}
    for k, rule in enumerate(RULES):
        pts = by_rule.get(rule, [])
        if not pts:
            continue
        x = np.array([v for v, _ in pts], float)
        xs += list(x)
        colour = colours.get(rule, f"C{k}")
        for ax, q in zip(axes, ("alpha", "tau")):
            p = [getattr(c, f"{q}_particle") for _, c in pts]
            m = [getattr(c, f"{q}_meanfield") for _, c in pts]
            ax.errorbar(x, [e.value for e in p], yerr=[e.stderr for e in p], fmt="o-",
                        color=colour, capsize=3,
                        label=f"{rule}, particles (mean ± standard error)")
            ys[q] += [e.value for e in p]
            if all(e is not None for e in m) and any(np.isfinite(e.value) for e in m):
                ax.plot(x, [e.value for e in m], "s--", color=colour, mfc="none",
                        label=f"{rule}, mean field")
                ys[q] += [e.value for e in m]
    axes[0].set_ylabel(r"$\alpha_\infty$ (primaries, Eq. 25)")
    axes[1].set_ylabel(r"$\tau_\infty / \tau_f$ (Eq. 24)")
    for ax, q in zip(axes, ("alpha", "tau")):
        ax.set_xlabel(SWEEP_LABELS[which])
        if which == "N0" and xs:
            plots.log_axis(ax, "x", min(xs) / 1.2, max(xs) * 1.2)
        if q == "alpha" and ys[q]:
            v = np.array([y for y in ys[q] if np.isfinite(y) and y > 0])
            if v.size:
                plots.log_axis(ax, "y", v.min() / 1.5, v.max() * 1.5)
        else:
            plots.log_if_decades(ax, "y", ys[q])
    # beside the panels, where it covers no point (both panels have the same entries)
    plots.legend(axes[-1], fontsize=6, loc="upper left", bbox_to_anchor=(1.02, 1.0),
                 borderaxespad=0.0)
    return fig


def alpha_tau_sweep(by_rule: dict, which: str, path: Path) -> Path:
    return save(draw_alpha_tau_sweep(by_rule, which), path)


def draw_distributions_sweep(by_rule: dict, which: str):
    """Figs. 5, 7, 9: steady dN/d ln r for each value of a parameter, per rule: particles
    solid with a band of one standard error over the realizations, the mean field dashed."""
    fig, axes = plots.subplots(1, len(RULES), figsize=(4.6 * len(RULES), 4.2), squeeze=False)
    for ax, rule in zip(axes[0], RULES):
        pts = by_rule.get(rule, [])
        if not pts:
            ax.set_axis_off()
            ax.text(0.5, 0.5, f"{rule}: no points", ha="center", transform=ax.transAxes)
            continue
        drawn = []                            # (edges, density) of every drawn line
        for k, (value, comp) in enumerate(pts):
            plots.distribution(ax, comp, label=f"{which} = {value:g}", colour=f"C{k}")
            drawn.append((comp.edges, plots.per_log_radius(comp.dist_particle, comp.edges)))
            if comp.dist_meanfield is not None:
                drawn.append((comp.edges,
                              plots.per_log_radius(comp.dist_meanfield, comp.edges)))
        # one radius range (the occupied bins) and one density range over the whole panel
        floor = plots.positive_floor(*(v for _, v in drawn))
        spans = [(e[idx[0]], e[idx[-1] + 1], v[idx]) for e, v in drawn
                 for idx in [np.flatnonzero(np.nan_to_num(v) > floor)] if idx.size]
        if spans:
            plots.log_axis(ax, "x", min(a for a, _, _ in spans), max(b for _, b, _ in spans))
            top = max(float(v.max()) for _, _, v in spans)
            plots.log_axis(ax, "y", floor, top * 2)
        ax.set_title(f"{rule} (solid: particles ± 1 s.e., dashed: mean field)", fontsize=8)
        # beneath the panel, where it covers no line
        plots.legend(ax, fontsize=5.5, loc="upper center", bbox_to_anchor=(0.5, -0.16),
                     ncol=2, borderaxespad=0.0)
    return fig


def distributions_sweep(by_rule: dict, which: str, path: Path) -> Path:
    return save(draw_distributions_sweep(by_rule, which), path)
