"""Every report module runs at tiny size, and none is left without a test."""

import functools
import importlib
import pkgutil
from pathlib import Path

import numpy as np
import pytest
from matplotlib.collections import PathCollection
from matplotlib.figure import Figure

import reports
from compare.base.scene import load_scene

TESTED: set[str] = set()


def covers(name):
    """Mark the test that runs report module `name`; the test fails unless it calls
    reports.<name>.main."""
    def mark(fn):
        TESTED.add(name)

        @functools.wraps(fn)
        def run(*args, **kwargs):
            module = importlib.import_module(f"reports.{name}")
            real, calls = module.main, []

            def spy(*a, **k):
                calls.append(1)
                return real(*a, **k)

            module.main = spy
            try:
                out = fn(*args, **kwargs)
            finally:
                module.main = real
            assert calls, f"the test of report {name} does not run reports.{name}.main"
            return out
        return run
    return mark


def _finite_points(vertices) -> int:
    v = np.asarray(vertices, dtype=float).reshape(-1, 2)
    return int(np.isfinite(v).all(axis=1).sum())


def empty_axes(fig) -> list[str]:
    """The axes of a figure that show no data: no line with a finite point, no collection
    with finite vertices or offsets, no patch (stairs, bars) with finite corners, no image
    (axes turned off and colour bars aside)."""
    out = []
    for ax in fig.axes:
        if not (ax.get_visible() and ax.axison) or ax.get_label() == "<colorbar>":
            continue
        lines = any(_finite_points(line.get_xydata()) for line in ax.lines
                    if line.get_visible() and len(line.get_xydata()))
        # markers (scatter) are offsets of one path; bands and error bars are paths
        collections = any(
            _finite_points(c.get_offsets()) if isinstance(c, PathCollection) else
            any(_finite_points(path.vertices) >= 2 for path in c.get_paths())
            for c in ax.collections if c.get_visible())
        patches = any(_finite_points(p.get_patch_transform().transform_path(
            p.get_path()).vertices) >= 2 for p in ax.patches if p.get_visible())
        if not (lines or collections or patches or ax.images):
            out.append(ax.get_title() or ax.get_ylabel() or f"axes {fig.axes.index(ax)}")
    return out


# Fig. 3 at the tiny scale: its base sees no break-up within its few tau_f and its mean
# field no steady state, so the panel is empty (tests/test_figures.py draws it from a tiny
# scene that does both)
EMPTY_AT_TINY_SCALE = {"fig3_fragments.png"}


@pytest.fixture(autouse=True)
def figures_show_data(monkeypatch):
    """Every figure a report saves here shows data in every axes: an empty panel (a curve
    of NaN, a sweep with no points) fails the test that made it."""
    real = Figure.savefig

    def checked(fig, *args, **kwargs):
        name = Path(str(args[0])).name if args else ""
        empty = empty_axes(fig)
        assert name in EMPTY_AT_TINY_SCALE or not empty, \
            f"figure {name} has axes without data: {empty}"
        return real(fig, *args, **kwargs)

    monkeypatch.setattr(Figure, "savefig", checked)


def assert_figure(path: Path, *, width: int = 300, height: int = 200) -> None:
    """A PNG that decodes, at least width x height pixels, with data drawn in colour (the
    frames and text are grey: at least 1e-3 of the pixels saturated), Fig. 3 at the tiny
    scale aside (EMPTY_AT_TINY_SCALE)."""
    import matplotlib.image as mpimg

    img = mpimg.imread(path)[..., :3]
    assert img.shape[0] >= height and img.shape[1] >= width, (path, img.shape)
    if Path(path).name not in EMPTY_AT_TINY_SCALE:
        coloured = float((img.max(axis=-1) - img.min(axis=-1) > 0.25).mean())
        assert coloured > 1e-3, (path, coloured)


def tiny_scene():
    return load_scene("quick").updated({"flow.kmax2": 2})


@covers("physics")
def test_physics_page(tmp_path):
    from reports import physics

    page = physics.main(tmp_path, tiny_scene())
    text = page.read_text()
    for fig in ("aggregate_laws.png", "fragment_laws.png", "shear_law.png"):
        assert_figure(tmp_path / fig)
        assert fig in text
    assert "regenerate:" in text and "hash" in text


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    """One cache of tiny-scale points shared by every figure (as in a real report run)."""
    return tmp_path_factory.mktemp("cache")


