"""integrate(): closed-form solutions, conservation, positivity, runaway growth, grids."""

import numpy as np
import pytest

import smoluchowski_model as sm
from compare.physics import fragments
from smoluchowski_model.grid import discrete_grid, sectional_grid

K = 64


def _mono(K, M=1.0):
    n0 = np.zeros(K)
    n0[0] = M
    return n0


@pytest.mark.parametrize("kernel, times, M", [
    (sm.ConstantKernel(2.0), [0.25, 1.0, 2.0, 4.0], 0.5),
    (sm.AdditiveKernel(1.0), [0.05, 0.2, 0.4, 0.6], 1.0),
])
def test_closed_form_solutions_in_time(kernel, times, M):
    """Constant and additive kernels, monodisperse start (docs/numerics.md#analytic-checks)."""
    ds = sm.integrate(_mono(K, M), kernel, t_eval=times, rtol=1e-10, atol=1e-16)
    ref = kernel.solution(times, np.arange(1, K + 1), M)
    n = ds.concentration.values
    big = ref > 1e-8 * M          # the truncation at K touches only the far tail here
    err = np.abs(n - ref)[big] / ref[big]
    assert err.max() < 2e-6
    assert ds.attrs["mass_error"] < 1e-13


def test_diffrax_reference_solver_agrees():
    kernel = sm.ConstantKernel(1.0)
    t = [1.0, 3.0]
    a = sm.integrate(_mono(32), kernel, t_eval=t, rtol=1e-9, atol=1e-15)
    b = sm.integrate(_mono(32), kernel, t_eval=t, rtol=1e-9, atol=1e-15, solver="kvaerno5")
    np.testing.assert_allclose(a.concentration, b.concentration, rtol=2e-5, atol=1e-14)
    assert b.attrs["solver"] == "kvaerno5"


def test_error_falls_with_tolerance():
    """The global error of the adaptive integrator decreases with rtol and stays within a
    small multiple of it (tolerance proportionality)."""
    kernel = sm.ConstantKernel(1.0)
    t = [2.0]
    ref = kernel.solution(t, np.arange(1, 17), 1.0)[0]
    errs = []
    rtols = (1e-5, 1e-7, 1e-9)
    for rtol in rtols:
        n = sm.integrate(_mono(128), kernel, t_eval=t, rtol=rtol, atol=1e-18)
        errs.append(np.max(np.abs(n.concentration.values[0, :16] - ref) / ref))
    assert errs[0] > errs[1] > errs[2]
    assert all(e < 10 * r for e, r in zip(errs, rtols))


@pytest.mark.parametrize("rule", ["large_scale", "erosion"])
def test_mass_conserved_with_fragmentation_and_nonnegative(rule):
    x = np.arange(1, K + 1, dtype=float)
    rate = 0.5 * (x - 1.0) ** 1.5
    B = fragments.daughter_matrix(K, rule)
    t = np.linspace(0.0, 30.0, 7)
    ds = sm.integrate(_mono(K), sm.ConstantKernel(1.0), rate=rate, daughters=B, t_eval=t,
                      rtol=1e-9, atol=1e-16)
    total = ds.total_mass + ds.mass_lost
    np.testing.assert_allclose(total, 1.0, rtol=1e-13)
    assert ds.attrs["mass_left_grid"] == 0
    assert ds.attrs["min_concentration"] > -1e-12


def test_uniform_fragmentation_reaches_its_detailed_balance_steady_state():
    """Constant kernel c with uniform binary break-up at rate lam (k - 1) has the steady
    state n_k = A z^k, A = 2 lam / c, z / (1 - z)^2 = M / A (detailed balance)."""
    c, lam, M, Kb = 1.0, 0.05, 1.0, 160
    x = np.arange(1, Kb + 1, dtype=float)
    B = fragments.daughter_matrix(Kb, "uniform")
    ds = sm.integrate(_mono(Kb, M), sm.ConstantKernel(c), rate=lam * (x - 1), daughters=B,
                      t_eval=[300.0], rtol=1e-10, atol=1e-20)
    A = 2 * lam / c
    q = M / A            # z / (1 - z)^2 = q
    z = ((2 * q + 1) - np.sqrt(4 * q + 1)) / (2 * q)
    ref = A * z ** x[:64]
    np.testing.assert_allclose(ds.concentration.values[0, :64], ref, rtol=1e-6)


def test_runaway_growth_is_reported_as_mass_leaving_the_grid():
    """The product kernel gels at t = 1/(b M); weak break-up (rate 1e-3 (k - 1)) cannot stop
    it, and past gelation the mass goes to 'infinite' sizes. The truncated grid must say so
    (and keep the books), not return a wrong answer."""
    t = [0.5, 2.0]
    x = np.arange(1, K + 1, dtype=float)
    weak = dict(rate=1e-3 * (x - 1), daughters=fragments.daughter_matrix(K, "uniform"))
    with pytest.warns(RuntimeWarning, match="left the grid"):
        ds = sm.integrate(_mono(K), sm.ProductKernel(1.0), t_eval=t, rtol=1e-8, atol=1e-14,
                          **weak)
    assert ds.attrs["mass_left_grid"] == 1
    assert ds.mass_lost.values[-1] > 0.3
    np.testing.assert_allclose(ds.total_mass + ds.mass_lost, 1.0, rtol=1e-12)
    with pytest.raises(sm.GridOverflowError):
        sm.integrate(_mono(K), sm.ProductKernel(1.0), t_eval=t, rtol=1e-8, atol=1e-14,
                     strict=True, **weak)


@pytest.mark.slow   # 42 s; the sectional steady state's convergence is in test_slow.py too
def test_sectional_grid_converges_to_discrete():
    """A shear-like kernel (i^1/2 + j^1/2)^3: the number of aggregates on geometric grids
    approaches the discrete solution as the ratio goes to 1."""
    Kd = 400
    kernel = lambda i, j: 1e-3 * (np.sqrt(i) + np.sqrt(j)) ** 3  # noqa: E731
    t = [6.0]
    ref = sm.integrate(_mono(Kd), kernel, t_eval=t, rtol=1e-9, atol=1e-18)
    N_ref = float(ref.total_number[0])
    errs = []
    for ratio in (1.6, 1.3, 1.12):
        g = sectional_grid(Kd, ratio, 4)
        ds = sm.integrate(g.spread([1.0], [1.0]), kernel, t_eval=t, rtol=1e-9, atol=1e-18,
                          grid=g)
        np.testing.assert_allclose(ds.total_mass + ds.mass_lost, 1.0, rtol=1e-12)
        errs.append(abs(float(ds.total_number[0]) - N_ref) / N_ref)
    assert errs[0] > errs[1] > errs[2]
    assert errs[2] < 0.02


def test_sectional_grid_with_discrete_pivots_is_the_discrete_grid():
    g = sectional_grid(48, 1.1, 48)
    assert g.K == 48 and g.is_discrete
    assert np.array_equal(g.x, discrete_grid(48).x)


def test_bad_inputs_are_refused():
    with pytest.raises(ValueError, match="both rate and daughters"):
        sm.integrate(_mono(4), None, rate=np.ones(4), t_eval=[1.0])
    with pytest.raises(ValueError, match="symmetric"):
        sm.integrate(_mono(3), np.triu(np.ones((3, 3))), t_eval=[1.0])
    with pytest.raises(ValueError, match="solver"):
        sm.integrate(_mono(3), sm.ConstantKernel(), t_eval=[1.0], solver="euler")
