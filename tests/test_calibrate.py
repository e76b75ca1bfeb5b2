"""compare calibrate: the fit recovers known factors from a tiny synthetic points table whose
"particle" values the mean field produced with those factors."""

import csv
import math
import warnings

import numpy as np
import pytest

import smoluchowski_model as sm
from compare import cli
from compare.analysis import calibrate as cal
from compare.base.scene import load_scene

TRUE = {"meanfield.collision_efficiency": 0.7, "meanfield.breakup_rate_factor": 1.4}
GAMMAS = (3.2, 3.6, 4.0)          # every 3rd held out: gamma = 4.0
SPREAD = {"alpha_inf": 0.01, "tau_inf": 0.02}   # the two "realizations": value (1 +- spread)
COLUMNS = ["key", "model", "closure", "variant", "rule", "zeta_threshold", "gamma", "N0", "df",
           "dt", "W1", "t_end", "seed", "alpha_inf", "alpha_inf_se", "tau_inf", "tau_inf_se",
           "steady"]


def _base():
    return load_scene("quick").updated({"name": "tiny", "meanfield.max_size": 300,
                                        "run.t_end": 50.0, "meanfield.rtol": 1e-10})


UNSTEADY_GAMMA = 3.8              # one realization steady, the other ran away: left out


@pytest.fixture(scope="module")
def table(tmp_path_factory):
    """The synthetic table: per gamma two particle rows around the mean field with the TRUE
    factors, a mean-field row (ignored) and a superseded particle row at another t_end whose
    key the plan does not have; and a point with one realization without a steady state
    (left out whole). `plain.csv`: the same without the superseded rows."""
    folder = tmp_path_factory.mktemp("calibrate")
    base = _base()
    base.save(folder / "tiny.toml")
    rows, superseded, truth = [], [], {}
    for g in GAMMAS:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            ds = sm.solve(base.updated({"aggregates.gamma": g, **TRUE}), snapshots=2)
        truth[g] = (ds.attrs["alpha_inf"], ds.attrs["tau_inf"])
        common = {"variant": "large_scale", "rule": "large_scale", "zeta_threshold": "rule",
                  "gamma": g, "N0": base.particles.N0, "df": base.aggregates.df,
                  "dt": base.run.dt, "W1": base.particles.W1, "t_end": base.run.t_end}
        for seed, sign in enumerate((1, -1)):
            rows.append({**common, "key": f"p{g}_{seed}", "model": "particle", "closure": "",
                         "seed": seed, "steady": "true",
                         "alpha_inf": truth[g][0] * (1 + sign * SPREAD["alpha_inf"]),
                         "alpha_inf_se": 0.1, "tau_inf_se": 0.1,
                         "tau_inf": truth[g][1] * (1 + sign * SPREAD["tau_inf"])})
        rows.append({**common, "key": f"m{g}", "model": "meanfield",
                     "closure": "formation_crossing", "seed": "", "steady": "true",
                     "alpha_inf": 1.0, "alpha_inf_se": 0.0, "tau_inf": 1.0, "tau_inf_se": 0})
        superseded.append({**common, "t_end": base.run.t_end / 2, "key": f"s{g}",
                           "model": "particle", "closure": "", "seed": 0, "steady": "true",
                           "alpha_inf": 1.0, "alpha_inf_se": 0.1, "tau_inf": 1.0,
                           "tau_inf_se": 0.1})
    away = {**common, "gamma": UNSTEADY_GAMMA, "model": "particle", "closure": ""}
    rows += [{**away, "key": "u0", "seed": 0, "steady": "true", "alpha_inf": 1.0,
              "alpha_inf_se": 0.1, "tau_inf": 1.0, "tau_inf_se": 0.1},
             {**away, "key": "u1", "seed": 1, "steady": "false", "alpha_inf": "nan",
              "alpha_inf_se": "nan", "tau_inf": "nan", "tau_inf_se": "nan"}]
    for name, table_rows in (("points.csv", rows + superseded), ("plain.csv", rows)):
        with (folder / name).open("w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=COLUMNS)
            w.writeheader()
            w.writerows(table_rows)
    return folder, folder / "points.csv", truth


# the rows the table's plan has: every row but the superseded ones
PLAN = {f"p{g}_{s}" for g in GAMMAS for s in (0, 1)} | {f"m{g}" for g in GAMMAS} | {"u0", "u1"}


def test_read_points_pools_realizations_into_mean_and_standard_error(table):
    _, path, truth = table
    points = cal.read_points(path, keys=PLAN)
    obs = points.observations
    assert [o.changes["aggregates.gamma"] for o in obs] == list(GAMMAS)
    for o in obs:
        a, t = truth[o.changes["aggregates.gamma"]]
        assert o.realizations == 2
        assert o.alpha_inf == pytest.approx(a, rel=1e-14)
        # two values a (1 +- e): standard deviation a e sqrt(2), over sqrt(2)
        assert o.alpha_inf_se == pytest.approx(a * SPREAD["alpha_inf"], rel=1e-12)
        assert o.tau_inf_se == pytest.approx(t * SPREAD["tau_inf"], rel=1e-12)
        assert o.changes["aggregates.zeta_threshold"] == "rule"
    # the point with a realization that ran away is left out whole, not fitted from the other
    assert len(points.left_out) == 1
    assert f"gamma={UNSTEADY_GAMMA:g}" in points.left_out[0]
    assert "1 of 2 realizations" in points.left_out[0]


def test_read_points_reads_only_the_plans_rows(table):
    """Without the plan's keys a superseded run (another t_end) is a point of its own; with
    them it is gone."""
    _, path, _ = table
    t_end = _base().run.t_end
    every = cal.read_points(path).observations
    assert sorted(o.changes["run.t_end"] for o in every) == [t_end / 2] * 3 + [t_end] * 3
    planned = cal.read_points(path, keys=PLAN).observations
    assert [o.changes["run.t_end"] for o in planned] == [t_end] * 3
    with pytest.raises(ValueError, match="no point whose particle rows"):
        cal.read_points(path, keys={"u0", "u1"})


def test_calibrate_cli_reads_the_paper_studys_plan(monkeypatch):
    """`compare calibrate` on the study's table reads each planned point once, at its
    current t_end, and names the points it leaves out."""
    seen = {}

    class Stop(Exception):
        pass

    def capture(observations, base, **kw):
        seen["observations"], seen["left_out"] = observations, kw["left_out"]
        raise Stop

    monkeypatch.setattr(cal, "calibrate", capture)
    with pytest.raises(Stop):
        cli.main(["--debug", "calibrate", "--quiet"])   # --debug: Stop reaches here
    from reports.study import full_study

    points = full_study().points()
    where = [tuple(sorted(o.changes.items())) for o in seen["observations"]]
    assert len(where) == len(set(where))
    assert len(seen["observations"]) + len(seen["left_out"]) == len(points)
    planned = {(p.variant.rule, p.scene.aggregates.gamma, p.scene.particles.N0,
                p.scene.aggregates.df, p.scene.run.dt, p.scene.particles.W1,
                p.scene.run.t_end) for p in points}
    for o in seen["observations"]:
        c = o.changes
        assert (c["aggregates.rule"], c["aggregates.gamma"], c["particles.N0"],
                c["aggregates.df"], c["run.dt"], c["particles.W1"], c["run.t_end"]) in planned


def test_holdout_rules():
    obs = [cal.Observation(f"p{i}", {}, {"gamma": str(g), "variant": v}, 1, 1, 1, 1, 1)
           for i, (g, v) in enumerate([(4, "a"), (6, "b"), (8, "a"), (10, "b")])]
    assert cal.holdout_mask(obs, every=2).tolist() == [False, True, False, True]
    assert cal.holdout_mask(obs, where="gamma=8").tolist() == [False, False, True, False]
    assert cal.holdout_mask(obs, where="variant=b").tolist() == [False, True, False, True]
    with pytest.raises(ValueError, match="column=value with a column among gamma, variant"):
        cal.holdout_mask(obs, where="colour=red")
    with pytest.raises(ValueError, match="must be an integer >= 2"):
        cal.holdout_mask(obs, every=1)


def test_calibrate_cli_recovers_the_factors_and_predicts_the_held_out_point(table, capsys):
    folder, path, truth = table
    out = folder / "out"
    code = cli.main(["calibrate", str(folder / "plain.csv"), "--scene",
                     str(folder / "tiny.toml"),
                     "--holdout-every", "3", "--out", str(out), "--quiet"])
    assert code == 0
    text = capsys.readouterr().out
    assert "held-out rms relative error of alpha_inf" in text
    for name in ("calibration.md", "calibration.png", "calibration.csv"):
        assert (out / name).is_file()
    with (out / "calibration.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert [int(r["held_out"]) for r in rows] == [0, 0, 1]
    held = rows[2]
    a, t = truth[GAMMAS[2]]
    # the held-out point: far off before, on the truth after
    assert abs(float(held["alpha_inf_before"]) / a - 1) > 0.05
    assert float(held["alpha_inf_after"]) == pytest.approx(a, rel=1e-4)
    assert float(held["tau_inf_after"]) == pytest.approx(t, rel=1e-4)
    md = (out / "calibration.md").read_text()
    assert "meanfield.collision_efficiency" in md and "calibration.png" in md


def test_calibrate_function_fitted_values_and_uncertainties(table):
    folder, path, truth = table
    obs = cal.read_points(path, keys=PLAN).observations
    base = load_scene(folder / "tiny.toml")
    held = cal.holdout_mask(obs, every=3)
    res = cal.calibrate(obs, base, held_out=held)
    for p, v in zip(res.parameters, res.fitted):
        assert v == pytest.approx(TRUE[p], rel=1e-4), p
    # the data are the model's own: residuals ~0
    assert res.chi2_red < 1e-6
    assert np.all(np.isfinite(res.sigma)) and np.all(res.sigma > 0)
    # uncertainties from the realization errors: (J^T J)^-1 with the exact Jacobian;
    # here checked against the same formula on a Jacobian by central differences of solve()
    fit = np.flatnonzero(~held)
    J = []
    for i in fit:
        scene = cal.point_scene(base, obs[i])
        row = []
        for p in res.parameters:
            vals = []
            for sign in (1, -1):
                theta = dict(zip(res.parameters, res.fitted))
                theta[p] *= math.exp(sign * 1e-4)
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", RuntimeWarning)
                    ds = sm.solve(scene.updated(theta), snapshots=2)
                vals.append([ds.attrs["alpha_inf"], ds.attrs["tau_inf"]])
            row.append((np.array(vals[0]) - np.array(vals[1])) / 2e-4)
        se = np.array([obs[i].alpha_inf_se, obs[i].tau_inf_se])
        J.append(np.array(row).T / se[:, None])
    J = np.concatenate(J)
    sigma_fd = res.fitted * np.sqrt(np.diag(np.linalg.inv(J.T @ J)))
    np.testing.assert_allclose(res.sigma, sigma_fd, rtol=1e-3)
    before = res.relative_errors("before")
    after = res.relative_errors("after")
    assert np.all(before > 0.01) and np.all(after < 1e-5)


def test_bad_parameter_and_target_are_refused(table):
    folder, path, _ = table
    obs = cal.read_points(path, keys=PLAN).observations
    base = load_scene(folder / "tiny.toml")
    with pytest.raises(ValueError, match="parameter 'meanfield.rtol' cannot be fitted"):
        cal.calibrate(obs, base, parameters=["meanfield.rtol"])
    with pytest.raises(ValueError, match="target 'n_aggregates' is unknown"):
        cal.calibrate(obs, base, targets=["n_aggregates"])
    with pytest.raises(ValueError, match="every point is held out"):
        cal.calibrate(obs, base, held_out=[True, True, True])
