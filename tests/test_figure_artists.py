"""The figures read through their artists: a colour per variant, whole-number ticks for
counts, no two tick labels overlapping, legends beside the data rather than on it, the
runaway point marked, units and titles that say what is drawn, and logarithmic axes where
the values span decades. The study's figures are drawn from the committed data
(reports/paper), read only."""

import importlib
from pathlib import Path

import matplotlib
import numpy as np
import pytest

from compare.analysis import calibrate as cal
from compare.base.scene import load_scene
from reports import calibration_page, physics, plots
from reports.figures import finish
from reports.study.data import Data
from reports.study.definition import get_study
from reports.study.figures import draw_study_figures
from reports.study.rows import ran_away

matplotlib.use("agg")
ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def study():
    data = Data(get_study("full"), ROOT / "reports" / "paper")
    figs = draw_study_figures(data)
    for fig in figs.values():
        finish(fig)
    yield data, figs
    import matplotlib.pyplot as plt

    for fig in figs.values():
        plt.close(fig)


def _collisions(fig) -> list[str]:
    fig.canvas.draw()
    out = []
    for k, ax in enumerate(fig.axes):
        for name, axis in (("x", ax.xaxis), ("y", ax.yaxis)):
            boxes = plots.tick_label_boxes(fig, axis)
            for i, a in enumerate(boxes):
                for b in boxes[i + 1:]:
                    if a.overlaps(b):
                        out.append(f"axes {k} ({ax.get_title()[:30]!r}) {name}")
    return out


def test_no_tick_labels_collide_in_any_study_figure(study):
    _, figs = study
    bad = {name: c for name, fig in figs.items() if (c := _collisions(fig))}
    assert not bad, bad


def test_fig3_has_a_colour_per_variant_and_whole_number_ticks(study):
    data, figs = study
    ax = figs["fig3_fragments.png"].axes[0]
    colours = {}
    for container in ax.containers:
        if isinstance(container, matplotlib.container.BarContainer) and container.patches:
            colours[container.get_label()] = matplotlib.colors.to_hex(
                container.patches[0].get_facecolor(), keep_alpha=False)
    assert len(colours) == len(data.study.variants), colours
    assert len(set(colours.values())) == len(colours), colours
    lo, hi = ax.get_xlim()
    ticks = [t for t in ax.get_xticks() if lo <= t <= hi]
    assert ticks and all(float(t).is_integer() for t in ticks), ticks


@pytest.mark.parametrize("name", ["fig4_gamma.png", "fig5_distributions_gamma.png",
                                  "fig6_N0.png", "fig7_distributions_N0.png", "fig8_df.png",
                                  "fig9_distributions_df.png"])
def test_the_legend_covers_no_data(study, name):
    fig = study[1][name]
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    legends = [a.get_legend() for a in fig.axes if a.get_legend() is not None]
    assert legends, "no legend"
    for legend in legends:
        box = legend.get_window_extent(renderer)
        for ax in fig.axes:
            assert not box.overlaps(ax.get_window_extent(renderer)), ax.get_title()


def test_fig8_marks_the_points_where_realizations_ran_away(study):
    data, figs = study
    df_values = next(v for g, _, v in data.study.groups if g == "df")
    expected = set()
    for j, var in enumerate(data.study.variants):
        for x in df_values:
            p = data.point(var.name, df=x)
            if p is not None and any(ran_away(r) for r, _ in data.particle_rows(p)):
                expected.add((j, float(x)))
    assert expected, "the committed study has a runaway point (erosion, df = 2.3)"
    axes = np.asarray(figs["fig8_df.png"].axes[:2 * len(data.study.variants)]).reshape(
        2, len(data.study.variants))
    marked = set()
    for j in range(axes.shape[1]):
        for line in axes[0, j].get_lines():             # vertical lines: x constant
            xs = np.ravel(line.get_xdata())
            if xs.size == 2 and xs[0] == xs[1] and line.get_linestyle() == ":":
                marked.add((j, float(xs[0])))
    assert marked == expected
    labels = {lab for ax in axes.ravel() for lab in ax.get_legend_handles_labels()[1]}
    assert any("runaway" in lab for lab in labels)


