"""The shared physics of a scene, as figures: aggregate laws, fragment laws, law of S.

    python -m reports.physics [SCENE] [OUT_DIR]
"""

from __future__ import annotations

import sys
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
from scipy import stats

from compare.analysis.places import OUT_ROOT
from compare.base.scene import Scene, load_scene
from compare.physics import aggregates as ag
from compare.physics import fragments as fr
from compare.physics import shear
from reports import plots
from reports.pages import provenance, scene_argument, write_page


def aggregate_figure(scene: Scene, path: Path, amax: int = 10_000) -> Path:
    fig = draw_aggregate_figure(scene, amax)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def draw_aggregate_figure(scene: Scene, amax: int = 10_000):
    """r_a, St_a, W_a and S_crit(a) of the scene's aggregates, each with its unit; the
    title names the rule, gamma and df that set them."""
    laws = ag.AggregateLaws.from_scene(scene)
    a = np.unique(np.geomspace(1, amax, 200).astype(int)).astype(float)
    fig, axes = plots.subplots(2, 2, figsize=(8, 6), sharex=True)
    panels = [(laws.radius(a), r"$r_a / l_f$", "radius (Eq. 7)"),
              (laws.stokes_number(a), r"$St_a$", "Stokes number (Eq. 11)"),
              (laws.settling_velocity(a), r"$W_a \; / \; (l_f / \tau_f)$",
               "settling velocity (Eq. 12)"),
              (laws.critical_shear(a), r"$S_{crit}(a)\,\tau_f$", "critical shear (Eq. 17)")]
    for ax, (y, label, title) in zip(axes.flat, panels):
        ax.loglog(a, y)
        ax.set_ylabel(label)
        ax.set_title(title, fontsize=10)
        ax.grid(True, which="both", alpha=0.3)
    axes[1, 1].axhline(scene.flow.mean_shear, color="k", ls="--", lw=0.8,
                       label=r"$\langle S\rangle$")
    axes[1, 1].legend()
    for ax in axes[1]:
        ax.set_xlabel("size a (primaries)")
    g = scene.aggregates
    fig.suptitle(f"aggregate laws of scene {scene.name}: rule {g.rule}, gamma = {g.gamma:g}, "
                 f"df = {g.df:g} (zeta = {g.zeta_break:g} in Eq. 17)", fontsize=10)
    return fig


def fragment_figure(scene: Scene, path: Path, sizes=(10, 50, 400)) -> Path:
    g = scene.aggregates
    fig, axes = plots.subplots(1, len(sizes), figsize=(4 * len(sizes), 3.4))
    for ax, a in zip(axes, sizes):
        j = np.arange(1, a)
        for rule in ("large_scale", "erosion", "uniform"):
            pmf = fr.fragment_pmf(a, rule, sigma=g.sigma_F, prefactor=g.eq19_prefactor)
            ax.plot(j / a, pmf * a, label=rule)
        ax.set_title(f"a = {a}")
        ax.set_xlabel(r"first fragment $a_1 / a$")
        ax.set_ylim(bottom=0)
    axes[0].set_ylabel(r"$a\,P(a_1 \mid a)$")
    axes[0].legend(fontsize=8)
    fig.suptitle(f"Eq. 19 fragment laws (prefactor: {g.eq19_prefactor}, "
                 f"sigma_F = {g.sigma_F})")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def shear_figure(scene: Scene, path: Path) -> tuple[Path, object]:
    law = shear.shear_law(scene)
    s = np.linspace(1e-3, 4.0 * law.mean, 400)
    # chi_5 with the same mean square: S^2 = (<S^2>/5) chi^2_5
    chi5 = stats.chi(5, scale=np.sqrt(law.mean_square / 5.0))
    fig, axes = plots.subplots(1, 2, figsize=(9, 3.6))
    axes[0].plot(s, law.pdf(s), label="mode set (exact)")
    axes[0].plot(s, chi5.pdf(s), "--", label=r"$\chi_5$, same $\langle S^2\rangle$")
    axes[0].plot(s, law.collision_weighted.pdf(s), ":", label="seen at shear collisions")
    axes[0].set_xlabel(r"$S\,\tau_f$")
    axes[0].set_ylabel("pdf")
    axes[0].legend(fontsize=8)
    axes[1].semilogy(s, law.sf(s), label="mode set (exact)")
    axes[1].semilogy(s, chi5.sf(s), "--", label=r"$\chi_5$")
    axes[1].set_xlabel(r"$S\,\tau_f$")
    axes[1].set_ylabel(r"$P(S > s)$")
    axes[1].set_ylim(1e-12, 1.5)
    axes[1].legend(fontsize=8)
    fig.suptitle(f"law of S: kmax2 = {scene.flow.kmax2}, <S> = {law.mean:.6g}, "
                 f"S_rms = {law.rms:.6g}, isotropy ratio = {law.isotropy_ratio:.4f}")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path, law


def main(out_dir: str | Path, scene: Scene | None = None) -> Path:
    scene = scene or load_scene("quick")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    agg = aggregate_figure(scene, out / "aggregate_laws.png")
    frag = fragment_figure(scene, out / "fragment_laws.png")
    shr, law = shear_figure(scene, out / "shear_law.png")
    m_mean = ag.AggregateLaws.from_scene(scene).max_stable_size(law.mean)
    body = [
        "## Shared physics",
        "",
        "| quantity | value |",
        "|---|---|",
        f"| <S> tau_f (target {scene.flow.mean_shear}) | {law.mean:.8g} |",
        f"| S_rms tau_f | {law.rms:.8g} |",
        f"| isotropy ratio <S_xx^2>/<S_xy^2> (4/3 if isotropic) | {law.isotropy_ratio:.6f} |",
        f"| largest stable size at <S>, m*(<S>) (Eq. 17 with zeta = "
        f"{scene.aggregates.zeta_break}) | {m_mean} |",
        f"| Eq. 19 cap fraction c(zeta = {scene.aggregates.zeta_value}) | "
        f"{fr.cap_fraction(scene.aggregates.zeta_value, scene.aggregates.eq19_prefactor):.6f} |",
        "",
        f"![aggregate laws]({agg.name})",
        "",
        f"![fragment laws]({frag.name})",
        "",
        f"![law of S]({shr.name})",
    ]
    return write_page(out / "physics.md", f"Shared physics of scene '{scene.name}'",
                      body, provenance(scene, command="python -m reports.physics "
                                       f"{scene_argument(scene, out)} {out}"))


if __name__ == "__main__":
    scene_arg = sys.argv[1] if len(sys.argv) > 1 else "quick"
    out_arg = sys.argv[2] if len(sys.argv) > 2 else OUT_ROOT / scene_arg
    print(main(out_arg, load_scene(scene_arg)))
