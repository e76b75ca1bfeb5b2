"""The benchmark studies and their page, on tiny plans: errors, Pareto fronts, cheapest
settings, resuming an interrupted study, the stress-test table."""

import json
import math
import textwrap

import pytest

from reports.benchmarks import accuracy, report
from reports.benchmarks import smoluchowski_accuracy as sa
from reports.benchmarks import smoluchowski_rows as rows_of


def _row(name, run_s, e_alpha, e_tau, tv, steady=True, method="solve"):
    r = dict(name=name, run_s=run_s, e_alpha=e_alpha, e_tau=e_tau, tv=tv, steady=steady,
             method=method)
    r["e_all"] = max(e_alpha, e_tau, tv) if math.isfinite(e_tau) else math.nan
    return r


def test_pareto_front_is_the_set_of_undominated_rows():
    rows = [_row("a", 1.0, 0.1, 0.1, 0.1), _row("b", 2.0, 0.2, 0.2, 0.2),
            _row("c", 3.0, 0.01, 0.01, 0.01), _row("d", 0.5, 0.5, 0.5, 0.5),
            _row("e", 4.0, 0.02, 0.02, 0.02)]
    front = [r["name"] for r in rows_of.pareto(rows, "alpha")]
    assert front == ["d", "a", "c"]
    # brute force: a row is on the front iff no other row is at least as cheap and better
    for r in rows:
        dominated = any(q["run_s"] <= r["run_s"] and q["e_alpha"] < r["e_alpha"]
                        for q in rows if q is not r)
        assert (r["name"] in front) == (not dominated)


def test_cheapest_needs_all_three_and_a_steady_state():
    rows = [_row("fast_but_tau", 0.1, 0.001, 0.2, 0.001),
            _row("not_steady", 0.05, 0.0, 0.0, 0.0, steady=False),
            _row("steady_only", 0.08, 0.001, math.nan, 0.001, method="steady_state"),
            _row("good", 0.3, 0.004, 0.003, 0.002)]
    assert rows_of.cheapest(rows, "all", 0.01)["name"] == "good"
    assert rows_of.cheapest(rows, "alpha", 0.01)["name"] == "steady_only"
    assert rows_of.cheapest(rows, "tau", 0.01)["name"] == "good"
    assert rows_of.cheapest(rows, "all", 1e-4) is None


def test_shared_pareto_front_of_hand_made_points():
    # (name, cost, error): b is dominated by a (dearer, worse), e by c, f has no error
    pts = [("a", 1.0, 0.3), ("b", 2.0, 0.4), ("c", 3.0, 0.1), ("d", 0.5, 0.9),
           ("e", 3.0, 0.2), ("f", 0.1, math.nan), ("g", 5.0, 0.01), ("h", 0.5, 1.0)]
    front = accuracy.pareto(pts, lambda p: p[2], cost=lambda p: p[1])
    assert [p[0] for p in front] == ["d", "a", "c", "g"]
    assert accuracy.pareto([], lambda p: p[2], cost=lambda p: p[1]) == []


def test_shared_cheapest_within_a_target():
    pts = [("a", 1.0, 0.3), ("b", 2.0, 0.04), ("c", 3.0, 0.01), ("d", 0.5, math.nan),
           ("e", 0.7, 0.05)]
    error, cost = (lambda p: p[2]), (lambda p: p[1])
    assert accuracy.cheapest(pts, error, 0.05, cost)[0] == "e"      # at the target counts
    assert accuracy.cheapest(pts, error, 0.045, cost)[0] == "b"
    assert accuracy.cheapest(pts, error, 0.01, cost)[0] == "c"
    assert accuracy.cheapest(pts, error, 0.001, cost) is None      # NaN is never within


