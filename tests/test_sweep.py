"""Sweeps: a two-point sweep on a LocalCluster, the cache skip path, failed points; sweeps of
any field, reuse of `compare run`'s files, counted warnings, progress in files, the figure."""

import warnings

import numpy as np
import pytest

from compare.analysis import cluster, folder, sweep
from compare.analysis.observables import NotSteadyWarning
from compare.base import keys
from compare.base.io import read_dataset
from reports import plots
from reports.figures import finish

CALLS = []


def _tiny_spec(models=("particle",)):
    base = sweep.get_scale("tiny").base_scene().updated({"run.t_end": 1.0})
    return sweep.SweepSpec("gamma", base, "aggregates.gamma", (4.0, 6.0),
                           rules=("large_scale",), models=models, realizations=1)


def test_two_point_sweep_on_a_local_cluster_with_two_workers(tmp_path):
    spec = _tiny_spec()
    path = sweep.run_sweep(spec, workers=2, out_dir=tmp_path, progress=False)
    summary = read_dataset(path)
    assert summary.sizes == {"rule": 1, "value": 2}
    assert (summary["alpha_particle"].values >= 1.0).all()
    points = sorted(p.name for p in (tmp_path / "points").glob("*.nc"))
    assert len(points) == 2
    assert not list((tmp_path / "points").glob("*.tmp"))
    # the points folder's index names each file with its answer
    rows = folder.read_index(tmp_path / "points")
    assert sorted(r["file"] for r in rows) == points
    for r in rows:
        assert r["model"] == "particle" and r["seed"] == "0"
        assert float(r["alpha_inf"]) >= 1.0 and r["hash"] in r["file"]


def _counting_point(scene_json, model, seed, path):
    CALLS.append(path)
    return sweep.run_point(scene_json, model, seed, path)


def test_finished_points_are_skipped(tmp_path):
    spec = _tiny_spec()
    CALLS.clear()
    sweep.run_sweep(spec, out_dir=tmp_path, local=True, progress=False,
                    point_fn=_counting_point)
    assert len(CALLS) == 2
    first = {p.name: p.stat().st_mtime_ns for p in (tmp_path / "points").glob("*.nc")}
    sweep.run_sweep(spec, out_dir=tmp_path, local=True, progress=False,
                    point_fn=_counting_point)
    assert len(CALLS) == 2, "a repeated sweep must not rerun finished points"
    again = {p.name: p.stat().st_mtime_ns for p in (tmp_path / "points").glob("*.nc")}
    assert again == first


def _failing_point(scene_json, model, seed, path):
    if '"gamma":6.0' in scene_json:
        raise RuntimeError("aggregates move more than L/8 in one step: reduce run.dt")
    return sweep.run_point(scene_json, model, seed, path)


def test_a_failed_point_is_reported_and_the_rest_go_on(tmp_path):
    spec = _tiny_spec()
    tasks = sweep.plan(spec, tmp_path)
    with pytest.warns(RuntimeWarning, match="failed and is left out"):
        failed = sweep.run_tasks(tasks, local=True, progress=False, point_fn=_failing_point)
    assert len(failed) == 1 and "reduce run.dt" in failed[0][1]
    done = [t for t in tasks if t.path.exists()]
    assert len(done) == 1
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        summary = sweep.summarise(spec, tasks)
    values = summary["alpha_particle"].values[0]
    assert values[0] >= 1.0 and values[1] != values[1]  # the failed point is NaN


def test_unknown_sweep_and_scale_are_clear_errors():
    with pytest.raises(ValueError, match="gamma, N0, df"):
        sweep.get_sweep("viscosity")
    with pytest.raises(ValueError, match="full, reduced, tiny"):
        sweep.get_scale("huge")


def test_unknown_names_are_usage_errors_that_name_the_choices():
    """An unknown sweep, scale or report is the user's error, not a scene's: UsageError
    (of which SceneError is the scene's kind), with the allowed names in the message."""
    from compare.base.errors import UsageError
    from compare.base.scene import SceneError
    from reports.registry import run_report

    with pytest.raises(UsageError, match="sweep 'size' is unknown: must be one of gamma, N0, df"):
        sweep.get_sweep("size")
    with pytest.raises(UsageError, match="scale 'huge' is unknown: must be one of"):
        sweep.get_scale("huge")
    with pytest.raises(UsageError, match="report 'fig1' is unknown: must be one of paper"):
        run_report("fig1")
    assert issubclass(SceneError, UsageError)
    for call in (lambda: sweep.get_sweep("size"), lambda: run_report("fig1")):
        with pytest.raises(UsageError) as info:
            call()
        assert not isinstance(info.value, SceneError)