TINY = dict(scale="tiny", local=True, progress=False)
FIGURES = ["fig2_mean_size", "fig3_fragments", "fig4_gamma", "fig5_distributions_gamma",
           "fig6_N0", "fig7_distributions_N0", "fig8_df", "fig9_distributions_df"]
for _name in FIGURES:
    TESTED.add(_name)
TESTED.add("study")   # tests/test_study.py


@pytest.mark.parametrize("name", FIGURES)
def test_paper_figures_at_tiny_scale(name, cache, tmp_path):
    import importlib

    module = importlib.import_module(f"reports.{name}")
    path = module.main(tmp_path, root=cache, **TINY)
    assert path.name == f"{name}.png"
    assert_figure(path)


@covers("paper")
def test_paper_report_at_tiny_scale(cache, tmp_path):
    from reports import paper

    page = paper.main(tmp_path, root=cache, **TINY).read_text()
    assert "## Findings of the paper" in page
    # every finding row carries a verdict, and the seeds and versions are stated
    section = page.split("## Findings of the paper", 1)[1].split("\n## ", 1)[0]
    rows = [line for line in section.splitlines() if line.startswith("| ") and "**" in line]
    verdicts = [r.rsplit("|", 2)[-2].strip() for r in rows]
    assert len(verdicts) >= 6
    assert set(verdicts) <= {"**reproduced**", "**not reproduced**"}
    # the ordering rows' verdicts agree with the alpha_inf values they print (rounded to 3
    # digits: an order strict in print is strict, and a true order is at least weak in print)
    ordering = [r for r in rows if r.startswith(
        ("| alpha_inf: large-scale > uniform > erosion (particles) |",
         "| alpha_inf: large-scale > uniform > erosion (mean field) |"))]
    assert len(ordering) == 2, ordering
    for row in ordering:
        cells = [c.strip() for c in row.strip("|").split("|")]
        a = {rule: float(v) for rule, v in (part.split() for part in cells[1].split(", "))}
        strict = a["large_scale"] > a["uniform"] > a["erosion"]
        weak = a["large_scale"] >= a["uniform"] >= a["erosion"]
        assert ((cells[2] == "**reproduced**" and weak)
                or (cells[2] == "**not reproduced**" and not strict)), row
    assert "seeds:" in page and "versions:" in page
    for fig in FIGURES:
        assert f"{fig}.png" in page


@covers("scene_page")
def test_scene_page_at_tiny_scale(tmp_path):
    from compare.analysis.sweep import get_scale
    from reports import scene_page

    # weaker aggregates than the tiny base: break-ups, so that every panel has data
    scene = get_scale("tiny").base_scene().updated({"aggregates.gamma": 2.0})
    page = scene_page.main(tmp_path, scene, progress=False).read_text()
    assert "## Agreement" in page and "alpha_inf" in page and "tau_inf" in page
    for fig in ("mean_size.png", "distribution.png", "fragments.png"):
        assert_figure(tmp_path / fig)
    assert (tmp_path / "physics.md").is_file()


# modules of reports/ that are not a report: the registry, the drawing code the figures
# share (tested in tests/test_figures.py), the calibration's page, which `compare
# calibrate` writes (tested in tests/test_calibrate.py and tests/test_figure_artists.py),
# the figure `compare sweep` draws (tested in tests/test_sweep.py), and what the pages
# share: their provenance and writing (`pages`) and the comparisons behind the figures
# (`results`)
HELPERS = {"registry", "figures", "plots", "calibration_page", "sweep_figure", "pages",
           "results"}


def report_modules():
    return sorted(m.name for m in pkgutil.iter_modules([str(Path(reports.__file__).parent)])
                  if not m.name.startswith("_") and not m.ispkg and m.name not in HELPERS)


def test_every_report_module_has_a_test():
    missing = set(report_modules()) - TESTED
    assert not missing, f"report modules without a test: {sorted(missing)}"


@covers("kernels")
def test_kernel_figure_at_tiny_scale(cache, tmp_path):
    from reports import kernels

    path = kernels.main(tmp_path, root=cache, **TINY)
    assert path.name == "kernels.png"
    assert_figure(path)


