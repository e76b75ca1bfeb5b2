"""Long checks (pytest -m slow): grids against each other on a scene, the interpolated
crossing rates, the IMEX reference integrator."""

import math

import numpy as np
import pytest

import smoluchowski_model as sm
from compare.base.scene import load_scene
from compare.physics import shear as shear_laws
from smoluchowski_model import closures
from smoluchowski_model.grid import sectional_grid

pytestmark = pytest.mark.slow


def test_sectional_steady_state_converges_to_the_discrete_one():
    scene = load_scene("quick").updated({"meanfield.max_size": 1200, "meanfield.grid": "discrete",
                                         "meanfield.kernel": "shear",
                                         "meanfield.closure": "formation"})
    ref = sm.steady_state(scene).attrs["alpha_inf"]
    errs = []
    for ratio in (1.3, 1.1, 1.03):
        sc = scene.updated({"meanfield.grid": "sectional", "meanfield.grid_ratio": ratio,
                            "meanfield.discrete_below": 16})
        errs.append(abs(sm.steady_state(sc).attrs["alpha_inf"] / ref - 1.0))
    assert errs[0] > errs[1] > errs[2]
    assert errs[2] < 2e-3


def test_interpolated_crossing_rates_match_the_exact_ones():
    scene = load_scene("paper")
    law = shear_laws.shear_law(scene)
    x = sectional_grid(10**6, 1.1, 32).x
    s = np.where(x >= 2, 8.0 * x ** (-1.0 / 3.0), np.inf)
    dt = scene.run.dt
    rho = math.exp(-dt)
    fast = closures.crossing_rates(s, dt, rho, scene=scene)
    pick = np.array([1, 5, 20, 40, 60, 90, len(x) - 1])
    exact = closures.crossing_rates(s[pick], dt, rho, law=law, exact=True)
    np.testing.assert_allclose(fast[pick], exact, rtol=1e-3)


def test_imex_reference_agrees_with_the_default_integrator():
    K = 40
    x = np.arange(1, K + 1, dtype=float)
    from compare.physics import fragments
    B = fragments.daughter_matrix(K, "large_scale")
    n0 = np.zeros(K)
    n0[0] = 1.0
    kw = dict(rate=0.05 * (x - 1) ** 1.5, daughters=B, t_eval=[2.0, 10.0], rtol=1e-9,
              atol=1e-15)
    a = sm.integrate(n0, sm.ConstantKernel(1.0), **kw)
    b = sm.integrate(n0, sm.ConstantKernel(1.0), solver="kencarp4", **kw)
    np.testing.assert_allclose(b.concentration, a.concentration, rtol=1e-5, atol=1e-13)


def test_paper_scene_closures_reach_steady_states():
    scene = load_scene("paper").updated({"meanfield.grid": "sectional",
                                         "meanfield.kernel": "shear"})
    out = {}
    for closure in ("formation", "renewal", "formation_renewal", "formation_crossing"):
        ds = sm.solve(scene.updated({"meanfield.closure": closure}), snapshots=2)
        assert ds.attrs["steady"] == 1
        out[closure] = ds.attrs["alpha_inf"]
    # more ways to break give smaller aggregates
    assert out["formation_renewal"] < out["formation"]
    assert out["formation_crossing"] < out["formation"]


def test_scene_defaults_ghost_kernel_with_formation_and_crossing():
    scene = load_scene("quick").updated({"meanfield.grid": "sectional",
                                         "meanfield.kernel": "ghost",
                                         "meanfield.closure": "formation_crossing"})
    ds = sm.solve(scene, snapshots=2)
    assert ds.attrs["steady"] == 1 and ds.attrs["mass_error"] < 1e-12
    ss = sm.steady_state(scene)
    assert ss.attrs["alpha_inf"] == pytest.approx(ds.attrs["alpha_inf"], rel=1e-7)
