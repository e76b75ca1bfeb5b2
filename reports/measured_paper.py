"""The measured mean field at the paper's base point: the 2 x 2 decomposition of each rule.

For each variant of the base point (scene `paper`: large-scale, uniform, erosion with the
zeta-free threshold, and erosion with zeta in Eq. 17, whose aggregates reach ~5000
primaries: its four solves run on the sectional grid, `compare.analysis.measured_meanfield`) the
particle realizations are run (or read) through `compare.analysis.runner.run_particle` into
reports/out/measured_paper/<variant>/, and `compare.analysis.decompose.decompose` solves the mean
field with kernel {theory, measured} x closure {theory, measured}, the measured ones net of
sibling re-merges (`compare.analysis.measure`, tallies="net"), the measured closure continued past
the tallies by the theory's (`compare.analysis.measured_closure`). The page
reports/paper/measured.md holds the four tables; the decompositions' own files are in the variants'
folders.

    python -m reports.measured_paper [--realizations 2] [--only VARIANT] [--page]
"""

from __future__ import annotations

import time
from pathlib import Path

from compare.analysis import runner
from compare.analysis.decompose import decompose, decomposition_paths
from compare.analysis.places import OUT_ROOT, PAPER_DATA
from compare.base.io import write_text
from compare.base.options import Parser, positive_int
from compare.base.scene import load_scene
from reports.pages import provenance

VARIANTS = {
    "large_scale": {},
    "uniform": {"aggregates.rule": "uniform"},
    "erosion_zeta0": {"aggregates.rule": "erosion", "aggregates.zeta_threshold": 0.0},
    "erosion": {"aggregates.rule": "erosion"},
}
OUT = OUT_ROOT / "measured_paper"
PAGE = PAPER_DATA / "measured.md"


def variant_table(name: str, realizations: int, out: Path | None = None, *,
                  compute: bool = True) -> str:
    """The decomposition of one variant (Markdown): read from its folder under `out`
    (default OUT) when it was computed before, else computed and written there (or, with
    `compute` false, a line saying how to compute it)."""
    scene = load_scene("paper").updated(VARIANTS[name])
    folder = Path(OUT if out is None else out) / name
    md = decomposition_paths(folder, scene)["md"]
    if md.exists():
        print(f"kept {md} (computed before)")
    elif not compute:
        return (f"Not computed yet: `python -m reports.measured_paper --only {name} "
                f"--realizations {realizations}` computes it (its particle runs and the four "
                f"solves), then `python -m reports.measured_paper --page` puts it here.")
    else:
        runs = runner.run_particle(scene, realizations=realizations, out_dir=folder,
                                   progress=False)
        start = time.perf_counter()
        result = decompose(scene, runs, case_timeout=3600.0)
        print(f"{name}: four solves in {time.perf_counter() - start:.0f} s", flush=True)
        result.write(folder, command=f"python -m reports.measured_paper --only {name} "
                                     f"--realizations {realizations}")
    lines = md.read_text().split("\n")[1:]      # without its title and its own command
    return "\n".join(line for line in lines if not line.startswith("Regenerate:")).strip()


def shares_table(names, out: Path | None = None) -> list[str]:
    """Markdown lines: each computed variant's error of theory x theory and the kernel's and
    closure's shares of alpha_inf, in primaries and in % of the particles' value."""
    from compare.analysis.decompose import read_decomposition

    lines = ["| variant | particles alpha_inf | theory x theory | kernel's share | closure's "
             "share | interaction | left with both measured | grid |",
             "|---|---|---|---|---|---|---|---|"]
    for name in names:
        scene = load_scene("paper").updated(VARIANTS[name])
        d = read_decomposition(Path(OUT if out is None else out) / name, scene)
        if d is None:
            continue
        a = d.alpha_particle.value
        sh = d.shares()

        def cell(key, sh=sh, a=a):
            v = sh[key]["alpha_inf"]
            return f"{v:+.3g} ({100 * v / a:+.1f}%)"

        mf = d.scene.meanfield
        grid = (f"discrete to {mf.max_size}" if mf.grid == "discrete"
                else f"sectional to {mf.max_size}")
        lines.append(f"| {name} | {a:.4g} ± {d.alpha_particle.stderr:.2g} | "
                     f"{d.cell('theory', 'theory').alpha_inf:.4g} | {cell('kernel')} | "
                     f"{cell('closure')} | {cell('interaction')} | "
                     f"{cell('left with both measured')} | {grid} |")
    return lines if len(lines) > 2 else []


def main(argv=None) -> int:
    p = Parser(prog="python -m reports.measured_paper",
               description=__doc__.splitlines()[0])
    p.add_argument("--realizations", type=positive_int, default=2,
                   help="particle realizations per variant (default: 2)")
    p.add_argument("--only", action="append", choices=sorted(VARIANTS),
                   help="compute this variant only; the page is written when all four are "
                        "there (default: every variant, then the page)")
    p.add_argument("--page", action="store_true",
                   help="compute nothing: write the page from the variants computed so far, "
                        "each missing one marked (default: compute what is missing)")
    args = p.parse_args(argv)
    names = list(VARIANTS) if args.page else (args.only or list(VARIANTS))
    parts = ["# The measured mean field at the paper's base point", "",
             "Scene `paper` (gamma 8, N0 100000, df 2, dt 0.01, W1 0.1, t_end 500), "
             f"{args.realizations} particle realizations per variant (seeds 0 ..), mean field "
             "on the discrete grid (on the sectional grid where the automatic end passes "
             "4096 sizes, the per-size tallies spread on its pivots: erosion with zeta in Eq. "
             "17), kernel `ghost` and closure `formation_crossing` as theory, "
             "the measured ones from the runs' tallies net of sibling re-merges, the "
             "measured closure continued past its last dense size class by the theory's at "
             "the tallies' level (docs/meanfield.md, \"The measured closure past the "
             "tallies\"). Regenerate: `python -m reports.measured_paper`.", ""]
    tables = [variant_table(name, args.realizations, compute=not args.page)
              for name in names]
    summary = shares_table(names)
    if summary:
        parts += ["## The shares of alpha_inf at a glance", "",
                  "From the four tables below: the error of the theory's mean field is "
                  "theory x theory minus the particles; the kernel's share is measured kernel "
                  "x theory closure minus theory x theory, the closure's share theory kernel x "
                  "measured closure minus theory x theory (in brackets: % of the particles' "
                  "alpha_inf).", ""] + summary + [""]
    for name, table in zip(names, tables):
        parts += [f"## {name}", "", table, ""]
    parts += provenance(load_scene("paper"), command="python -m reports.measured_paper",
                        seeds=list(range(args.realizations)))
    if set(names) == set(VARIANTS):
        write_text(PAGE, "\n".join(parts) + "\n")
        print(f"wrote {PAGE}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