def _worker_settings():
    import os

    import dask

    return (os.environ.get("MALLOC_TRIM_THRESHOLD_"),
            dask.config.get("distributed.worker.profile.enabled"))


def test_local_cluster_workers_keep_glibc_s_malloc_and_run_no_profiler():
    """dask's MALLOC_TRIM_THRESHOLD_ (fixing glibc's mmap threshold: a page fault storm in
    the engine's steps) and its 10 ms profiler stay off the local workers, and the parent
    process is not left with the variable either."""
    import os

    before = os.environ.get("MALLOC_TRIM_THRESHOLD_")
    [(_, settings, exc)] = list(cluster.compute(_worker_settings, [()], workers=1))
    assert exc is None and settings == (before, False)
    assert os.environ.get("MALLOC_TRIM_THRESHOLD_") == before


# ----------------------------------------------------------------------------- field sweeps
def _tiny_base():
    return sweep.get_scale("tiny").base_scene().updated({"run.t_end": 1.0,
                                                         "run.realizations": 1})


def test_a_field_is_named_by_its_path_its_short_name_or_a_bare_name_of_one_section():
    from compare.base.errors import UsageError

    assert sweep.resolve_field("aggregates.gamma") == "aggregates.gamma"
    assert sweep.resolve_field("gamma") == "aggregates.gamma"
    assert sweep.resolve_field("dt") == "run.dt"
    assert sweep.resolve_field("closure") == "meanfield.closure"
    with pytest.raises(UsageError, match=r"'aggregates.gama' is unknown: \[aggregates\] has "
                                         r"df, gamma, rule"):
        sweep.resolve_field("aggregates.gama")
    with pytest.raises(UsageError, match="'viscosity' is unknown: write section.field"):
        sweep.resolve_field("viscosity")


def test_a_value_the_schema_refuses_stops_the_sweep_before_anything_runs():
    from compare.base.errors import UsageError
    from compare.base.scene import SceneError

    base = _tiny_base()
    with pytest.raises(SceneError, match=r"sweep value -1.*aggregates.gamma"):
        sweep.field_sweep(base, "gamma", [4.0, -1])
    with pytest.raises(UsageError, match="repeat"):
        sweep.field_sweep(base, "gamma", [4.0, 4.0])
    with pytest.raises(UsageError, match="at least one value"):
        sweep.field_sweep(base, "gamma", [])
    with pytest.raises(KeyError):
        sweep.field_sweep(base, "gamma", [4.0], models="meanfield")


def test_a_field_sweep_keeps_the_rule_and_names_points_as_compare_run_does(tmp_path):
    base = _tiny_base().updated({"aggregates.rule": "erosion"})
    spec = sweep.field_sweep(base, "run.dt", [0.1, 0.05], models="both")
    scenes = spec.scenes()
    assert [s.aggregates.rule for _, _, s in scenes] == ["erosion", "erosion"]
    assert [s.run.dt for _, _, s in scenes] == [0.1, 0.05]
    tasks = sweep.plan(spec, tmp_path)
    for t in tasks:
        want = (keys.particle_path(tmp_path, t.scene, t.seed) if t.model == "particle"
                else keys.smoluchowski_path(tmp_path, t.scene))
        assert t.path == want
    # a string field: the values become words of the points' names
    spec = sweep.field_sweep(base, "aggregates.rule", ["uniform", "large_scale"])
    assert [s.name for _, _, s in spec.scenes()] == [f"{base.name}_rule_uniform",
                                                    f"{base.name}_rule_large_scale"]


