"""The paper study as data (reports/study.py): its plan, a tiny study filled and rendered,
resuming by key, merging two machines' data, and NaN rows for failed mean-field solves."""

import csv
import math
import shutil
from dataclasses import replace

import numpy as np
import pytest

from reports import study as st

REQUIRED = ("model", "closure", "rule", "zeta_threshold", "gamma", "N0", "df", "dt", "W1",
            "seed", "alpha_inf", "alpha_inf_se", "tau_inf", "steady", "wall_s", "version",
            "point", "key")


def test_the_full_study_plan():
    s = st.full_study()
    b = s.base
    assert (b.aggregates.gamma, b.particles.N0, b.aggregates.df, b.run.dt, b.particles.W1,
            b.run.t_end, b.meanfield.kernel) == (8.0, 100_000, 2.0, 0.01, 0.1, 500.0, "ghost")
    points = s.points()
    # 1 base + 4 + 5 + 3 + 2 + 1 other values, each for the four variants: shared points once;
    # and dt = 0.00125 for large-scale alone (the particles' own dt -> 0 limit)
    P = 4 * 16 + 1
    assert len(points) == P == len({p.key for p in points})
    fine = [p for p in points if p.scene.run.dt == 0.00125]
    assert [p.variant.name for p in fine] == ["large_scale"]
    assert fine[0].groups == (("dt", 0.00125),)
    base = points[:4]
    assert [p.variant.name for p in base] == ["large_scale", "uniform", "erosion",
                                              "erosion_zeta0"]
    assert all(len(p.groups) == 6 for p in base)      # the base point is in every group
    assert base[3].scene.aggregates.zeta_break == 0.0
    assert base[2].scene.aggregates.zeta_break == 0.6
    # slower aggregation runs longer: t_end ~ 1 / (N0 W1) from the base's 500, df 1.5 1000
    longer = {(p.groups[0], p.scene.run.t_end) for p in points if p.scene.run.t_end != 500.0}
    assert longer == {(("N0", 25_000), 2000.0), (("N0", 50_000), 1000.0),
                      (("W1", 0.052), 1000.0), (("df", 1.5), 1000.0)}
    assert all(p.scene.run.t_end == 500.0 for p in points
               if p.groups[0] in (("N0", 200_000), ("df", 1.7), ("gamma", 4.0)))
    rows = s.rows()
    C = len(st.CLOSURES)
    assert len(rows) == P * C + P * 5 == len({r.key for r in rows})
    # the mean-field solves first, the base point's 4 C leading, then gamma's ...
    assert [r.model for r in rows] == ["meanfield"] * (P * C) + ["particle"] * (P * 5)
    assert {r.point.key for r in rows[:4 * C]} == {p.key for p in base}
    assert rows[4 * C].point.groups[0][0] == "gamma"
    # ... then the realizations seed by seed, each seed over every point (base first, W1
    # last), so that every sweep has one realization before any has two
    particle = rows[P * C:]
    assert [r.seed for r in particle] == [s for s in range(5) for _ in range(P)]
    assert all({r.point.key for r in particle[P * s: P * (s + 1)]} == {p.key for p in points}
               for s in range(5))
    assert {r.point.key for r in particle[:4]} == {p.key for p in base}
    assert particle[P - 1].point.groups[0][0] == "W1"
    assert {r.closure for r in rows if r.model == "meanfield"} == set(st.CLOSURES)
    # an asked group includes the shared base point
    gamma = s.rows(only=("gamma",))
    assert len(gamma) == 4 * 5 * (C + 5)


def test_every_point_is_found_by_its_group_value(tmp_path):
    from reports.study.data import Data

    data = Data(st.full_study(), tmp_path)          # no rows: the plan alone
    found = 0
    for p in data.points:
        for g, value in p.groups:
            if g != "base":
                assert data.point(p.variant.name, **{g: value}) is p
                found += 1
    assert found > len(data.points)                 # the base point through every group
    assert data.point("uniform", N0=25_000).scene.run.t_end == 2000.0


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    folder = tmp_path_factory.mktemp("study")
    return replace(st.tiny_study(), folder=folder, checkpoints=folder / "ckpt")