@covers("measured_paper")
def test_measured_paper_page_from_decompositions_computed_before(tmp_path, monkeypatch):
    """The page holds each variant's decomposition as written (without its title and its
    own command) and the command that regenerates it; nothing is run when every
    decomposition is there."""
    from compare.analysis.decompose import decomposition_paths
    from compare.base.scene import load_scene
    from reports import measured_paper as mp

    monkeypatch.setattr(mp, "OUT", tmp_path / "out")
    monkeypatch.setattr(mp, "PAGE", tmp_path / "measured.md")
    for name, changes in mp.VARIANTS.items():
        md = decomposition_paths(tmp_path / "out" / name,
                                 load_scene("paper").updated(changes))["md"]
        md.parent.mkdir(parents=True)
        md.write_text(f"# title {name}\n\n| table of {name} |\n\nRegenerate: `elsewhere`\n")
    assert mp.main([]) == 0
    page = (tmp_path / "measured.md").read_text()
    for name in mp.VARIANTS:
        assert f"## {name}" in page and f"| table of {name} |" in page
        assert f"# title {name}" not in page
    assert "elsewhere" not in page and "python -m reports.measured_paper" in page


def test_measured_paper_page_marks_a_variant_not_computed_and_computes_nothing(
        tmp_path, monkeypatch):
    """--page writes the page from the variants there, each missing one marked with the
    command that computes it; no particle run or solve starts."""
    from compare.analysis.decompose import decomposition_paths
    from compare.base.scene import load_scene
    from reports import measured_paper as mp

    monkeypatch.setattr(mp, "OUT", tmp_path / "out")
    monkeypatch.setattr(mp, "PAGE", tmp_path / "measured.md")

    def refuse(*args, **kwargs):
        raise AssertionError("--page must compute nothing")

    monkeypatch.setattr(mp.runner, "run_particle", refuse)
    monkeypatch.setattr(mp, "decompose", refuse)
    present = [n for n in mp.VARIANTS if n != "erosion"]
    for name in present:
        md = decomposition_paths(tmp_path / "out" / name,
                                 load_scene("paper").updated(mp.VARIANTS[name]))["md"]
        md.parent.mkdir(parents=True)
        md.write_text(f"# title {name}\n\n| table of {name} |\n")
    assert mp.main(["--page"]) == 0
    page = (tmp_path / "measured.md").read_text()
    for name in present:
        assert f"| table of {name} |" in page
    section = page.split("## erosion\n", 1)[1]
    assert section.lstrip().startswith("Not computed yet: `python -m reports.measured_paper "
                                       "--only erosion")


def test_measured_paper_has_erosion_with_zeta_in_the_threshold():
    """Every rule of the base point, erosion with zeta in Eq. 17 (the rule's 0.6) as well as
    with the zeta-free threshold."""
    from compare.base.scene import load_scene
    from reports import measured_paper as mp

    breaks = {name: load_scene("paper").updated(c).aggregates for name, c in
              mp.VARIANTS.items()}
    assert {a.rule for a in breaks.values()} == {"large_scale", "uniform", "erosion"}
    assert breaks["erosion"].rule == "erosion" and breaks["erosion"].zeta_break == 0.6
    assert breaks["erosion_zeta0"].zeta_break == 0.0


def _sweep_point(alpha, tau):
    from types import SimpleNamespace

    from compare.analysis.observables import Estimate

    return SimpleNamespace(alpha_particle=Estimate(alpha, 0.0, 1),
                           tau_particle=Estimate(tau, 0.0, 1), alpha_meanfield=None,
                           tau_meanfield=None)


def test_the_gamma_and_df_trend_findings_follow_the_slopes():
    from reports.paper import findings

    def verdict(rows, start):
        return next(v for t, _, v in rows if t.startswith(start))

    gamma = (4.0, 8.0, 12.0)
    # alpha = slope * gamma: large-scale 3 per unit, uniform 2, erosion 1
    paper_like = {r: [(g, _sweep_point(k * g, 100.0)) for g in gamma]
                  for r, k in (("large_scale", 3.0), ("uniform", 2.0), ("erosion", 1.0))}
    rows = findings({}, {"gamma": paper_like})
    assert verdict(rows, "alpha_inf rises with gamma") == "reproduced"
    swapped = {**paper_like, "erosion": paper_like["large_scale"],
               "large_scale": paper_like["erosion"]}
    assert verdict(findings({}, {"gamma": swapped}),
                   "alpha_inf rises with gamma") == "not reproduced"
    falling = {**paper_like, "erosion": [(g, _sweep_point(20.0 - g, 100.0)) for g in gamma]}
    assert verdict(findings({}, {"gamma": falling}),
                   "alpha_inf rises with gamma") == "not reproduced"
    df = (1.5, 1.9, 2.3)
    rising = {r: [(d, _sweep_point(10.0, 100.0 * d)) for d in df]
              for r in ("large_scale", "uniform", "erosion")}
    assert verdict(findings({}, {"df": rising}), "tau_inf rises with df") == "reproduced"
    one_falls = {**rising, "uniform": [(d, _sweep_point(10.0, 300.0 - 100.0 * d)) for d in df]}
    assert verdict(findings({}, {"df": one_falls}),
                   "tau_inf rises with df") == "not reproduced"


