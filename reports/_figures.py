"""Figure builders shared by the paper-figure modules (each module is one figure)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from compare.scene import RULES  # noqa: E402
from compare.sweep import get_scale, get_sweep, rule_scenes  # noqa: E402
from reports import _plots  # noqa: E402
from reports._data import comparisons  # noqa: E402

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


def save(fig, path: Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def mean_size_by_rule(comps: dict, path: Path) -> Path:
    fig, axes = plt.subplots(1, len(comps), figsize=(4.2 * len(comps), 3.6), sharey=False)
    for ax, (rule, comp) in zip(np.atleast_1d(axes), comps.items()):
        _plots.mean_size(ax, comp)
        ax.set_title(f"{rule}, gamma = {comp.scene.aggregates.gamma:g}")
    np.atleast_1d(axes)[0].legend(fontsize=8)
    return save(fig, path)


def fragments_by_rule(comps: dict, path: Path) -> Path:
    fig, ax = plt.subplots(figsize=(6, 4))
    width = 0.8 / len(comps)
    for i, (rule, comp) in enumerate(comps.items()):
        _plots.fragments(ax, comp.particle, label=rule, offset=(i - 1) * width, width=width)
    ax.legend()
    ax.set_title("fragments per break-up event (particles)")
    return save(fig, path)


def alpha_tau_sweep(by_rule: dict, which: str, path: Path) -> Path:
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    for k, rule in enumerate(RULES):
        pts = by_rule.get(rule, [])
        if not pts:
            continue
        x = np.array([v for v, _ in pts], float)
        colour = f"C{k}"
        for ax, q in zip(axes, ("alpha", "tau")):
            p = [getattr(c, f"{q}_particle") for _, c in pts]
            m = [getattr(c, f"{q}_meanfield") for _, c in pts]
            ax.errorbar(x, [e.value for e in p], yerr=[e.stderr for e in p], fmt="o-",
                        color=colour, capsize=3, label=f"{rule}, particles")
            if all(e is not None for e in m):
                ax.plot(x, [e.value for e in m], "s--", color=colour, mfc="none",
                        label=f"{rule}, mean field")
    axes[0].set_ylabel(r"$\alpha_\infty$ (Eq. 25)")
    axes[1].set_ylabel(r"$\tau_\infty / \tau_f$ (Eq. 24)")
    if which in ("N0",):
        for ax in axes:
            ax.set_xscale("log")
    axes[0].set_yscale("log")
    for ax in axes:
        ax.set_xlabel(SWEEP_LABELS[which])
    axes[0].legend(fontsize=7)
    return save(fig, path)


def distributions_sweep(by_rule: dict, which: str, path: Path) -> Path:
    fig, axes = plt.subplots(1, len(RULES), figsize=(4.2 * len(RULES), 3.6))
    for ax, rule in zip(axes, RULES):
        for k, (value, comp) in enumerate(by_rule.get(rule, [])):
            centres = np.sqrt(comp.edges[1:] * comp.edges[:-1])
            ax.step(centres, comp.dist_particle, where="mid", color=f"C{k}",
                    label=f"{which} = {value:g}")
            if comp.dist_meanfield is not None:
                ax.plot(centres, comp.dist_meanfield, "--", color=f"C{k}", lw=0.9)
        _plots.log_radius_axis(ax)
        ax.set_title(f"{rule} (solid: particles, dashed: mean field)", fontsize=9)
    axes[0].set_ylabel("aggregates per box")
    axes[0].legend(fontsize=7)
    return save(fig, path)
