"""meanfield.max_size = "auto": the schema field, the grid sized from the shear law and
extended while mass leaves it, and an integer max_size keeping its booked loss."""

import json
import warnings

import numpy as np
import pytest

import smoluchowski_model as sm
from compare import cli
from compare.base.scene import MeanField, Scene, SceneError, load_scene
from compare.physics import aggregates as agg_laws
from compare.physics import shear as shear_laws
from smoluchowski_model import grid as grids
from smoluchowski_model.model import auto_grids, build_model


# ------------------------------------------------------------------------ the schema field
def test_auto_is_the_default_and_the_paper_scene_uses_it():
    assert MeanField().max_size == "auto"
    assert Scene().meanfield.max_size == "auto"
    assert load_scene("paper").meanfield.max_size == "auto"
    assert load_scene("quick").meanfield.max_size == 1000       # kept explicit


@pytest.mark.parametrize("value", ["auto", 2, 5000, 10**8])
def test_auto_and_integers_round_trip(value, tmp_path):
    s = load_scene("paper").updated({"meanfield.max_size": value})
    assert s.meanfield.max_size == value
    assert Scene.from_dict(s.to_dict()) == s
    assert Scene.from_toml(s.to_toml()) == s
    assert Scene.from_json(s.to_json()) == s
    assert load_scene(s.save(tmp_path / "s.toml")) == s
    assert json.loads(s.to_json())["meanfield"]["max_size"] == value
    assert type(Scene.from_toml(s.to_toml()).meanfield.max_size) is type(value)


def test_auto_and_an_integer_hash_differently():
    s = load_scene("paper")
    assert s.content_hash() != s.updated({"meanfield.max_size": 4000}).content_hash()
    assert s.content_hash() == s.updated({"meanfield.max_size": "auto"}).content_hash()


BAD = ["big", "Auto", "", 1, 0, -5, 10**8 + 1, 1.5, 4000.0, 1e4, True, None, [4000]]


@pytest.mark.parametrize("value", BAD, ids=[repr(v) for v in BAD])
def test_bad_max_size_names_field_value_and_allowed_values(value):
    with pytest.raises(SceneError) as info:
        load_scene("paper").updated({"meanfield.max_size": value})
    msg = str(info.value)
    assert msg.startswith("meanfield.max_size = ")
    assert repr(value) in msg
    assert "'auto' or an integer in [2, 100000000]" in msg


def test_bad_max_size_in_toml_and_on_the_command_line(capsys):
    with pytest.raises(SceneError, match=r"meanfield.max_size = 'automatic' is unknown"):
        Scene.from_toml('[meanfield]\nmax_size = "automatic"\n')
    assert cli.main(["show", "paper", "--set", "meanfield.max_size=auto"]) == 0
    assert "'auto'" in capsys.readouterr().out
    assert cli.main(["show", "paper", "--set", "meanfield.max_size=2.5"]) == 2
    assert "meanfield.max_size" in capsys.readouterr().err


# ------------------------------------------------------------------------ the first end
def test_first_end_is_twice_m_star_at_the_low_quantile():
    scene = load_scene("paper").updated({"aggregates.rule": "erosion"})
    law = shear_laws.shear_law(scene)
    a = scene.aggregates
    S_q = float(law.quantile(grids.AUTO_QUANTILE))
    m = agg_laws.max_stable_size(S_q, a.gamma, a.df, a.zeta_break)
    assert grids.auto_max_size(scene) == min(int(np.ceil(2 * m)), grids.max_size_cap(scene))
    # erosion's threshold zeta makes its aggregates stronger, its grid longer
    assert grids.auto_max_size(scene) > grids.auto_max_size(load_scene("paper"))
    assert grids.max_size_cap(scene) == 100 * scene.particles.N0
    disc = scene.updated({"meanfield.grid": "discrete"})
    assert grids.max_size_cap(disc) == grids.DISCRETE_AUTO_CAP == 4096
    assert grids.auto_max_size(disc) <= grids.DISCRETE_AUTO_CAP
    # weak aggregates: never below the floor
    weak = load_scene("quick").updated({"aggregates.gamma": 0.01,
                                        "meanfield.max_size": "auto"})
    assert grids.auto_max_size(weak) == grids.AUTO_FLOOR


def test_grids_grow_fourfold_to_the_cap_and_a_given_size_fixes_them():
    scene = load_scene("paper")
    tried = list(auto_grids(scene))
    ends = [g.max_size for g in tried]
    cap = grids.max_size_cap(scene)
    assert ends[0] >= grids.auto_max_size(scene)
    assert ends[-1] >= cap and all(e < cap for e in ends[:-1])
    assert all(b >= min(4 * a, cap) for a, b in zip(ends, ends[1:]))
    # pivot counts in steps of 16 (few array shapes to compile for)
    assert all(g.K % grids.SECTIONAL_BUCKET == 0 for g in tried)
    assert tried[0].K == sm.sectional_grid(ends[0], 1.1, 32).K
    assert sm.sectional_grid(grids.auto_max_size(scene), 1.1, 32).K > tried[0].K - 16
    disc = scene.updated({"meanfield.grid": "discrete"})
    assert [g.max_size for g in auto_grids(disc)] == [4096]
    assert grids.auto_grid(disc, 300).max_size == 512
    assert [g.max_size for g in auto_grids(disc, kernel=np.ones((30, 30)))] == [30]
    assert build_model(disc, kernel=np.ones((30, 30))).grid.max_size == 30
    assert len(list(auto_grids(scene.updated({"run.fragmentation": False})))) == 1