@pytest.mark.parametrize("name", ["fig4_gamma.png", "fig6_N0.png", "fig8_df.png"])
def test_alpha_axes_are_logarithmic_where_alpha_spans_decades(study, name):
    fig = study[1][name]
    for ax in fig.axes[:4]:                         # the alpha row
        data = []
        for line in ax.get_lines():
            xs = np.asarray(line.get_xdata(), float).ravel()
            if xs.size > 1 and xs.min() == xs.max():
                continue                           # a vertical marker, in axes units
            data.append(np.asarray(line.get_ydata(), float).ravel())
        ys = np.concatenate(data) if data else np.array([])
        ys = ys[np.isfinite(ys) & (ys > 0)]
        if ys.size and ys.max() >= 10 * ys.min():
            assert ax.get_yscale() == "log", ax.get_title()


def test_aggregate_laws_give_the_unit_of_W_a_and_the_rule_and_gamma():
    scene = load_scene("quick").updated({"aggregates.rule": "erosion",
                                         "aggregates.gamma": 9.0})
    fig = physics.draw_aggregate_figure(scene)
    labels = [ax.get_ylabel() for ax in fig.axes]
    w = next(lab for lab in labels if "W_a" in lab)
    assert r"l_f / \tau_f" in w
    title = fig._suptitle.get_text()
    assert "erosion" in title and "gamma = 9" in title


class _Array:
    def __init__(self, values):
        self.values = np.asarray(values, float)


def _fake_sensitivity(scene, fields):
    g, mf = scene.aggregates.gamma, scene.meanfield
    ce, br = mf.collision_efficiency, mf.breakup_rate_factor
    a = g ** 3 * ce ** 0.5 * br ** -0.3             # spans decades over the gammas below
    t = 10.0 / g * ce ** -1.0 * br ** -0.2
    return {"alpha_inf": a, "tau_inf": t, "d_alpha_inf": _Array((0.5 * a / ce, -0.3 * a / br)),
            "d_tau_inf": _Array((-t / ce, -0.2 * t / br))}


def test_calibration_figure_layout_and_log_alpha_axis(monkeypatch):
    monkeypatch.setattr(importlib.import_module("smoluchowski_model.sensitivity"),
                        "sensitivity", _fake_sensitivity)
    gammas = np.geomspace(1.0, 30.0, 24)
    obs = [cal.Observation(label=f"large_scale gamma={g:.3g}", changes={"aggregates.gamma": g},
                           columns={"variant": "large_scale", "gamma": str(g)},
                           alpha_inf=g ** 3 * 0.8, alpha_inf_se=0.01 * g ** 3,
                           tau_inf=10 / g * 1.3, tau_inf_se=0.1 / g, realizations=5)
           for g in gammas]
    result = cal.calibrate(obs, load_scene("quick"), held_out=cal.holdout_mask(obs, every=3))
    fig = calibration_page.draw_figure(result)
    axes = {ax.get_title(): ax for ax in fig.axes}
    assert axes["alpha_inf"].get_yscale() == "log"
    for ax in axes.values():                        # not squeezed into a strip
        height = ax.get_position().height * fig.get_figheight()
        assert height >= 2.0, height
    assert not _collisions(fig)


def test_mean_size_windows_are_bands_of_one_height_that_do_not_overlap():
    from types import SimpleNamespace

    import matplotlib.pyplot as plt
    import xarray as xr

    from compare.analysis import observables as ob
    from compare.base import names

    t = np.arange(0.0, 50.0, 0.1)
    runs = [xr.Dataset({names.MEAN_SIZE: ((names.TIME,), 5 - 4 * np.exp(-t / (3 + k)))},
                       coords={names.TIME: t}, attrs={names.ATTR_SEED: k}) for k in range(3)]
    windows = [ob.SteadyWindow(start=s, end=50.0, steady=True, mean=5.0, stderr=0.1)
               for s in (20.0, 25.0, 30.0)]        # overlapping in time
    comp = SimpleNamespace(scene=load_scene("quick"), particle=runs, windows=windows,
                           alpha_particle=ob.Estimate(5.0, 0.1, 3), meanfield=None,
                           alpha_meanfield=None)
    fig, ax = plt.subplots()
    plots.mean_size(ax, comp)
    bands = [p for p in ax.patches if "steady window" in (p.get_label() or "")]
    assert len(bands) == 3
    to_axes = ax.transAxes.inverted()
    spans = []
    for p in bands:
        ys = to_axes.transform(p.get_transform().transform(p.get_path().vertices))[:, 1]
        spans.append((float(ys.min()), float(ys.max())))
    heights = [hi - lo for lo, hi in spans]
    assert max(heights) - min(heights) < 1e-9 and min(heights) > 0.2, spans  # one height
    spans.sort()
    assert all(a[1] <= b[0] + 1e-9 for a, b in zip(spans, spans[1:])), spans  # no overlap
    plt.close(fig)
