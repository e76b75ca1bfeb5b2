"""Every report figure rendered at tiny scale and read back as matplotlib objects: axis
labels and scales, legend entries, the drawn bins, bands and windows (not pixels)."""

import numpy as np
import pytest
from matplotlib.container import ErrorbarContainer
from matplotlib.patches import StepPatch

from compare.analysis.sweep import get_scale
from compare.base.scene import RULES
from reports import figures, plots, scene_page
from reports.results import comparisons

TINY = dict(local=True, progress=False)
SWEEPS = ("gamma", "N0", "df")


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return tmp_path_factory.mktemp("figure_cache")


@pytest.fixture(scope="module")
def rules(cache):
    return figures.rule_comparisons("tiny", root=cache, **TINY)


@pytest.fixture(scope="module")
def sweeps(cache):
    return {w: figures.sweep_comparisons(w, "tiny", root=cache, **TINY)[0] for w in SWEEPS}


@pytest.fixture(scope="module")
def steady(cache):
    """A tiny scene whose mean field reaches its steady state and whose particles break up
    (the tiny scale's own base does neither within its few tau_f)."""
    scene = get_scale("tiny").base_scene().updated({"aggregates.gamma": 2.0})
    (comp,) = comparisons([scene], root=cache, **TINY)
    assert comp.meanfield.attrs["steady"] == 1
    assert any(int(r["fragments_per_event"].sum()) for r in comp.particle)
    return comp


def legend_texts(ax) -> list[str]:
    leg = ax.get_legend()
    assert leg is not None, ax.get_title()
    return [t.get_text() for t in leg.get_texts()]


def check_log_axis(ax, which):
    """A log axis with at least two labelled ticks in view, in plain numbers."""
    axis = getattr(ax, f"{which}axis")
    assert axis.get_scale() == "log", (ax.get_title(), which)
    lo, hi = sorted(getattr(ax, f"get_{which}lim")())
    ticks = [t for t in axis.get_majorticklocs() if lo <= t <= hi]
    labels = [axis.get_major_formatter()(t) for t in ticks]
    labels = [s for s in labels if s]
    assert len(labels) >= 2, (ax.get_title(), which, lo, hi, labels)
    assert all("$" not in s and "e+" not in s for s in labels), labels


def rendered(fig, tmp_path, name):
    path = figures.save(fig, tmp_path / f"{name}.png")
    assert path.stat().st_size > 10_000
    return fig


def test_mean_size_figure(rules, steady, tmp_path):
    comps = {**rules, "large_scale": steady}
    fig = figures.draw_mean_size_by_rule(comps)
    axes = fig.axes
    assert len(axes) == len(comps)
    for ax, (rule, comp) in zip(axes, comps.items()):
        assert ax.get_title().startswith(rule)
        assert ax.get_xlabel() == r"$t / \tau_f$"
        assert r"\langle a \rangle" in ax.get_ylabel() and "primaries" in ax.get_ylabel()
        texts = legend_texts(ax)
        seeds = [int(r.attrs["seed"]) for r in comp.particle]
        for seed, win in zip(seeds, comp.windows):
            assert f"particles, seed {seed}" in texts
            assert f"steady window, seed {seed} [{win.start:.3g}, {win.end:.3g}]" in texts
        assert any(t.startswith(r"particles $\alpha_\infty$ = ") for t in texts)
        # each realization's own window, shaded over its own x range
        spans = [p for p in ax.patches if p.get_label().startswith("steady window")]
        assert len(spans) == len(comp.particle)
        for span, win in zip(spans, comp.windows):
            x0, x1 = span.get_x(), span.get_x() + span.get_width()     # a Rectangle
            assert (x0, x1) == pytest.approx((win.start, win.end))
        if comp is steady:
            assert "mean field <a>(t)" in texts
            assert any(t.startswith(r"mean field $\alpha_\infty$ = ") for t in texts)
    rendered(fig, tmp_path, "mean_size")


def test_fragments_figure_overlays_both_models(rules, steady, tmp_path):
    comps = {**rules, "large_scale": steady}
    fig = figures.draw_fragments_by_rule(comps)
    (ax,) = fig.axes
    assert ax.get_yscale() == "log" and ax.get_ylabel() == "% of break-up events"
    assert ax.get_xlabel() == "fragments per break-up event"
    texts = legend_texts(ax)
    for rule, comp in comps.items():
        assert f"particles, {rule} ({len(comp.particle)} realizations)" in texts
    assert "mean field, large_scale (expected at its steady state)" in texts
    line = next(ln for ln in ax.get_lines() if ln.get_label().startswith("mean field"))
    assert 99.0 < line.get_ydata().sum() <= 100.0 + 1e-9      # shares of the mean field
    bars = [c for c in ax.containers if c.get_label().startswith("particles, large_scale")]
    assert bars and sum(b.get_height() for b in bars[0]) == pytest.approx(100.0)
    check_log_axis(ax, "y")
    rendered(fig, tmp_path, "fragments")