def _csv(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


@pytest.fixture(scope="module")
def filled(tiny):
    res = st.fill(tiny, only=("base",), local=True, progress=False)
    return tiny, res


def test_fill_writes_one_row_per_realization_and_solve(filled):
    tiny, res = filled
    assert res["failed"] == [] and res["computed"] == 4 * (1 + 2) == res["planned"]
    rows = _csv(tiny.folder / st.CSV_NAME)
    assert set(REQUIRED) <= set(rows[0]) and tuple(rows[0]) == st.COLUMNS
    part = [r for r in rows if r["model"] == "particle"]
    mf = [r for r in rows if r["model"] == "meanfield"]
    assert len(part) == 8 and len(mf) == 4
    assert all(r["closure"] == "" and r["seed"] in ("0", "1") for r in part)
    assert all(r["closure"] == "formation" and r["seed"] == "" for r in mf)
    assert {r["zeta_threshold"] for r in rows if r["variant"] == "erosion_zeta0"} == {"0.0"}
    assert {r["zeta_threshold"] for r in rows if r["variant"] != "erosion_zeta0"} == {"rule"}
    assert all(r["steady"] in ("true", "false") for r in rows)
    assert all(math.isfinite(float(r["alpha_inf"])) for r in part)
    # a mean-field solve without a steady state is a row with NaN values
    for r in mf:
        if r["steady"] == "false":
            assert math.isnan(float(r["alpha_inf"])) and math.isnan(float(r["tau_inf"]))
    assert all("+" in r["version"] for r in rows)
    # the rows of a point share its key; each row has its summary
    assert len({r["point"] for r in rows}) == 4
    sums = st.Store(tiny.folder).summaries()
    assert set(sums) == {r["key"] for r in rows}
    s = sums[part[0]["key"]]
    assert len(s["distribution"]) == len(s["edges"]) - 1 and 0 < len(s["time"]) <= st.SAMPLES
    assert s["distribution"].sum() > 0
    assert any(sums[r["key"]]["fragment_events"].sum() > 0 for r in part)
    assert not list(tiny.folder.glob("*.tmp"))
    assert not list((tiny.folder / "ckpt").rglob("*.ckpt"))   # removed once stored


def test_a_second_fill_computes_nothing_and_a_removed_row_comes_back(filled):
    tiny, _ = filled
    assert st.fill(tiny, only=("base",), local=True, progress=False)["computed"] == 0
    path = tiny.folder / st.CSV_NAME
    rows = _csv(path)
    gone = next(r for r in rows if r["model"] == "particle" and r["variant"] == "erosion")
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=st.COLUMNS, lineterminator="\n")
        w.writeheader()
        w.writerows(r for r in rows if r["key"] != gone["key"])
    res = st.fill(tiny, only=("base",), local=True, progress=False)
    assert res["computed"] == 1
    again = {r["key"]: r for r in _csv(path)}[gone["key"]]
    assert float(again["alpha_inf"]) == float(gone["alpha_inf"])   # same seed, same run
    assert len(_csv(path)) == len(rows)


def test_limit_and_groups(filled):
    tiny, _ = filled
    res = st.fill(tiny, only=("W1",), models=("particle",), limit=1, local=True,
                  progress=False)
    assert res["computed"] == 1
    with pytest.raises(ValueError, match="group 'alpha' is unknown"):
        st.fill(tiny, only=("alpha",), local=True, progress=False)


def test_render_lists_what_is_missing(filled):
    tiny, _ = filled
    page = st.render(tiny).read_text()
    for section in ("## Reading", "## Base point", "## Findings of the paper at this scale",
                    "## dt convergence", "## Settling velocity W1", "## Missing rows",
                    "## Where the numbers come from", "seeds: 0, 1", "versions:"):
        assert section in page
    for fig in ("fig2_mean_size", "fig3_fragments", "fig4_gamma", "fig5_distributions_gamma",
                "fig6_N0", "fig7_distributions_N0", "fig8_df", "fig9_distributions_df"):
        assert (tiny.folder / f"{fig}.png").stat().st_size > 5_000
        assert f"{fig}.png" in page
    missing = page.split("## Missing rows")[1]
    assert "| gamma | large-scale | 1.5 |" in missing
    assert "formation" in missing and "0, 1" in missing
    # the findings checklist has rows for the particles under both readings
    table = page.split("## Findings of the paper at this scale")[1].split("## dt")[0]
    assert table.count("| zeta-free threshold") >= 2 and table.count("| zeta in Eq. 17") >= 2