def test_distribution_shapes_are_read_per_unit_radius_whatever_the_bins():
    """`distribution_shape` on counts made from known densities dN/dr on the shared geometric
    bins (each bin's count the density's exact integral over it): a flat density is a plateau
    although the wider bins hold more, a falling exponential peaks at the smallest size and
    fits an exponential better than a power law, and a hump peaks inside."""
    from compare.analysis.observables import radius_bins
    from reports.paper import distribution_shape

    edges = radius_bins(1.0, 2.0, 400)
    lo, hi = edges[:-1], edges[1:]
    lam = 4.0
    flat = distribution_shape(hi - lo, edges)
    assert flat["plateau"] > 0.999 and flat["log_peak"] == len(lo) - 1
    falling = distribution_shape(lam * (np.exp(-lo / lam) - np.exp(-hi / lam)), edges)
    assert falling["peak"] == 0 and falling["log_peak"] > 0
    assert falling["tail_r2"] > 0.999 > falling["power_r2"]
    # r exp(-r / mu): dN/dr peaks at r = mu, inside the range; the first bins (r ~ 1) hold
    # about 0.3 of its density there
    mu = 8.0
    F = lambda r: -mu * (r + mu) * np.exp(-r / mu)   # noqa: E731 (its antiderivative)
    hump = distribution_shape(F(hi) - F(lo), edges)
    centres = 0.5 * (lo + hi)
    assert hump["peak"] == int(np.argmin(abs(centres - mu))) > 0
    assert hump["plateau"] < 0.35


def test_the_ordering_holds_at_every_n0_or_names_where_not():
    from reports.paper import findings

    n0s = (25_000.0, 50_000.0, 100_000.0)
    ordered = {r: [(n, _sweep_point(k * n / 1e4, 100.0)) for n in n0s]
               for r, k in (("large_scale", 3.0), ("uniform", 2.0), ("erosion", 1.0))}
    rows = {t: (num, v) for t, num, v in findings({}, {"N0": ordered})}
    assert rows["alpha_inf: large-scale > uniform > erosion at every N0 (particles)"] == (
        "3 of 3 N0 values", "reproduced")
    # erosion above uniform at N0 = 50 000 only
    one_off = {**ordered, "erosion": [(n, _sweep_point((2.5 if n == 50_000.0 else 1.0)
                                                       * n / 1e4, 100.0)) for n in n0s]}
    rows = {t: (num, v) for t, num, v in findings({}, {"N0": one_off})}
    assert rows["alpha_inf: large-scale > uniform > erosion at every N0 (particles)"] == (
        "2 of 3 N0 values (not at 50000)", "not reproduced")


def test_a_fitted_trend_carries_the_error_of_its_points():
    """Least squares over gamma = 4, 8, 12 with every point's standard error s: the slope's
    error is s / sqrt(sum (g - mean)^2) = s / sqrt(32)."""
    from types import SimpleNamespace

    from compare.analysis.observables import Estimate
    from reports.paper import findings

    def point(alpha):
        return SimpleNamespace(alpha_particle=Estimate(alpha, 32 ** 0.5, 5),
                               tau_particle=Estimate(100.0, 0.0, 5), alpha_meanfield=None,
                               tau_meanfield=None)

    sweep = {r: [(g, point(k * g)) for g in (4.0, 8.0, 12.0)]
             for r, k in (("large_scale", 3.0), ("uniform", 2.0), ("erosion", 1.0))}
    numbers = next(n for t, n, _ in findings({}, {"gamma": sweep})
                   if t.startswith("alpha_inf rises with gamma"))
    assert numbers == "large_scale +3 ± 1, uniform +2 ± 1, erosion +1 ± 1"


def test_the_df_rise_is_read_from_the_paper_s_ends_or_extrapolated():
    from reports.paper import findings

    def rows(dfs, fold):
        rate = np.log(fold) / 0.8
        sweep = {r: [(d, _sweep_point(2.0 * np.exp(rate * (d - 1.5)), 100.0)) for d in dfs]
                 for r in ("large_scale", "uniform", "erosion")}
        return next((n, v) for t, n, v in findings({}, {"df": sweep})
                    if t.startswith("alpha_inf rises ~100-fold"))

    numbers, verdict = rows((1.5, 1.9, 2.3), 100.0)
    assert verdict == "reproduced" and numbers.startswith("large_scale x100 (fit x100)")
    assert rows((1.5, 1.9, 2.3), 1000.0)[1] == "not reproduced"
    numbers, verdict = rows((1.8, 2.0, 2.2), 100.0)      # no end in the sweep: the fit's
    assert verdict == "reproduced" and numbers.startswith("large_scale x100 (fit)")
    assert rows((1.8, 2.0, 2.2), 10.0)[1] == "not reproduced"