def test_saved_study_round_trips_through_json(tmp_path):
    import numpy as np

    from reports.benchmarks import particle_accuracy as pa

    base = pa.accuracy_scene()
    run = dict(seed=np.int64(3), cpu=1.25, t=np.linspace(0, 1, 5), mean_size=np.arange(5.0),
               steady=np.array([3, 1, 0]), timers=dict(motion=0.5), n_live_mean=math.nan)
    path = tmp_path / pa.SAVED
    accuracy.save(path, base, pa.FAST, complete=True, results={"reference": [run]},
                  meta=dict(workers=2))
    assert [p.name for p in tmp_path.iterdir()] == [pa.SAVED]       # no temporary left
    raw = json.loads(path.read_text())
    assert raw["plan"]["reference"]["first_seed"] == 1000
    assert raw["results"]["reference"][0]["seed"] == 3
    stored = pa.load_runs(path)
    got = stored["results"]["reference"][0]
    for k in ("t", "mean_size", "steady"):
        assert isinstance(got[k], np.ndarray) and np.array_equal(got[k], run[k])
    assert got["cpu"] == 1.25 and got["timers"] == {"motion": 0.5}
    assert math.isnan(got["n_live_mean"])
    assert accuracy.same_study(stored, base, pa.FAST)
    assert not accuracy.same_study(stored, base, pa.FULL)
    assert not accuracy.same_study(stored, base.updated({"run.t_end": 50.0}), pa.FAST)
    assert not accuracy.same_study({}, base, pa.FAST)
    assert accuracy.reused(path, base, pa.FAST)["meta"] == {"workers": 2}
    accuracy.save(path, base, pa.FAST, complete=False, results={})
    with pytest.raises(ValueError, match="no complete study"):
        accuracy.reused(path, base, pa.FAST)
    assert accuracy.load(tmp_path / "absent.json") == {}


def test_the_benchmark_page_reuses_only_a_complete_study_of_its_own_scene(tmp_path):
    """report.py reuses the saved particle runs only where the study would accept them: the
    same plan, the study's own scene (the plan's t_end) and complete."""
    from reports.benchmarks import particle_accuracy as pa

    own = pa.accuracy_scene().updated({"run.t_end": pa.FAST.t_end})
    path = tmp_path / pa.SAVED
    assert not pa.can_reuse(tmp_path, fast=True)                      # nothing saved
    accuracy.save(path, own, pa.FAST, complete=True, results={})
    assert pa.can_reuse(tmp_path, fast=True) and not pa.can_reuse(tmp_path, fast=False)
    accuracy.save(path, own.updated({"aggregates.gamma": 9.0}), pa.FAST, complete=True,
                  results={})
    assert not pa.can_reuse(tmp_path, fast=True)                      # another scene
    accuracy.save(path, own, pa.FAST, complete=False, results={})
    assert not pa.can_reuse(tmp_path, fast=True)                      # interrupted


def test_shared_command_line(capsys):
    p = accuracy.options("reports.benchmarks.x", "Title.\n\nMore.", fast="f", reuse="r")
    assert p.description == "Title." and p.prog == "python -m reports.benchmarks.x"
    args = p.parse_args(["--fast", "--out", "x", "--reuse"])
    assert args.fast and args.reuse and args.out == "x"
    args = p.parse_args([])
    assert not args.fast and not args.reuse and args.out is None
    with pytest.raises(SystemExit) as exc:
        p.parse_args(["--workers", "2"])            # each study adds its own
    assert exc.value.code == 2 and "reports.benchmarks.x: error:" in capsys.readouterr().err


@pytest.fixture(scope="module")
def tiny():
    from reports.benchmarks.particle_plan import accuracy_scene

    return accuracy_scene().updated({"name": "tiny", "meanfield.max_size": 200})


def _tiny_plan(base, *, fast=False):
    ref = sa.SolveSetting("reference", "reference",
                     {"meanfield.grid": "discrete", **sa.tolerances(1e-10)})
    checks = [sa.SolveSetting("check: same as reference", "check",
                         {"meanfield.grid": "discrete", **sa.tolerances(1e-10)})]
    settings = [sa.SolveSetting("rtol=1e-3", "rtol", sa.tolerances(1e-3)),
                sa.SolveSetting("ratio=1.2", "grid_ratio", {"meanfield.grid_ratio": 1.2}),
                sa.SolveSetting("steady_state", "steady_state", {}, "steady_state")]
    return ref, checks, settings


class Killed(Exception):
    pass