def test_merge_adds_the_other_machines_rows(filled, tmp_path):
    tiny, _ = filled
    ours = tmp_path / "ours"
    shutil.copytree(tiny.folder, ours, ignore=shutil.ignore_patterns("*.png", "ckpt"))
    rows = _csv(ours / st.CSV_NAME)
    keep = rows[: len(rows) // 2]
    with open(ours / st.CSV_NAME, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=st.COLUMNS, lineterminator="\n")
        w.writeheader()
        w.writerows(keep)
    assert st.Store(ours).merge(tiny.folder) == len(rows) - len(keep)
    assert st.Store(ours).merge(tiny.folder) == 0
    assert st.Store(ours).done() == st.Store(tiny.folder).done()


def test_command_line(filled, capsys):
    tiny, _ = filled
    assert st.cli(["status", "--study", "tiny", "--out", str(tiny.folder)]) == 0
    out = capsys.readouterr().out
    assert "base   particle      8 of 8" in out
    assert st.cli(["fill", "--study", "tiny", "--out", str(tiny.folder), "--only", "base",
                   "--local", "--quiet"]) == 0
    assert st.cli(["fill", "--study", "nope"]) == 2
    assert "study 'nope' is unknown" in capsys.readouterr().err


def test_time_left_uses_each_class_median_and_scales_the_rest():
    from reports.study.fill import time_left

    s = st.full_study()
    rows = s.rows()
    base_key = {r.point.key for r in rows[:12]}
    b = s.base
    done = {}
    for i, w in enumerate((1e4, 3e4, 2e4)):      # base point: median 2e4 s
        done[f"b{i}"] = {"model": "particle", "N0": b.particles.N0, "df": b.aggregates.df,
                         "dt": b.run.dt, "W1": b.particles.W1, "t_end": 500.0, "wall_s": w}
    # df 1.5 measured at 500 tau_f: its rows run 1000
    done["d"] = {**done["b0"], "df": 1.5, "wall_s": 9e4}
    done["m"] = {"model": "meanfield", "N0": b.particles.N0, "df": 2.0, "dt": 0.01,
                 "wall_s": 3600.0}
    done["r"] = {**done["d"], "wall_s": 1.0, "resumed": True}   # its last part only: left out
    todo = [r for r in rows if r.model == "particle" and r.seed == 4]
    todo = [next(r for r in todo if r.point.key in base_key),                   # 2e4
            next(r for r in todo if r.scene.aggregates.df == 1.5),             # 9e4 * 2
            next(r for r in todo if r.scene.run.dt == 0.0025),                 # 2e4 * 4
            next(r for r in todo if r.scene.particles.N0 == 25_000),           # 2e4 / 4 * 4
            next(r for r in todo if r.scene.particles.W1 == 0.052),            # 2e4 * 2
            next(r for r in rows if r.model == "meanfield")]                   # 3600
    line = time_left(s, done, todo)
    assert "about 95.4 h" in line          # (2 + 18 + 8 + 2 + 4) 1e4 s + 3600 s
    assert "6 rows (5 particle)" in line and "3 scaled from the base point" in line
    assert "1 scaled by t_end from their class" in line


def test_a_failed_mean_field_solve_is_a_nan_row(monkeypatch):
    import json

    import smoluchowski_model
    from smoluchowski_model.integrate import SolverError

    def fail(scene, **kwargs):
        raise SolverError("integration stopped: max steps")

    monkeypatch.setattr(smoluchowski_model, "solve", fail)
    scene = st.tiny_study().base
    measured, summary = st.compute_row(json.dumps({"model": "meanfield",
                                                   "scene": scene.to_json()}))
    assert measured["steady"] is False and math.isnan(measured["alpha_inf"])
    assert math.isnan(measured["tau_inf"]) and "SolverError" in measured["note"]
    assert np.isnan(summary["distribution"]).all()


def test_downsample_keeps_the_mean():
    t = np.linspace(0, 500, 5001)
    y = np.sin(t) + t
    ts, ys = st.downsample(t, y)
    assert ts.size == st.SAMPLES
    assert ys.mean() == pytest.approx(y.mean(), rel=1e-3)


def test_compare_report_routes_the_full_paper_report_to_the_study(monkeypatch, tmp_path):
    from reports import registry

    calls = []
    monkeypatch.setattr(st, "main", lambda out, **kw: calls.append((out, kw)) or tmp_path)
    registry.run_report("paper", scale="full")
    registry.run_report("study", out_dir=tmp_path, scale="tiny", scheduler="tcp://x:1")
    assert calls == [(None, {"scheduler": None, "study": "full"}),
                     (tmp_path, {"scheduler": "tcp://x:1", "study": "tiny"})]


def test_a_particle_estimate_names_its_realizations_even_one():
    """One realization's error is its time average's, not the spread over realizations: the
    count says which, and a mean-field value (no error) stands alone."""
    from compare.analysis.observables import Estimate
    from reports.study.data import estimate_text

    assert estimate_text(Estimate(25.73, 0.19, 1)) == "25.73 ± 0.19 (1)"
    # rounded to the error's second significant figure
    assert estimate_text(Estimate(37.44, 1.1, 5)) == "37.4 ± 1.1 (5)"
    assert estimate_text(Estimate(31.29, 0.0, 1)) == "31.29"
    # realizations stopped by runaway growth are named beside the others' estimate
    assert estimate_text(Estimate(7729.0, 31.0, 2), runaway=3) == "7729 ± 31 (2; 3 ran away)"
    assert estimate_text(None, runaway=5) == "5 ran away"


# a scene whose aggregates outgrow the box within seconds (tests/test_cli_run.py): W1 = 1, so
# the largest settles more than L/8 per step once it is about L/4 across
RUNAWAY = """name = "runaway"
[particles]
N0 = 400
r1 = 0.08
W1 = 1.0
[aggregates]
gamma = 50.0
[run]
dt = 0.05
t_end = 80.0
window = 1.0
"""


def test_a_realization_that_runs_away_is_a_row_that_says_so():
    """Runaway growth is an outcome of the point, stored (and so not retried by every fill);
    primaries too fast for run.dt are a bad scene, left to fail as before."""
    import json

    import particle_model
    from compare.base.scene import Scene

    scene = Scene.from_toml(RUNAWAY)
    spec = {"model": "particle", "scene": scene.to_json(), "seed": 0, "checkpoint": ""}
    measured, summary = st.compute_row(json.dumps(spec))
    row = {"model": "particle", **measured}
    assert st.ran_away(row) and measured["steady"] is False
    assert math.isnan(measured["alpha_inf"]) and math.isnan(measured["tau_inf"])
    assert np.isnan(summary["distribution"]).all() and summary["time"].size == 0
    # the note's facts are the engine's stop: the largest aggregate is box-sized or holds
    # most of the primaries
    note = measured["note"]
    radius = float(note.split("radius ")[1].split(",")[0])
    size = int(note.split("(size ")[1].split(",")[0])
    assert radius >= scene.flow.L / 8 or size >= scene.particles.N0 / 2
    fast = scene.updated({"particles.W1": 10.0, "run.dt": 0.1, "run.t_end": 1.0,
                          "aggregates.gamma": 1.0})
    spec = {**spec, "scene": fast.to_json()}
    with pytest.raises(particle_model.StepTooLong, match="reduce run.dt") as stop:
        st.compute_row(json.dumps(spec))
    assert stop.value.time == 0.0 and stop.value.largest == 1
    assert stop.value.radius == pytest.approx(fast.particles.r1)


def test_a_stop_is_runaway_growth_when_the_largest_is_box_sized_or_holds_most_mass():
    from particle_model.realization import runaway_stop

    assert runaway_stop(10, 0.6, 100, 4.0)            # radius >= L/8
    assert runaway_stop(60, 0.1, 100, 4.0)            # 60 % of the primaries
    assert not runaway_stop(1, 0.004, 100_000, 4.0)   # a primary too fast: run.dt
    assert not runaway_stop(40, 0.49, 100, 4.0)


def test_a_point_with_runaway_realizations_estimates_from_the_others(filled, tmp_path):
    tiny, _ = filled
    ours = tmp_path / "ours"
    shutil.copytree(tiny.folder, ours, ignore=shutil.ignore_patterns("*.png", "ckpt"))
    study = replace(tiny, folder=ours)
    store = st.Store(ours)
    rows, sums = store.rows(), store.summaries()
    p = st.Data(study).point("uniform")
    k0, k1 = (study.particle_row(p, s).key for s in study.seeds)
    gone = {**rows[k1], "alpha_inf": math.nan, "alpha_inf_se": math.nan, "tau_inf": math.nan,
            "steady": False, "note": "runaway growth at t = 1: the largest aggregate holds 90%"}
    empty = {**sums[k1], "distribution": np.full_like(sums[k1]["distribution"], np.nan),
             "time": np.zeros(0), "mean_size": np.zeros(0),
             "fragments": np.zeros(0, np.int64), "fragment_events": np.zeros(0, np.int64)}
    store.add([(gone, empty)])
    v = st.Data(study).view(p, study.closures[0])
    assert v.runaway == 1 and v.alpha_particle.n == 1 and not v.alpha_particle.steady
    assert v.alpha_particle.value == rows[k0]["alpha_inf"]
    assert np.array_equal(v.dist_particle, sums[k0]["distribution"])
    page = st.render(study).read_text()
    base = page.split("## Base point")[1].split("## Findings")[0]
    ran = [line for line in base.splitlines() if "1 ran away" in line]
    assert len(ran) == 1 and ran[0].startswith("| uniform |"), base
    assert "runaway growth stopped particle realizations at uniform, base point (1 of 2" in page
