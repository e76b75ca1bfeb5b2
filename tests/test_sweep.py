"""Sweeps: a two-point sweep on a LocalCluster, the cache skip path, failed points."""

import warnings

import pytest

from compare import folder, sweep
from compare.io import read_dataset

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
    from compare.errors import UsageError
    from compare.scene import SceneError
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
    [(_, settings, exc)] = list(sweep.compute(_worker_settings, [()], workers=1))
    assert exc is None and settings == (before, False)
    assert os.environ.get("MALLOC_TRIM_THRESHOLD_") == before