@pytest.mark.parametrize("which", SWEEPS)
def test_alpha_tau_sweep_figures(sweeps, which, tmp_path):
    fig = figures.draw_alpha_tau_sweep(sweeps[which], which)
    alpha, tau = fig.axes
    assert "alpha_\\infty" in alpha.get_ylabel() and "tau_\\infty" in tau.get_ylabel()
    for ax in (alpha, tau):
        assert ax.get_xlabel() == figures.SWEEP_LABELS[which]
        if which == "N0":
            check_log_axis(ax, "x")
    check_log_axis(alpha, "y")
    texts = legend_texts(tau)              # beside the panels, covering neither
    fig.canvas.draw()
    box = tau.get_legend().get_window_extent(fig.canvas.get_renderer())
    assert not any(box.overlaps(ax.get_window_extent()) for ax in (alpha, tau))
    for rule in RULES:
        if sweeps[which].get(rule):
            assert f"{rule}, particles (mean ± standard error)" in texts
    bars = [c for c in alpha.containers if isinstance(c, ErrorbarContainer)]
    assert bars and all(c.has_yerr for c in bars)
    rendered(fig, tmp_path, f"sweep_{which}")


@pytest.mark.parametrize("which", SWEEPS)
def test_distribution_sweep_figures(sweeps, which, tmp_path):
    fig = figures.draw_distributions_sweep(sweeps[which], which)
    assert len(fig.axes) == len(RULES)
    for ax, rule in zip(fig.axes, RULES):
        pts = sweeps[which].get(rule, [])
        if not pts:
            continue
        assert ax.get_xlabel() == plots.RADIUS_LABEL and ax.get_ylabel() == plots.DENSITY_LABEL
        check_log_axis(ax, "x")
        check_log_axis(ax, "y")
        texts = legend_texts(ax)
        steps = [p for p in ax.patches if isinstance(p, StepPatch)]
        for value, comp in pts:
            tag = f"{which} = {value:g}"
            assert f"particles, {tag} (mean of {len(comp.particle)} realizations)" in texts
            assert f"particles, {tag}: ±1 standard error" in texts
            # the particles' line is dN/d ln r on the drawn bin edges (not counts per bin)
            line = next(p for p in steps if p.get_label().startswith(f"particles, {tag} ("))
            values, edges = line.get_data()[:2]
            np.testing.assert_array_equal(edges, comp.edges)
            np.testing.assert_allclose(values, comp.dist_particle / np.diff(np.log(edges)))
            if comp.dist_meanfield is not None:
                assert f"mean field, {tag} ({comp.scene.meanfield.closure})" in texts
    # each legend beneath its panel: over no panel's data
    figures.finish(fig)
    renderer = fig.canvas.get_renderer()
    for ax in fig.axes:
        if ax.get_legend() is not None:
            box = ax.get_legend().get_window_extent(renderer)
            assert not any(box.overlaps(other.get_window_extent()) for other in fig.axes)
    rendered(fig, tmp_path, f"distributions_{which}")


def test_quick_scene_figures(steady, tmp_path):
    figs = scene_page.draw_figures(steady)
    assert list(figs) == ["mean_size.png", "distribution.png", "fragments.png"]
    (ms,) = figs["mean_size.png"].axes
    assert "mean field <a>(t)" in legend_texts(ms) and "steady window" in ms.get_title()
    (dist,) = figs["distribution.png"].axes
    check_log_axis(dist, "x")
    check_log_axis(dist, "y")
    texts = legend_texts(dist)
    R = len(steady.particle)
    assert f"particles (mean of {R} realizations)" in texts
    assert "particles: ±1 standard error" in texts
    assert f"mean field ({steady.scene.meanfield.closure})" in texts
    band = next(p for p in dist.patches if p.get_label() == "particles: ±1 standard error")
    assert isinstance(band, StepPatch) and band.get_fill()
    (frag,) = figs["fragments.png"].axes
    check_log_axis(frag, "y")
    assert {f"particles ({R} realizations)",
            "mean field (expected at its steady state)"} <= set(legend_texts(frag))
    for name, fig in figs.items():
        rendered(fig, tmp_path, name[:-4])


def test_readable_log_ticks_over_narrow_and_wide_ranges():
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3)
    for ax, (lo, hi) in zip(axes, [(0.9, 1.2), (0.03, 0.7), (1e-6, 1e3)]):
        plots.log_axis(ax, "y", lo, hi)
        check_log_axis(ax, "y")
    plt.close(fig)