# ------------------------------------------------------------------------ extension
@pytest.fixture(scope="module")
def small():
    """A cheap scene whose automatic grid fits at once (F1 on the shear kernel)."""
    return load_scene("quick").updated({"meanfield.max_size": "auto",
                                        "meanfield.kernel": "shear",
                                        "meanfield.closure": "formation",
                                        "run.t_end": 50.0, "run.output_interval": 0.5})


@pytest.fixture(scope="module")
def fitted(small):
    with warnings.catch_warnings():
        warnings.simplefilter("error")          # no warning from a grid that fits
        return sm.solve(small, snapshots=3)


def test_a_grid_that_fits_is_used_as_is(fitted, small):
    a = fitted.attrs
    assert a["steady"] == 1 and np.isfinite(a["alpha_inf"]) and np.isfinite(a["tau_inf"])
    assert a["max_size"] == grids.grid_from_scene(small).max_size >= grids.auto_max_size(small)
    assert a["grid_extensions"] == 0 and a["n_pivots"] % grids.SECTIONAL_BUCKET == 0
    assert a["max_size_setting"] == "auto" and a["mass_left_grid"] == 0
    assert a["mass_lost"] <= small.meanfield.rtol * small.particles.N0 / small.flow.L ** 3


def test_a_short_first_grid_is_extended_and_solved_again(small, fitted, monkeypatch):
    monkeypatch.setattr(grids, "AUTO_MARGIN", 0.02)   # first end far too short
    monkeypatch.setattr(grids, "SECTIONAL_BUCKET", 1)
    first = grids.auto_max_size(small)
    assert first < fitted.attrs["max_size"] / 4
    with warnings.catch_warnings():
        warnings.simplefilter("error")   # the short grid's loss warning is not passed on
        ds = sm.solve(small, snapshots=3)
    a = ds.attrs
    tried = [g.max_size for g in auto_grids(small)]
    assert a["grid_extensions"] >= 1 and a["max_size"] == tried[a["grid_extensions"]]
    assert tried[0] == first
    assert a["steady"] == 1 and a["mass_left_grid"] == 0
    assert a["alpha_inf"] == pytest.approx(fitted.attrs["alpha_inf"], rel=1e-4)
    assert a["tau_inf"] == pytest.approx(fitted.attrs["tau_inf"], rel=1e-4)
    ss = sm.steady_state(small)
    assert ss.attrs["grid_extensions"] >= 1 and ss.attrs["steady"] == 1
    assert ss.attrs["alpha_inf"] == pytest.approx(fitted.attrs["alpha_inf"], rel=1e-4)


@pytest.mark.filterwarnings("ignore:.*no steady state")
def test_loss_at_the_cap_is_reported_as_runaway(small, monkeypatch):
    monkeypatch.setattr(grids, "AUTO_MARGIN", 0.02)
    monkeypatch.setattr(grids, "SECTIONAL_BUCKET", 1)
    monkeypatch.setattr(grids, "max_size_cap", lambda scene: 4 * grids.AUTO_FLOOR)
    with pytest.warns(RuntimeWarning, match="runaway growth"):
        ds = sm.solve(small, snapshots=3, steady_limit=200.0)
    a = ds.attrs
    assert a["max_size"] == 4 * grids.AUTO_FLOOR and a["mass_left_grid"] == 1
    assert a["steady"] == 0 and np.isnan(a["alpha_inf"]) and a["mass_lost"] > 0
    with pytest.raises(sm.GridOverflowError):
        sm.solve(small, snapshots=3, steady_limit=200.0, strict=True)


# ------------------------------------------------------------------------ an integer max_size
@pytest.mark.filterwarnings("ignore:.*no steady state")
def test_an_explicit_short_grid_still_books_the_loss(small):
    short = small.updated({"meanfield.max_size": 40})
    with pytest.warns(RuntimeWarning, match="left the grid beyond size 40"):
        ds = sm.solve(short, snapshots=3, steady_limit=200.0)
    a = ds.attrs
    assert a["max_size"] == 40 and a["grid_extensions"] == 0 and a["max_size_setting"] == "40"
    assert a["mass_left_grid"] == 1 and a["mass_lost"] > 0
    with pytest.raises(sm.GridOverflowError, match="beyond size 40"):
        sm.solve(short, snapshots=3, steady_limit=200.0, strict=True)
    with pytest.warns(RuntimeWarning, match="mass leaves the grid"):
        ss = sm.steady_state(short)
    assert ss.attrs["steady"] == 0 and ss.attrs["max_size"] == 40


# ------------------------------------------------------------------------ the paper point
@pytest.mark.slow   # 10-13 s; run with make test-slow
def test_auto_answers_the_erosion_point_that_loses_mass_past_4000():
    """The paper's erosion point at gamma = 8 loses 3.7 % of its mass past 4000 (no steady
    state); with the default grid it is steady and agrees with a 40000 grid."""
    scene = load_scene("paper").updated({"aggregates.rule": "erosion"})
    assert scene.aggregates.gamma == 8.0
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        auto = sm.solve(scene, snapshots=2)
    big = sm.solve(scene.updated({"meanfield.max_size": 40000}), snapshots=2)
    a = auto.attrs
    assert a["steady"] == 1 and a["mass_left_grid"] == 0 and a["max_size"] > 4000
    assert np.isfinite(a["tau_inf"])
    assert a["alpha_inf"] == pytest.approx(big.attrs["alpha_inf"], rel=1e-4)
    assert a["tau_inf"] == pytest.approx(big.attrs["tau_inf"], rel=1e-4)
    ss = sm.steady_state(scene)
    assert ss.attrs["steady"] == 1 and ss.attrs["max_size"] > 4000
    assert ss.attrs["alpha_inf"] == pytest.approx(big.attrs["alpha_inf"], rel=1e-4)
