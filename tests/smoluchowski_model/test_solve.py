"""solve(scene) and steady_state(scene) on small scenes."""

import numpy as np
import pytest

import smoluchowski_model as sm
from compare.base import names
from compare.base.io import read_dataset, write_dataset
from compare.base.scene import load_scene
from smoluchowski_model.closures import MeasuredClosure
from smoluchowski_model.model import build_model


@pytest.fixture(scope="module")
def scene():
    return load_scene("quick").updated({"meanfield.grid": "sectional",
                                        "meanfield.kernel": "shear",
                                        "meanfield.closure": "formation",
                                        "meanfield.max_size": 2000, "run.t_end": 50.0,
                                        "run.output_interval": 0.5})


@pytest.fixture(scope="module")
def solved(scene):
    return sm.solve(scene, snapshots=11)


def test_solve_reaches_a_steady_state_with_alpha_and_tau(solved, scene):
    a = solved.attrs
    assert a["steady"] == 1 and a["closure"] == "formation" and a["kernel"] == "shear"
    assert np.isfinite(a["alpha_inf"]) and a["alpha_inf"] > 2.0
    assert 0.0 < a["tau_inf"] < a["steady_time"]
    assert a["mass_error"] < 1e-12
    assert a["min_concentration"] > -1e-12
    assert a[names.ATTR_SCENE_HASH] == scene.content_hash()
    # box counts: N0 primaries at t = 0, N0 / <a> aggregates at the end
    N = solved[names.N_AGGREGATES].values
    assert N[0] == pytest.approx(scene.particles.N0, rel=1e-12)
    np.testing.assert_allclose(solved[names.MEAN_SIZE], scene.particles.N0 / N, rtol=1e-10)
    steady_counts = solved[names.STEADY_DISTRIBUTION].values
    assert steady_counts.sum() == pytest.approx(scene.particles.N0 / a["alpha_inf"], rel=1e-9)
    for var in solved.data_vars:
        assert {"units", "long_name"} <= set(solved[var].attrs)


def test_tau_inf_matches_eq24_on_the_output_series(scene):
    """The exact quadrature of Eq. 24 and the trapezoid rule on the output grid agree
    where the run is already steady at t_end (the integrand is ~0 beyond): this scene is
    steady by t ~ 950 (tau_inf ~ 100), so outputs to t = 1500 hold the whole relaxation."""
    long = sm.solve(scene.updated({"run.t_end": 1500.0}), snapshots=2)
    a = long.attrs
    t = long[names.TIME].values
    y = long[names.MEAN_SIZE].values
    assert a["steady"] == 1 and a["steady_time"] <= t[-1]
    tau = np.trapezoid(1.0 - y / a["alpha_inf"], t)
    assert tau == pytest.approx(a["tau_inf"], rel=1e-4)


def test_tau_inf_integrates_past_the_outputs(solved):
    """Outputs end at t_end = 50, long before the steady state (t ~ 950): tau_inf comes from
    the integration run on to it, and the outputs hold only part of Eq. 24's integral."""
    a = solved.attrs
    t = solved[names.TIME].values
    y = solved[names.MEAN_SIZE].values
    assert a["steady"] == 1 and a["steady_time"] > 10 * t[-1]
    partial = np.trapezoid(1.0 - y / a["alpha_inf"], t)
    assert 0.0 < partial < a["tau_inf"]


def test_direct_steady_state_equals_long_time_integration(solved, scene):
    ss = sm.steady_state(scene)
    assert ss.attrs["steady"] == 1
    assert ss.attrs["alpha_inf"] == pytest.approx(solved.attrs["alpha_inf"], rel=1e-7)
    np.testing.assert_allclose(ss[names.STEADY_DISTRIBUTION], solved[names.STEADY_DISTRIBUTION],
                               rtol=1e-5, atol=1e-9 * scene.particles.N0)


