"""The main job: one scene through both models, the agreement table and the figures.

    python -m reports.quick [SCENE] [OUT_DIR]        (make quick: the `quick` scene)
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import matplotlib

matplotlib.use("agg")
import matplotlib.pyplot as plt  # noqa: E402

from compare.scene import Scene, load_scene  # noqa: E402
from reports import _plots, physics  # noqa: E402
from reports._data import comparisons  # noqa: E402
from reports._figures import save  # noqa: E402
from reports._page import provenance, write_page  # noqa: E402


def draw_figures(comp) -> dict:
    """{file name: Figure} of the scene's page: <a>(t), dN/d ln r and fragments per event,
    both models overlaid."""
    scene = comp.scene
    panels = [
        ("mean_size.png", lambda ax: _plots.mean_size(ax, comp),
         f"mean size, scene {scene.name} (shaded: each realization's steady window)"),
        ("distribution.png", lambda ax: _plots.distribution(ax, comp),
         "steady size distribution, both models"),
        ("fragments.png", lambda ax: _plots.fragments(
            ax, comp.particle, meanfield=_plots.meanfield_fragments(comp)),
         "fragments per break-up event (paper Fig. 3; particles: whole run,\n"
         "mean field: expected at its steady state from its closure and the cascade law)"),
    ]
    figs = {}
    for name, draw, title in panels:
        fig, ax = plt.subplots(figsize=(6.4, 4.4))
        draw(ax)
        ax.set_title(title, fontsize=8)
        _plots.legend(ax)
        figs[name] = fig
    return figs


def figures(comp, out: Path) -> list[Path]:
    return [save(fig, out / name) for name, fig in draw_figures(comp).items()]


def main(out_dir: str | Path, scene: Scene | None = None, *, progress: bool = True,
         local: bool = True, realizations: int | None = None) -> Path:
    scene = scene or load_scene("quick")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    physics_page = physics.main(out, scene)
    start = time.perf_counter()
    (comp,) = comparisons([scene], root=out / "cache", local=local, progress=progress,
                          realizations=realizations, desc=f"scene {scene.name}")
    elapsed = time.perf_counter() - start
    figs = figures(comp, out)
    seeds = [int(r.attrs["seed"]) for r in comp.particle]
    body = [
        f"Scene `{scene.name}`: {scene.particles.N0} primaries, df = {scene.aggregates.df}, "
        f"gamma = {scene.aggregates.gamma}, rule {scene.aggregates.rule}; mean field with "
        f"kernel `{scene.meanfield.kernel}` and closure `{scene.meanfield.closure}`. "
        f"Both models ran (or were read from the cache) in {elapsed:.0f} s.",
        "",
        "## Agreement",
        "",
        comp.table(),
        "",
        f"Particle statistics: {len(comp.particle)} realizations, "
        f"{comp.n_aggregates:.0f} aggregates per box in the steady window, "
        f"{comp.n_effective:.0f} effective independent aggregates; steady windows "
        + ", ".join(f"[{w.start:.0f}, {w.end:.0f}]" for w in comp.windows) + ".",
        "",
        *(f"![{p.stem}]({p.name})\n" for p in figs),
        f"The shared physics of this scene: [physics.md]({physics_page.name}).",
    ]
    return write_page(out / "report.md", f"Particles against mean field: scene '{scene.name}'",
                      body, provenance(scene, command=f"python -m reports.quick {scene.name} "
                                       f"{out}", seeds=seeds), scene=scene)


if __name__ == "__main__":
    scene_arg = sys.argv[1] if len(sys.argv) > 1 else "quick"
    out_arg = sys.argv[2] if len(sys.argv) > 2 else f"reports/out/{scene_arg}"
    print(main(out_arg, load_scene(scene_arg)))
