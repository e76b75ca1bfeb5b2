"""Kernel figure: measured collision kernels and break-up rates against the mean field's.

From the particle runs of the three rules at the scale's base scene (cached points):
K_1j and K_jj against size, pooled on logarithmic size classes with Poisson error bars,
against the shear (Saffman-Turner, S_rms) and ghost kernels; and the break-up rate per
size against the rates of the renewal (F2) and crossing (F3) closures. The formation
closure (F1) breaks new aggregates at once and has no rate.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from compare.analysis import measure
from compare.base import names
from compare.physics import aggregates as agg_laws
from compare.physics import crossings as crossing_laws
from compare.physics import shear as shear_laws
from reports import figures, plots

THEORY_STYLE = {"shear": dict(color="k", ls="--"), "ghost": dict(color="k", ls="-")}


def _tally_size(runs) -> int:
    """Largest size on the runs' pair tallies (at least 2, so every panel has a curve)."""
    return max(2, *(int(r.sizes[names.SIZE_I]) for r in runs))


def closure_rates(scene, sizes) -> dict:
    """Break-up rates per size of the renewal and crossing closures (per tau_f)."""
    import smoluchowski_model  # noqa: F401  (float64 JAX)
    from smoluchowski_model import closures

    law = shear_laws.shear_law(scene)
    laws = agg_laws.AggregateLaws.from_scene(scene)
    x = np.asarray(sizes, float)
    s_crit = np.where(x >= 2, laws.critical_shear(np.maximum(x, 2.0)), np.inf)
    tau = scene.meanfield.renewal_time
    if tau is None:
        tau = crossing_laws.shear_correlation_time(law, scene.flow.tau_f)
    sf = np.where(np.isfinite(s_crit), law.sf(np.where(np.isfinite(s_crit), s_crit, 1.0)), 0.0)
    dt = scene.run.dt
    rho = math.exp(-dt / scene.flow.tau_f)
    return {"renewal (F2)": sf / tau,
            "crossing (F3)": closures.crossing_rates(s_crit, dt, rho, law=law, scene=scene)}


def _pooled_rate(mb: measure.MeasuredBreakup, edges):
    S = mb.rate.size
    cls = np.searchsorted(edges, np.arange(1, S + 1), side="right") - 1
    n = edges.size - 1
    sB = np.bincount(cls, mb.events, n)
    sE = np.bincount(cls, mb.exposure, n)
    sJ = np.bincount(cls, mb.exposure * np.arange(1, S + 1), n)
    ok = (sE > 0) & (sB > 0)
    return sJ[ok] / sE[ok], sB[ok] / sE[ok], np.sqrt(sB[ok]) / sE[ok]


def figure(comps: dict, path: Path) -> Path:
    from smoluchowski_model.kernels import scene_kernel

    fig, axes = plots.subplots(1, 3, figsize=(14, 4.2))
    base = next(iter(comps.values())).scene
    S = max(_tally_size(c.particle) for c in comps.values())
    x = np.arange(1.0, S + 1.0)
    theory = {k: scene_kernel(k, base, x).matrix for k in THEORY_STYLE}
    edges = measure.size_classes(S)
    methods = set()
    for k, (rule, comp) in enumerate(comps.items()):
        colour = f"C{k}"
        mk = measure.measured_kernel(comp.particle, comp.scene, max_size=S)
        methods.add(mk.exposure_method)
        for ax, row in zip(axes[:2], (1, None)):
            p = measure.pooled_kernel(mk, theory, row=row, edges=edges)
            ok = np.isfinite(p.K) & (p.collisions > 0)
            ax.errorbar(p.size[ok], p.K[ok], yerr=p.stderr[ok], fmt="o", ms=3.5,
                        color=colour, capsize=2, label=f"{rule} (particles)")
        mb = measure.measured_breakup(comp.particle, max_size=S)
        size, rate, err = _pooled_rate(mb, edges)
        axes[2].errorbar(size, rate, yerr=err, fmt="o", ms=3.5, color=colour, capsize=2,
                         label=f"{rule} (particles)")
        for (name, r), ls in zip(closure_rates(comp.scene, x).items(), ("-", ":")):
            axes[2].plot(x[r > 0], r[r > 0], ls=ls, color=colour, lw=1,
                         label=f"{rule}: {name}")
    for name, style in THEORY_STYLE.items():
        axes[0].plot(x, theory[name][0], lw=1, label=f"{name} kernel", **style)
        axes[1].plot(x, np.diag(theory[name]), lw=1, label=f"{name} kernel", **style)
    axes[0].set_ylabel(r"$K_{1j}$ ($l_f^3 / \tau_f$)")
    axes[0].set_xlabel("size $j$")
    axes[1].set_ylabel(r"$K_{jj}$ ($l_f^3 / \tau_f$)")
    axes[1].set_xlabel("size $j$")
    axes[2].set_ylabel(r"break-up rate ($\tau_f^{-1}$)")
    axes[2].set_xlabel("size $a$")
    axes[0].set_title(f"collisions with primaries ({', '.join(sorted(methods))})", fontsize=9)
    axes[1].set_title("collisions of equal sizes", fontsize=9)
    axes[2].set_title("break-up rate (F1, at formation, has no rate)", fontsize=9)
    for ax in axes:
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.legend(fontsize=6)
    return figures.save(fig, path)


def main(out_dir, *, scale: str = "reduced", **run_kwargs) -> Path:
    comps = figures.rule_comparisons(scale, **run_kwargs)
    return figure(comps, Path(out_dir) / "kernels.png")