@pytest.mark.slow   # 27 s of tiny runs
def test_study_scores_against_the_reference_and_resumes(tiny, tmp_path, monkeypatch):
    monkeypatch.setattr(sa, "plan", _tiny_plan)
    monkeypatch.setattr(sa, "skip_savings", lambda base: [])
    calls, killed = [], []
    real = sa.measure

    def counted(setting, base, **kw):
        calls.append(setting.name)
        if len(calls) == 3 and not killed:
            killed.append(setting.name)
            raise Killed                     # the study is killed at its third setting
        return real(setting, base, **kw)

    monkeypatch.setattr(sa, "measure", counted)
    with pytest.raises(Killed):
        sa.main(tmp_path, scene=tiny, repeats=1, progress=False)
    saved = json.loads((tmp_path / f"smoluchowski_accuracy_{tiny.name}.json").read_text())
    assert not saved["complete"] and [r["name"] for r in saved["all"]] == \
        ["reference", "check: same as reference"]
    with pytest.raises(ValueError, match="no complete study"):
        sa.main(tmp_path, scene=tiny, repeats=1, progress=False, reuse=True)
    calls.clear()
    res = sa.main(tmp_path, scene=tiny, repeats=1, progress=False)
    assert calls == ["rtol=1e-3", "ratio=1.2", "steady_state"]    # the first two kept
    check = res["checks"][0]
    assert check["e_alpha"] == 0.0 and check["e_tau"] == 0.0 and check["tv"] == 0.0
    rows = {r["name"]: r for r in res["rows"]}
    assert math.isnan(rows["steady_state"]["tau"]) and math.isnan(rows["steady_state"]["e_all"])
    # the direct steady state and the time-marched default agree with the reference
    assert rows["steady_state"]["e_alpha"] < 1e-5
    # a coarser grid: fewer pivots, an error that is its distance from the reference
    ref = res["reference"]
    coarse = rows["ratio=1.2"]
    assert coarse["steady"] and coarse["K"] < ref["K"]
    assert 0 < coarse["e_alpha"] == pytest.approx(abs(coarse["alpha"] / ref["alpha"] - 1))
    page = res["page"].read_text()
    assert "## Cheapest settings within a target" in page and tiny.content_hash() in page
    assert (tmp_path / f"smoluchowski_accuracy_{tiny.name}.png").exists()
    calls.clear()
    again = sa.main(tmp_path, scene=tiny, repeats=1, progress=False, reuse=True)
    assert calls == [] and again["reference"]["alpha"] == ref["alpha"]


@pytest.mark.slow   # 10-13 s; run with make test-slow
def test_skip_savings_change_nothing_beyond_their_stated_accuracy(tiny):
    """Each skip against its own accuracy: the direct steady state and the reused LU
    factors change the answer by no more than the integrator's tolerance allows (10 rtol);
    the crossing table is within the 2e-5 it is built for (README, skip 5); the sectional
    grid's change is a discretisation error, not round-off: on this 200-size scene (51
    pivots) it is 3.3e-7, bounded here at 1e-5."""
    rtol = tiny.meanfield.rtol
    bound = {"steady": 10 * rtol, "sectional": 1e-5, "LU": 10 * rtol, "crossing": 2e-5}
    rows = sa.skip_savings(tiny, repeats=1)
    kinds = [r["skip"].split()[0] for r in rows]
    assert kinds == ["steady", "sectional", "LU", "LU", "crossing"], kinds
    for kind, r in zip(kinds, rows):
        assert r["with_s"] > 0 and r["without_s"] > 0
        assert r["saving"] == pytest.approx(r["without_s"] / r["with_s"])
        assert 0.0 <= r["relative_change"] <= bound[kind], r
    # the LU rows run the solver's default window, and say which
    from smoluchowski_model.ndf import LU_REUSE

    assert all(f"within a factor {LU_REUSE:g} " in r["skip"] for r in rows[2:4])


JUNIT = textwrap.dedent("""\
    <?xml version="1.0" encoding="utf-8"?>
    <testsuites><testsuite name="pytest" tests="4">
    <testcase classname="tests.stress.test_particle_stress" name="test_df_range[1.2]" time="1.5"/>
    <testcase classname="tests.stress.test_particle_stress" name="test_bad" time="0.25">
      <failure message="assert 1 == 2&#10;more">trace</failure></testcase>
    <testcase classname="tests.test_cli" name="test_nan_refused" time="0.1">
      <skipped type="pytest.xfail" message="known"/></testcase>
    <testcase classname="tests.test_cli" name="test_other" time="0.2">
      <skipped type="pytest.skip" message="no gpu"/></testcase>
    </testsuite></testsuites>""")


