"""The main job: one scene through both models, the agreement table and the figures.

    compare quick [SCENE]                            (make quick: the `quick` scene)
    python -m reports.scene_page [SCENE] [OUT_DIR]

`scene_report` writes the page of any scene; the results it needs are read from the folder
where `compare run` wrote them, and only the missing ones are computed (and written there).
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

from compare.analysis import runner
from compare.analysis.comparison import compare_scene
from compare.analysis.decompose import Decomposition, decomposition_paths
from compare.analysis.places import OUT_ROOT
from compare.base.errors import RunError
from compare.base.io import os_message
from compare.base.scene import Scene, check_runnable, load_scene
from reports import physics, plots
from reports.figures import save
from reports.pages import provenance, scene_argument, write_page


def draw_figures(comp) -> dict:
    """{file name: Figure} of the scene's page: <a>(t), dN/d ln r and fragments per event,
    both models overlaid."""
    scene = comp.scene
    panels = [
        ("mean_size.png", lambda ax: plots.mean_size(ax, comp),
         f"mean size, scene {scene.name} (shaded: each realization's steady window)"),
        ("distribution.png", lambda ax: plots.distribution(ax, comp),
         "steady size distribution, both models"),
        ("fragments.png", lambda ax: plots.fragments(
            ax, comp.particle, meanfield=plots.meanfield_fragments(comp)),
         "fragments per break-up event (paper Fig. 3; particles: whole run,\n"
         "mean field: expected at its steady state from its closure and the cascade law)"),
    ]
    figs = {}
    for name, draw, title in panels:
        fig, ax = plots.subplots(figsize=(6.4, 4.4))
        draw(ax)
        ax.set_title(title, fontsize=8)
        plots.legend(ax)
        figs[name] = fig
    return figs


def figures(comp, out: Path) -> list[Path]:
    return [save(fig, out / name) for name, fig in draw_figures(comp).items()]


def scene_report(scene: Scene, out_dir: Path, *, progress: bool = True,
                 realizations: int | None = None, command: str | None = None) -> Path:
    """The agreement page of any scene (`compare report scene`, `compare quick SCENE`): both
    models, reusing the results `compare run` wrote into out_dir and computing (and writing
    there) only the missing ones, then the agreement table, the figures and the page
    out_dir/report.md with the scene's physics page beside it."""
    check_runnable(scene)
    out_dir = runner.prepare_folder(out_dir)
    print(f"scene {scene.name}: "
          + runner.reuse_plan(scene, out_dir, realizations=realizations), flush=True)
    start = time.perf_counter()
    found: list[bool] = []
    runs = runner.run_particle(scene, realizations=realizations, progress=progress,
                               out_dir=out_dir,
                               report=lambda path, computed: found.append(not computed))
    try:
        (out_dir / "checkpoints").rmdir()
    except OSError:
        pass
    _, meanfield, computed = runner.meanfield_into(scene, out_dir, progress=progress)
    found.append(not computed)
    elapsed = time.perf_counter() - start
    comp = compare_scene(scene, runs, meanfield)
    try:
        physics_page = physics.main(out_dir, scene)
        figs = figures(comp, out_dir)
    except OSError as exc:
        raise RunError(os_message(exc, f"writing the figures into {out_dir}")) from None
    seeds = [int(r.attrs["seed"]) for r in runs]
    decomposition = _decomposition_section(scene, out_dir)
    reused = sum(found)
    if reused == len(found):
        origin = f"all {reused} results read from {out_dir} (computed before)"
    elif reused:
        origin = (f"{reused} of {len(found)} results read from {out_dir}, the others "
                  f"computed in {elapsed:.0f} s")
    else:
        origin = f"computed in {elapsed:.0f} s"
    body = [
        f"Scene `{scene.name}`: {scene.particles.N0} primaries, df = {scene.aggregates.df}, "
        f"gamma = {scene.aggregates.gamma}, rule {scene.aggregates.rule}; mean field with "
        f"kernel `{scene.meanfield.kernel}` and closure `{scene.meanfield.closure}`. "
        f"{len(runs)} particle realizations and the mean field: {origin}.",
        "",
        "## Agreement",
        "",
        comp.table(),
        "",
        f"Particle statistics: {len(runs)} realizations, "
        f"{comp.n_aggregates:.0f} aggregates per box in the steady window, "
        f"{comp.n_effective:.0f} effective independent aggregates; steady windows "
        + ", ".join(f"[{w.start:.0f}, {w.end:.0f}]" for w in comp.windows) + ".",
        "",
        *decomposition,
        *(f"![{p.stem}]({p.name})\n" for p in figs),
        f"The shared physics of this scene: [physics.md]({physics_page.name}).",
    ]
    command = command or f"compare report scene SCENE.toml --out {out_dir}"
    try:
        return write_page(out_dir / "report.md",
                          f"Particles against mean field: scene '{scene.name}'", body,
                          provenance(scene, command=command, seeds=seeds), scene=scene)
    except OSError as exc:
        raise RunError(os_message(exc, f"writing {out_dir / 'report.md'}")) from None


def _decomposition_section(scene: Scene, out_dir: Path) -> list[str]:
    """The page's section on which part of the mean field carries the error: the table
    `compare decompose` wrote into out_dir for this scene, or how to make it."""
    title = ["## Which part of the mean field carries the error", ""]
    paths = decomposition_paths(out_dir, scene)
    if not paths["nc"].exists():
        return [*title, f"Not made yet: `compare decompose` on this scene with `--out "
                        f"{out_dir}` solves the mean field with the measured kernel and "
                        f"closure crossed with the scene's and puts the table here.", ""]
    dec = Decomposition.from_dataset(runner.read_result(paths["nc"]))
    return [*title, f"Aggregation kernel x break-up closure, each theory (the scene's) or "
                    f"measured in {len(dec.seeds)} particle realizations (`compare "
                    f"decompose`; numbers in {paths['csv'].name}, {paths['nc'].name}).", "",
            dec.table(), ""]


def main(out_dir: str | Path, scene: Scene | None = None, *, progress: bool = True,
         realizations: int | None = None) -> Path:
    """`compare report quick`: the page of the `quick` scene (or the one given)."""
    scene = scene or load_scene("quick")
    runner.prepare_folder(Path(out_dir))
    return scene_report(scene, Path(out_dir), progress=progress, realizations=realizations,
                        command=f"python -m reports.scene_page {scene_argument(scene, out_dir)} "
                                f"{out_dir}")


if __name__ == "__main__":
    scene_arg = sys.argv[1] if len(sys.argv) > 1 else "quick"
    out_arg = sys.argv[2] if len(sys.argv) > 2 else OUT_ROOT / scene_arg
    print(main(out_arg, load_scene(scene_arg)))