@covers("dt_convergence")
def test_dt_convergence_page_computes_only_missing_rows(tmp_path, monkeypatch):
    from reports import dt_convergence as dc

    calls = []

    def fake(variant, closure, dt):
        calls.append((variant, closure, dt))
        alpha = 30.0 + 10.0 * dt**0.5 if closure == "first_passage" else 30.0 * (dt / 0.01)**0.1
        return {"variant": variant, "closure": closure, "dt": dt, "alpha_inf": alpha,
                "tau_inf": 150.0, "steady": 1, "wall_s": 0.1, "version": "v0"}

    monkeypatch.setattr(dc, "solve_row", fake)
    page = dc.main(tmp_path).read_text()
    planned = list(dc.planned_rows())
    assert len(calls) == len(planned) == 2 * (3 * len(dc.DTS) + 2)
    # the crossing law falls by 2^-0.1 - 1 = -6.7 % per halving; first passage at dt = 0
    assert "-6.7%, -6.7%" in page
    fp_alpha = next(line for line in page.splitlines()
                    if line.startswith(f"| first_passage | {30 + 10 * 0.02**0.5:.4g} |"))
    assert fp_alpha.endswith("| 30 |")      # the continuous limit, dt = 0
    calls.clear()
    dc.main(tmp_path)
    assert calls == []
    (tmp_path / dc.CSV_NAME).write_text((tmp_path / dc.CSV_NAME).read_text().rsplit("\n", 2)[0]
                                        + "\n")
    dc.main(tmp_path)
    assert calls == [planned[-1]]


def test_measured_paper_summary_gives_each_variants_shares(tmp_path, monkeypatch):
    """The page's summary reads each variant's decomposition file and gives the kernel's
    share (measured kernel x theory closure - theory x theory), the closure's (theory kernel
    x measured closure - theory x theory) and what is left against the particles, in
    primaries and in % of the particles' alpha_inf, with the grid the cells ran on."""
    from compare.analysis.decompose import PARTS, Cell, Decomposition
    from compare.analysis.observables import Estimate
    from compare.base.scene import load_scene
    from reports import measured_paper as mp

    values = {("theory", "theory"): 30.0, ("measured", "theory"): 33.0,
              ("theory", "measured"): 36.0, ("measured", "measured"): 38.5}
    scene = load_scene("paper").updated(mp.VARIANTS["uniform"])
    cells = {(k, c): Cell(k, c, values[(k, c)], 170.0, 0.1, 0.09, 0.11, 0.001, 1.0, 40.0,
                          True) for k in PARTS for c in PARTS}
    d = Decomposition(scene.updated({"meanfield.grid": "discrete", "meanfield.max_size": 999}),
                      scene, Estimate(40.0, 0.5, 2, True), Estimate(180.0, 1.0, 2, True),
                      41.0, 0.002, 1e5, [0, 1], cells)
    d.write(tmp_path / "uniform")
    lines = mp.shares_table(["large_scale", "uniform"], out=tmp_path)
    assert len(lines) == 3                      # header, rule, the one variant computed
    row = lines[2]
    assert row.startswith("| uniform | 40 ± 0.5 | 30 |")
    for text in ("+3 (+7.5%)", "+6 (+15.0%)", "-0.5 (-1.2%)", "-1.5 (-3.8%)",
                 "discrete to 999"):
        assert text in row, text


def test_the_fragments_figure_leaves_out_a_mean_field_whose_events_are_not_per_size():
    """A first_passage or measured mean field has no law of fragments per event from the
    size-only cascade (`smoluchowski_model.events` refuses to build it): the scene page's
    fragments figure shows the particles alone instead of failing the page."""
    from types import SimpleNamespace

    import xarray as xr

    from compare.base.scene import load_scene
    from reports import plots

    for closure in ("first_passage", "measured"):
        comp = SimpleNamespace(scene=load_scene("quick").updated(
            {"meanfield.closure": closure}), meanfield=xr.Dataset(attrs={"steady": 1}))
        assert plots.meanfield_fragments(comp) is None