def test_stress_table_from_a_junit_report(tmp_path):
    path = tmp_path / "j.xml"
    path.write_text(JUNIT)
    cases = report.parse_junit(path)
    assert [c["result"] for c in cases] == ["passed", "failed", "xfailed", "skipped"]
    assert cases[1]["detail"] == "assert 1 == 2" and cases[0]["time"] == 1.5
    lines = report.stress_table(dict(cases=cases, wall=3.0, summary="1 failed",
                                     command="python -m pytest x"))
    text = "\n".join(lines)
    assert "| test_particle_stress | 2 | 1 | 1 failed | 1.8 |" in text
    assert "| test_cli | 2 | 0 | 1 skipped, 1 xfailed | 0.3 |" in text
    assert "| test_particle_stress: df range [1.2] | passed | 1.50 |" in text


def test_sections_of_a_page():
    md = "# T\n\nintro\n\n## A one\n\nx\ny\n\n## B\nz\n"
    secs = report.sections(md)
    assert secs == {"A one": "x\ny", "B": "z"}
    assert report.page_section(secs, "A") == "x\ny"
    assert "no section" in report.page_section(secs, "C")


def test_recommended_settings_and_model_error_lines():
    import numpy as np

    from reports.benchmarks.particle_accuracy import Estimate

    ref = Estimate("reference", "reference", 12, 600.0, 600.0, 5.4, 0.18, 31.3, 1.4,
                   np.ones(3), True)
    A = dict(cheapest={(0.05, "alpha", True): None, (0.01, "alpha", True): None},
             predicted={("alpha", "power", 0.05): (0.0038, 6, 61.0, 0.032),
                        ("alpha", "power", 0.01): None},
             spread=dict(alpha=0.093), dts=np.array([0.005, 0.01, 0.02]),
             alpha=np.array([5.3, 5.742, 6.05]), alpha_se=np.array([0.2, 0.123, 0.19]),
             a0=(5.19, 0.083), ref=ref)
    rows = [_row("rtol=1e-08", 1.8, 3.3e-7, 1.5e-7, 6.8e-6),
            _row("coarse", 0.8, 5e-4, 1.5e-4, 1.6e-3),
            _row("steady_state", 1.7, 3.3e-7, math.nan, 6.8e-6, method="steady_state")]
    rows[0]["build_s"] = 1.5
    S = dict(rows=rows, reference=dict(alpha=4.4, tau=32.85), scene_name="s")
    text = "\n".join(report.recommended(A, S))
    assert "dt = 0.0038 with 6 realizations, 61 CPU-s (bias 3.2 %)" in text
    assert "within 1%: no measured setting shows it and the fit predicts none" in text
    # dt = 0.01 against the fit: 5.742 / 5.19 - 1 = +10.6 %
    assert "alpha_inf +10.6 ± 2.9 % from the dt -> 0 fit" in text
    assert "within 1.00%: coarse, 0.80 s" in text and "within 0.01%: rtol=1e-08" in text
    assert "steady_state, 1.70 s" in text and "83 % of a call" in text
    err = "\n".join(report.model_error(A, S))
    # (4.4 / 5.4 - 1) = -18.5 %, over 0.18 / 5.4: -5.6 standard errors
    assert "-18.5 % (-5.6 standard errors)" in err and "+5.0 %" in err


def test_stress_run_reports_every_case(tmp_path, monkeypatch):
    """The page's pytest run: one case per collected test, results from a fresh report."""
    case = "test_unknown_scene_name_lists_the_known_ones"
    monkeypatch.setattr(report, "STRESS", (f"tests/test_scene.py::{case}",))
    (tmp_path / "stress_junit.xml").write_text(JUNIT)        # an earlier run's: replaced
    got = report.run_stress(tmp_path, slow=False)
    assert got["returncode"] == 0 and "1 passed" in got["summary"]
    assert [(c["module"], c["name"], c["result"]) for c in got["cases"]] == \
        [("test_scene", case, "passed")]


def test_stress_tests_outside_a_checkout_are_said_not_run(tmp_path):
    """From a folder without the repository's tests (an installed package) nothing is run
    and the page says why."""
    got = report.run_stress(tmp_path, slow=False, root=tmp_path)
    assert got["returncode"] is None and got["cases"] == []
    assert got["summary"].startswith("not run: tests/stress") and str(tmp_path) in got["summary"]
    assert not (tmp_path / "stress_junit.xml").exists()