def test_a_field_sweep_reads_what_compare_run_wrote_and_writes_its_table(tmp_path):
    from compare.analysis import runner
    from compare.analysis.sweep_table import sweep_rows, write_table

    base = _tiny_base()
    spec = sweep.field_sweep(base, "aggregates.gamma", [4.0, 6.0], models="particle")
    # the first point as `compare run` computes it
    first = spec.scenes()[0][2]
    runner.run_models(first, models="particle", out_dir=tmp_path, progress=False)
    CALLS.clear()
    nc = sweep.run_sweep(spec, out_dir=tmp_path, local=True, progress=False,
                         point_fn=_counting_point)
    assert len(CALLS) == 1, "the realization compare run wrote is read, not run again"
    summary = read_dataset(nc)
    assert summary.sizes == {"rule": 1, "value": 2}
    assert list(summary["value"].values) == [4.0, 6.0]
    assert (summary["realizations_particle"].values == 1).all()
    csv_path, md = write_table(summary, nc, command="compare sweep gamma 4 6")
    rows = sweep_rows(summary)
    assert [r["aggregates.gamma"] for r in rows] == [4.0, 6.0]
    text = md.read_text()
    assert "| aggregates.gamma | alpha_inf particles |" in text
    assert rows[0]["alpha_inf particles"] in text
    assert len(csv_path.read_text().splitlines()) == 3


def _warning_point(scene_json, model, seed, path):
    return path, [("RuntimeWarning", f"grid too small by {1.5 + seed:g} %"),
                  ("NotSteadyWarning", "not steady")]


def test_workers_warnings_are_said_once_each_with_their_count(tmp_path):
    spec = _tiny_spec()
    spec = sweep.SweepSpec("gamma", spec.base, "aggregates.gamma", (4.0, 6.0),
                           rules=("large_scale",), models=("particle",), realizations=2)
    tasks = sweep.plan(spec, tmp_path)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        sweep.run_tasks(tasks, local=True, progress=False, point_fn=_warning_point)
    said = [str(w.message) for w in caught]
    # four points, two kinds: the numbers that differ between points make no new kind
    assert said == ["grid too small by 1.5 % (4 of 4 points)", "not steady (4 of 4 points)"]
    assert [w.category for w in caught] == [RuntimeWarning, NotSteadyWarning]


def test_progress_into_a_file_is_lines_without_carriage_returns():
    import io

    from compare.base.progress import LineProgress, bar

    out = io.StringIO()
    b = bar(100, desc="sweep x", unit="point", file=out)
    assert isinstance(b, LineProgress)
    for _ in range(100):
        b.update(1)
    b.close()
    text = out.getvalue()
    assert "\r" not in text
    lines = text.splitlines()
    assert len(lines) == 10 and lines[-1].startswith("sweep x: 100/100 points")
    assert lines[0].startswith("sweep x: 10/100 points")


def test_the_sweep_figure_has_error_bars_a_log_axis_over_decades_and_clear_ticks():
    import matplotlib.pyplot as plt
    import xarray as xr

    from reports.sweep_figure import draw_sweep

    values = np.array([1e3, 1e4, 1e5])
    data = {"alpha_particle": [[2.0, 20.0, 200.0]], "alpha_particle_se": [[0.1, 1.0, 10.0]],
            "tau_particle": [[5.0, 6.0, 7.0]], "tau_particle_se": [[0.5, 0.5, 0.5]],
            "alpha_smoluchowski": [[2.1, 19.0, 190.0]], "alpha_smoluchowski_se": [[0, 0, 0]],
            "tau_smoluchowski": [[5.5, 6.1, 7.2]], "tau_smoluchowski_se": [[0, 0, 0]]}
    summary = xr.Dataset({k: (("rule", "value"), np.asarray(v, float))
                          for k, v in data.items()},
                         coords={"rule": ["large_scale"], "value": values},
                         attrs={"parameter": "particles.N0", "base": "quick",
                                "models": "particle smoluchowski"})
    fig = draw_sweep(summary)
    finish(fig)
    alpha_ax, tau_ax = fig.axes
    assert alpha_ax.get_xscale() == "log" and alpha_ax.get_yscale() == "log"
    assert tau_ax.get_yscale() == "linear"
    bars = [c for c in alpha_ax.containers if hasattr(c, "has_yerr") and c.has_yerr]
    assert len(bars) == 1
    segments = bars[0].lines[2][0].get_segments()
    assert np.allclose([s[1][1] - s[0][1] for s in segments], [0.2, 2.0, 20.0])
    fig.canvas.draw()
    for ax in fig.axes:
        for axis in (ax.xaxis, ax.yaxis):
            boxes = plots.tick_label_boxes(fig, axis)
            assert not any(a.overlaps(b) for i, a in enumerate(boxes) for b in boxes[i + 1:])
    plt.close(fig)