def test_diffrax_solvers_give_the_steady_state_reached_after_t_end(scene):
    """The diffrax reference path integrates past t_end to the steady-state event like the
    default integrator: its alpha_inf and tau_inf are the steady ones, not the state at the
    last output time (t_end = 10 here, long before the steady state)."""
    short = scene.updated({"run.t_end": 10.0})
    ndf = sm.solve(short, snapshots=2, steady_limit=5000.0)
    assert ndf.attrs["steady"] == 1 and ndf.attrs["steady_time"] > 10 * 10.0
    kv = sm.solve(short, snapshots=2, solver="kvaerno5", steady_limit=5000.0)
    assert kv.attrs["steady"] == 1 and kv.attrs["steady_time"] > 10 * 10.0
    assert kv.attrs["alpha_inf"] == pytest.approx(ndf.attrs["alpha_inf"], rel=1e-5)
    assert kv.attrs["tau_inf"] == pytest.approx(ndf.attrs["tau_inf"], rel=1e-4)
    np.testing.assert_allclose(kv[names.MEAN_SIZE], ndf[names.MEAN_SIZE], rtol=1e-5)


def test_result_round_trips_through_netcdf(solved, tmp_path):
    pytest.importorskip("h5py")
    path = write_dataset(solved, tmp_path / "mf.nc")
    back = read_dataset(path)
    assert back.attrs["alpha_inf"] == solved.attrs["alpha_inf"]
    np.testing.assert_array_equal(back[names.MEAN_SIZE], solved[names.MEAN_SIZE])


def test_measured_kernel_and_closure_reproduce_the_named_ones():
    """Tallies passed as plain arrays give the same equations as the scene's laws."""
    scene = load_scene("quick").updated({"meanfield.max_size": 40, "meanfield.grid": "discrete",
                                         "meanfield.kernel": "shear",
                                         "meanfield.closure": "renewal",
                                         "run.t_end": 20.0, "run.output_interval": 1.0})
    named = build_model(scene)
    clo = named.closure
    B = (clo.operator + np.diag(clo.rate)) / np.where(clo.rate > 0, clo.rate, 1.0)[None, :]
    measured = MeasuredClosure(rate=clo.rate, daughters=B)
    with pytest.warns(RuntimeWarning):
        a = sm.solve(scene, snapshots=3)
        b = sm.solve(scene, kernel=named.kernel.matrix, closure=measured, snapshots=3)
    assert b.attrs["kernel"] == "measured" and b.attrs["closure"] == "measured"
    np.testing.assert_allclose(b[names.MEAN_SIZE], a[names.MEAN_SIZE], rtol=1e-9)


def test_switches_are_honoured(scene):
    still = sm.solve(scene.updated({"run.aggregation": False, "run.t_end": 5.0}), snapshots=2)
    np.testing.assert_allclose(still[names.MEAN_SIZE], 1.0)
    assert still.attrs["alpha_inf"] == 1.0 and still.attrs["tau_inf"] == pytest.approx(0.0)
    with pytest.warns(RuntimeWarning, match="no steady state"):
        runaway = sm.solve(scene.updated({"run.fragmentation": False, "run.t_end": 5.0}),
                           snapshots=2, steady_limit=20.0)
    assert runaway.attrs["closure"] == "none" and runaway.attrs["steady"] == 0
    assert np.isnan(runaway.attrs["alpha_inf"])
    with pytest.raises(ValueError, match="no steady state"):
        sm.steady_state(scene.updated({"run.fragmentation": False}))


def test_measured_names_without_tallies_are_refused(scene):
    with pytest.raises(ValueError, match="kernel=K_ij"):
        sm.solve(scene.updated({"meanfield.kernel": "measured"}))
    with pytest.raises(ValueError, match="MeasuredClosure"):
        sm.solve(scene.updated({"meanfield.closure": "measured"}))


def test_a_state_decaying_uniformly_by_a_leak_is_steady_in_its_observables():
    """`steady_in_observables`: the whole distribution decaying uniformly by 1e-8 (mass
    leaving the grid at 1e-9 of the total, say) leaves N and <a> within STILL_RTOL; a
    shift of the mean size, or of the number, by 1e-5 does not."""
    from smoluchowski_model.solve import STILL_RTOL, steady_in_observables

    x = np.arange(1.0, 201.0)
    n = np.exp(-x / 30.0)
    assert steady_in_observables(n, n * (1 - 1e-8), x)
    assert not steady_in_observables(n, n * (1 - 1e-5), x)
    shifted = np.exp(-x / (30.0 * (1 + 10 * STILL_RTOL)))
    shifted *= n.sum() / shifted.sum()          # the same number, a larger mean size
    assert not steady_in_observables(n, shifted, x)
    assert not steady_in_observables(n, np.zeros_like(n), x)