def test_importing_a_benchmark_leaves_the_thread_settings_alone():
    """The benchmarks pin one thread each when run as programs; imported (as this suite does
    at collection), they must not change XLA_FLAGS or the BLAS threads of the importing
    process, whose numerical results (the order of XLA's sums) depend on them."""
    import os
    import subprocess
    import sys

    keys = ("XLA_FLAGS", "OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS",
            "NUMBA_NUM_THREADS")
    code = ("import os, json; before = {k: os.environ.get(k) for k in %r}; "
            "import reports.benchmarks.smoluchowski, reports.benchmarks.smoluchowski_accuracy, "
            "reports.benchmarks.smoluchowski_lowrank; "
            "print(json.dumps([before, {k: os.environ.get(k) for k in %r}]))" % (keys, keys))
    env = {k: v for k, v in os.environ.items() if k not in keys}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         check=True).stdout
    before, after = json.loads(out.strip().splitlines()[-1])
    assert before == after == {k: None for k in keys}


@pytest.mark.slow   # 10-13 s; run with make test-slow
def test_cluster_env_benchmark_runs_both_environments_to_the_same_bits():
    from reports.benchmarks import cluster_env

    lines = cluster_env.main(argv=["--scene", "quick", "--N0", "2000", "--start", "5",
                                   "--steps", "20", "--repeats", "1", "--busy", "2"])
    text = "\n".join(lines)
    assert "| dask's default (MALLOC_TRIM_THRESHOLD_ = 65536) |" in text
    assert "same bits in both: yes" in text and "CPU time ratio" in text
    assert "of a core with dask's defaults" in text


def test_threads_benchmark_windows_give_the_same_bits_on_one_and_two_threads(tmp_path):
    """The windows of `reports.benchmarks.threads` on a few steps of saved states: each has
    both thread counts' timings, and the two end in the same state (the engine's contract).
    In a child process with two Numba threads (this one may have been pinned to one)."""
    import os
    import subprocess
    import sys

    from reports.benchmarks import threads

    code = ("import json, pathlib; from reports.benchmarks import threads as t; "
            f"t.FOLDER = pathlib.Path({str(tmp_path)!r}); t.STATES = ((0.05, 3), (0.1, 3)); "
            "t.make_states(); print(json.dumps(t.child(1)))")
    env = {**os.environ, **threads.wait_env("sleep")}
    out = json.loads(subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                                    text=True, check=True).stdout.strip().splitlines()[-1])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["paper_seed0_t0.05.ckpt",
                                                          "paper_seed0_t0.1.ckpt"]
    for t in ("0.05", "0.1"):
        assert out[t]["same_bits"] is True and out[t]["steps"] == 3
        assert out[t]["wall"]["1"] > 0 and out[t]["wall"]["2"] > 0
    # the two wait settings differ only in the spin count
    assert threads.wait_env("spin")["GOMP_SPINCOUNT"] != "0"
    assert "GOMP_SPINCOUNT" not in threads.wait_env("sleep")


def test_first_passage_benchmark_counts_only_the_closures_study_rows(tmp_path):
    from reports.benchmarks.first_passage import study_rows

    path = tmp_path / "points.csv"
    path.write_text("key,closure,wall_s\na,first_passage,10\nb,formation_crossing,99\n"
                    "c,first_passage,20.5\n")
    assert study_rows(path) == (2, 30.5)
    assert study_rows(tmp_path / "none.csv") == (0, 0.0)


def test_lowrank_benchmark_measures_every_size_and_rank_and_fits_the_slopes():
    from reports.benchmarks import smoluchowski_lowrank as lr

    rows, fits = lr.bench_scaling(Ks=(256, 512), ranks=(1, 2))
    assert [(q["K"], q["rank"]) for q in rows] == [(256, 1), (512, 1), (256, 2), (512, 2)]
    assert all(q["us"] > 0 and q["ns_per_KrlogK"] > 0 for q in rows)
    assert set(fits) == {"K, rank 1", "K log K, rank 1", "K, rank 2", "K log K, rank 2",
                         "rank, K 256", "rank, K 512"}
    text = lr.markdown([], None, rows, fits, None)
    assert "| 512 | 2 |" in text and "fitted slopes: K, rank 1" in text


def test_step_overhead_benchmark_times_each_piece_against_the_same_bits():
    """Each piece of the step's fixed work is timed against its plain NumPy form, which
    must give the same bits (streams, projection and bound, OU update, m*)."""
    from reports.benchmarks import step_overhead

    rows = step_overhead.measure(repeats=20)
    assert len(rows) == 5
    assert all(r["same"] for r in rows), [r["name"] for r in rows if not r["same"]]
    assert all(r["old"] > 0.0 and r["new"] > 0.0 for r in rows)
