"""Numerical stress tests of the mean-field (Smoluchowski) solver: every case ends with no
NaN or infinity, the mass books closed (mass on the grid + mass that left it = the initial
mass), concentrations non-negative to the absolute tolerance, and either a result checked
against something independent of the solver or a clear error / a reported runaway.

Cases:
1. Kernel magnitudes over 12 decades. (a) Time-scaling invariance: c K at t / c is K at t,
   for c = 1e-6, 1, 1e6 and the constant and additive kernels, against their closed forms
   (docs/numerics.md#analytic-checks). (b) The shear kernel (r_i + r_j)^3, d_f = 1.5, on a sectional
   grid to 1e7 (entries from 8 to 8e14) with break-up at rate 1e-9 (x - 1)^3: its steady
   state (mean size 3.6e4, mass up to 1e6) is checked with an independent NumPy assembly
   of the fixed-pivot equations.
2. Sizes to 1e7: the additive (Golovin) kernel on the same sectional grid to t = ln 100
   (mass-weighted mean size 1e4): the number N = e^(-t) and the mass, which the
   fixed-pivot scheme conserves exactly, to integrator accuracy; the second moment bounded
   below by its exact value; the exact distribution carried onto the pivots within a
   stated distance (slow: its convergence as the grid ratio goes to 1, to t = ln 316).
3. Runaway: the product kernel past gelation (t > 1/M) on a discrete and a sectional grid
   (warning, mass_left_grid, strict=True raises, the sol mass M(t) = 1/t of the
   Smoluchowski equation), and a scene without break-up (no steady state, books closed).
4. Scene sweeps through `solve`: d_f 1.2 - 2.9 and gamma 0.1 - 1000 one at a time from the
   quick scene (gamma 100 and 1000 slow: their closures take 7 and 18 s to build). Each
   point is steady, with alpha_inf equal to the direct `steady_state`, or flagged as a
   runaway.
5. Tolerances rtol 1e-3 to 1e-11 on the quick scene: books closed at every rtol, the error
   against the tightest run falls with rtol and stays below 10 rtol.
6. Extreme times and initial states: pure fragmentation from all mass at the top of the
   grid over 15 decades of time, against the matrix exponential; the zero state; negative,
   NaN and infinite concentrations refused.

Three solver faults these cases found are fixed and stay tested here: the integrator's
smallest step was absolute (fast kernels stopped; now relative to t), a loose rtol on case
1b settles on a spurious steady state held up by negative concentrations (now flagged when
they hold more than 1e-4 of the mass), and `steady_state` stagnates for a scene that is
almost all monomers (it now warns and marches in time).
"""

import math
import warnings

import numpy as np
import pytest
import scipy.linalg
from scipy import special

import smoluchowski_model as sm
from compare.base import names as nm
from compare.base.scene import load_scene
from compare.physics import fragments
from smoluchowski_model.closures import daughters_on_grid
from smoluchowski_model.grid import discrete_grid, sectional_grid

EPS = float(np.finfo(float).eps)

# the grid of cases 1b, 2 and 3: 89 pivots, sizes 1..16, then ratio 1.2 up to 1e7
BIG = dict(max_size=10**7, ratio=1.2, discrete_below=16)


def _mono(K, M=1.0):
    n0 = np.zeros(K)
    n0[0] = M
    return n0


def _top(K, M=1.0):
    n0 = np.zeros(K)
    n0[-1] = M
    return n0


def _check(ds, M0, *, mass_tol, atol):
    """No NaN or infinity, books closed to mass_tol (relative) at every output time,
    concentrations non-negative to atol. Returns the largest relative book error."""
    for name in (nm.CONCENTRATION, nm.TOTAL_MASS, nm.TOTAL_NUMBER, nm.MASS_LOST):
        assert np.isfinite(ds[name].values).all(), name
    books = np.abs(ds[nm.TOTAL_MASS].values + ds[nm.MASS_LOST].values - M0) / M0
    assert books.max() <= mass_tol
    assert ds.attrs["mass_error"] <= mass_tol
    assert ds[nm.CONCENTRATION].values.min() >= -atol
    return float(books.max())


def _check_scene(ds, scene, *, mass_tol=1e-12):
    """The same for a `solve` Dataset (per l_f^3; the steady distribution per box)."""
    M0 = scene.particles.N0 / scene.flow.L**3
    atol = scene.meanfield.atol
    for name in (nm.MEAN_SIZE, nm.TOTAL_MASS, nm.TOTAL_NUMBER, nm.MASS_LOST,
                 nm.SIZE_SNAPSHOTS, nm.STEADY_DISTRIBUTION, nm.N_AGGREGATES):
        assert np.isfinite(ds[name].values).all(), name
    books = np.abs(ds[nm.TOTAL_MASS].values + ds[nm.MASS_LOST].values - M0) / M0
    assert books.max() <= mass_tol
    assert ds.attrs["mass_error"] <= mass_tol
    V = scene.flow.L**3
    assert ds[nm.SIZE_SNAPSHOTS].values.min() / V >= -atol
    assert ds[nm.STEADY_DISTRIBUTION].values.min() / V >= -atol
    return float(books.max())


def _runtime_warnings(record):
    return [str(w.message) for w in record if issubclass(w.category, RuntimeWarning)]


# =============================================================================== case 1a
# c K at t / c is K at t: the same closed form for every c. rtol 1e-10, atol 1e-16 as in
# tests/smoluchowski_model/test_integrate.py, whose closed-form tolerance (2e-6 on the
# entries above 1e-8 M) is kept here.

SCALE_CASES = {
    "constant": (sm.ConstantKernel, [0.25, 1.0, 2.0, 4.0], 0.5),
    "additive": (sm.AdditiveKernel, [0.05, 0.2, 0.4, 0.6], 1.0),
}
K1A = 64


def _scaled_run(name, c):
    """(Dataset, RuntimeWarnings) of kernel c K from t = 0 to times / c."""
    kernel, times, M = SCALE_CASES[name]
    t = np.asarray(times) / c
    with warnings.catch_warnings(record=True) as record:
        warnings.simplefilter("always")
        ds = sm.integrate(_mono(K1A, M), kernel(c), t_eval=t, rtol=1e-10, atol=1e-16)
    return ds, _runtime_warnings(record)


@pytest.fixture(scope="module")
def unscaled():
    return {name: _scaled_run(name, 1.0)[0] for name in SCALE_CASES}


@pytest.mark.parametrize("c", [1e-6, 1.0, 1e6])
@pytest.mark.parametrize("name", list(SCALE_CASES))
def test_time_scaling_invariance_over_12_decades(name, c, unscaled):
    kernel, times, M = SCALE_CASES[name]
    ds, warned = _scaled_run(name, c)
    _check(ds, M, mass_tol=1e-12, atol=1e-16)          # measured <= 1.4e-15
    if name == "constant":
        assert not warned
    else:
        # the additive tail reaches past size 64 by t = 0.6: 2.8e-8 of the mass, reported
        assert len(warned) == 1 and "left the grid" in warned[0]
        assert 0 < ds.attrs["mass_lost"] < 1e-7
    np.testing.assert_allclose(ds[nm.TIME].values * c, times, rtol=1e-15)
    ref = kernel(1.0).solution(times, np.arange(1, K1A + 1), M)
    n = ds[nm.CONCENTRATION].values
    big = ref > 1e-8 * M
    assert (np.abs(n - ref)[big] / ref[big]).max() < 2e-6
    # invariance itself: both runs are within 4e-8 of the closed form (measured), so they
    # agree to 1e-7
    base = unscaled[name][nm.CONCENTRATION].values
    assert (np.abs(n - base)[big] / base[big]).max() < 1e-7


# =============================================================================== case 1b

LAM, P_FRAG = 1e-9, 3.0          # break-up rate 1e-9 (x - 1)^3: 1e-9 at x = 2, 1e12 at 1e7
T1B = [0.01, 0.03, 0.05, 0.1, 0.3, 1.0]


def _shear_kernel(x, df=1.5):
    r = x ** (1.0 / df)
    return (r[:, None] + r[None, :]) ** 3


def fixed_pivot_rhs(x, kmat, rate, daughters, n):
    """dn/dt of the fixed-pivot sectional equations (Kumar & Ramkrishna 1996), written out
    here independently of `smoluchowski_model.operators`, and the gross rate (the sum of
    the absolute values of its four terms) of every pivot."""
    K = x.size
    i, j = np.triu_indices(K)
    v = x[i] + x[j]
    keep = v <= x[-1]
    i, j, v = i[keep], j[keep], v[keep]
    lo = np.searchsorted(x, v, side="right") - 1
    last = lo >= K - 1
    hi = np.minimum(lo + 1, K - 1)
    w_hi = np.where(last, 0.0, (v - x[lo]) / np.where(last, 1.0, x[hi] - x[lo]))
    pair = np.where(i == j, 0.5, 1.0) * kmat[i, j] * n[i] * n[j]
    gain = np.zeros(K)
    np.add.at(gain, lo, (1.0 - w_hi) * pair)
    np.add.at(gain, hi, w_hi * pair)
    loss = n * (kmat @ n)
    born = daughters @ (rate * n)
    broken = rate * n
    return gain - loss + born - broken, gain + loss + born + broken


@pytest.fixture(scope="module")
def shear_case():
    g = sectional_grid(**BIG)
    x = g.x
    kmat = _shear_kernel(x)
    rate = LAM * (x - 1.0) ** P_FRAG
    B = daughters_on_grid(g, {"rule": "large_scale"})
    ds = sm.integrate(_mono(g.K), kmat, rate=rate, daughters=B, t_eval=T1B, rtol=1e-8,
                      atol=1e-14, grid=g)
    return dict(grid=g, x=x, kmat=kmat, rate=rate, B=B, ds=ds)


def test_shear_kernel_spanning_1e14_reaches_a_true_steady_state(shear_case):
    """Kernel entries from 8 to 8e14 on the grid, and the steady state fills it: sizes up to
    ~1e6 hold mass, where the kernel is ~1e12. The state at t = 1 is a steady state of the
    fixed-pivot equations assembled independently here, to round-off."""
    x, kmat, ds = shear_case["x"], shear_case["kmat"], shear_case["ds"]
    rate, B = shear_case["rate"], shear_case["B"]
    assert kmat.min() == pytest.approx(8.0) and kmat.max() / kmat.min() > 1e14 * (1 - 1e-12)
    n = ds[nm.CONCENTRATION].values
    # the gross rate of mass moved between sizes at the steady state, per unit mass
    _, gross = fixed_pivot_rhs(x, kmat, rate, B, n[-1])
    turnover = float(x @ gross)
    # books: each unit of mass moved between sizes carries a round-off of ~eps, so the
    # books drift by at most ~eps x (mass moved over the run) ~ eps x turnover x t_end. Not
    # eps x turnover x t at each output: the gelation front (between t = 0.05 and 0.1, not
    # resolved by these outputs) moves mass faster than the steady state and takes most of
    # the drift there. Measured at t = 0.1 / 1: 1.0e-11 / 4.9e-11 with XLA's multi-threaded
    # Eigen, 1.9e-10 / 2.0e-10 with one thread (the sums in another order), against 4.8e-10.
    books = np.abs(ds[nm.TOTAL_MASS].values + ds[nm.MASS_LOST].values - 1.0)
    assert books.max() <= EPS * turnover * T1B[-1]
    assert np.isfinite(n).all() and np.isfinite(ds[nm.MASS_LOST].values).all()
    assert ds.attrs["mass_left_grid"] == 0
    # at the steady state (t >= 0.1) non-negative to atol; in the gelation front (t = 0.05)
    # the undershoot (measured -5.9e-12 = 590 atol, at x = 4e4) stays below the global
    # error level rtol x max n
    steady = np.asarray(T1B) >= 0.1
    assert n[steady].min() >= -1e-14
    assert n[~steady].min() >= -1e-8 * n[~steady].max()
    # a true steady state of the independently assembled equations (measured 5e-16) ...
    f, gross = fixed_pivot_rhs(x, kmat, rate, B, n[-1])
    held = gross > 0
    assert np.max(np.abs(f[held]) / gross[held]) < 1e-10
    # ... reached by t = 0.3 (the large sizes relax in ~1e-6)
    mass_there = n[-1] * x > 1e-12
    np.testing.assert_allclose(n[-2][mass_there], n[-1][mass_there], rtol=1e-6)
    # ... and the stress is real: sizes holding 1e-6 of the mass meet kernel values > 1e12
    held = n[-1] * x > 1e-6
    assert np.diag(kmat)[held].max() > 1e12
    assert ds[nm.MEAN_SIZE].values[-1] > 1e4


def test_loose_tolerance_on_the_wide_kernel_is_wrong_and_flagged(shear_case):
    g = shear_case["grid"]
    with warnings.catch_warnings(record=True) as record:
        warnings.simplefilter("always")
        ds = sm.integrate(_mono(g.K), shear_case["kmat"], rate=shear_case["rate"],
                          daughters=shear_case["B"], t_eval=T1B, rtol=1e-5, atol=1e-14,
                          grid=g)
    assert np.isfinite(ds[nm.CONCENTRATION].values).all()
    assert ds.attrs["mass_error"] < 1e-8       # measured 1.5e-11 (5e-9 with one output)
    # at rtol = 1e-5 the gelation front is stepped over with negative concentrations
    # (-0.7 % of the mass at x >= 2.8e4) whose huge kernel values cancel the loss of
    # monomers: a spurious steady state (mean size 1.956 instead of 3.6e4) ...
    n = ds[nm.CONCENTRATION].values
    negative = float(np.max(-(np.minimum(n, 0.0) @ g.x)))      # of the mass M = 1
    tight = float(shear_case["ds"][nm.MEAN_SIZE].values[-1])
    off = abs(float(ds[nm.MEAN_SIZE].values[-1]) / tight - 1.0)
    assert off > 0.5 and negative > 1e-3
    # ... that must be flagged, by the warning that names its cause (negative concentrations
    # beyond 1e-4 of the mass) and no other
    warned = _runtime_warnings(record)
    assert len(warned) == 1 and "negative concentrations" in warned[0], warned


# ================================================================================ case 2
# Golovin K = i + j from n(0) = delta_k1 (M = 1). The fixed-pivot scheme conserves number
# and mass in every merger and evaluates K at the pivots, where i + j is exact, so its
# number equation is exactly dN/dt = -M N: N = e^(-t). Its second moment obeys
# dM2/dt = 2 M M2 + sum K n n (v - x_lo)(x_hi - v) >= 2 M M2, so M2 >= e^(2t) (exact).

T2 = [1.0, math.log(10.0), math.log(30.0), math.log(100.0)]


def golovin_on_pivots(x, t, chunk=10**6):
    """The exact Golovin n_k(t), k = 1..x[-1], carried onto the pivots x with the
    fixed-pivot weights (number and mass of every size kept), written out here."""
    T = -math.expm1(-t)
    K = x.size
    out = np.zeros(K)
    for start in range(1, int(x[-1]) + 1, chunk):
        k = np.arange(start, min(start + chunk, int(x[-1]) + 1), dtype=float)
        logn = math.log1p(-T) + (k - 1.0) * np.log(k * T) - k * T - special.gammaln(k + 1.0)
        nk = np.exp(logn)
        lo = np.searchsorted(x, k, side="right") - 1
        last = lo >= K - 1
        hi = np.minimum(lo + 1, K - 1)
        w_hi = np.where(last, 0.0, (k - x[lo]) / np.where(last, 1.0, x[hi] - x[lo]))
        np.add.at(out, lo, (1.0 - w_hi) * nk)
        np.add.at(out, hi, w_hi * nk)
    return out


def _golovin(ratio, discrete_below, times):
    g = sectional_grid(10**7, ratio, discrete_below)
    with warnings.catch_warnings(record=True) as record:
        warnings.simplefilter("always")
        ds = sm.integrate(_mono(g.K), sm.AdditiveKernel(1.0), t_eval=times, rtol=1e-10,
                          atol=1e-16, grid=g)
    return g, ds, _runtime_warnings(record)


@pytest.fixture(scope="module")
def golovin():
    return _golovin(BIG["ratio"], BIG["discrete_below"], T2)


def _mass_distance(g, ds, k, t):
    """Fraction of the mass put at the wrong pivots: sum_k x_k |n_k - exact_k| / M."""
    exact = golovin_on_pivots(g.x, t)
    return float(np.sum(g.x * np.abs(ds[nm.CONCENTRATION].values[k] - exact)))


def test_golovin_to_1e7_keeps_number_and_mass_exactly(golovin):
    g, ds, warned = golovin
    assert not warned
    _check(ds, 1.0, mass_tol=1e-12, atol=1e-16)          # measured 4e-15
    t = np.asarray(T2)
    N = ds[nm.TOTAL_NUMBER].values
    # integrator error only: rtol 1e-10 (measured <= 1.1e-11)
    np.testing.assert_allclose(N, np.exp(-t), rtol=1e-8)
    assert ds[nm.MASS_LOST].values[-1] < 1e-16 * g.max_size
    x = g.x
    n = ds[nm.CONCENTRATION].values
    M2 = n @ x**2
    # exact lower bound; the excess (measured 1.0 %, 10 %, 22 %, 36 % at t = 1, ln 10,
    # ln 30, ln 100) is the scheme's spreading
    assert np.all(M2 >= np.exp(2 * t) * (1 - 1e-8))
    # the mass-weighted mean reaches 1e4 (1.36e4 on this grid)
    assert M2[-1] / (n[-1] @ x) > 1e4


def test_golovin_distribution_on_the_sections(golovin):
    """The exact distribution carried onto the pivots: at ratio 1.2 the fixed-pivot scheme
    over-predicts the tail (its known weakness for the additive kernel); the stated
    tolerance is 15 % of the mass misplaced by t = ln 100 (measured 0.96 %, 4.0 %, 6.8 %,
    10.6 % at t = 1, ln 10, ln 30, ln 100), growing with t."""
    g, ds, _ = golovin
    d = [_mass_distance(g, ds, k, t) for k, t in enumerate(T2)]
    assert d[0] < d[1] < d[2] < d[3] < 0.15


@pytest.mark.slow
def test_golovin_distribution_converges_as_the_ratio_goes_to_one():
    """Halving (ratio - 1) cuts the misplaced mass and the second-moment excess at least by
    1.8 (first order with 10 % slack; measured 2.9 and 2.4, 3.5 and 3.1 at t = ln 100), up
    to t = ln 316 (mass-weighted mean 1e5)."""
    times = [math.log(100.0), 0.5 * math.log(1e5)]
    dist, excess = [], []
    for ratio in (1.2, 1.1, 1.05):
        g, ds, warned = _golovin(ratio, 16 if ratio == 1.2 else 32, times)
        M0 = 1.0
        books = np.abs(ds[nm.TOTAL_MASS].values + ds[nm.MASS_LOST].values - M0)
        assert np.isfinite(ds[nm.CONCENTRATION].values).all() and books.max() < 1e-12
        n = ds[nm.CONCENTRATION].values
        dist.append(_mass_distance(g, ds, 0, times[0]))
        excess.append(float(n[0] @ g.x**2) / (100.0**2) - 1.0)
        if ratio < 1.2:
            # the finer grids keep the mass to t = ln 316 (ratio 1.2 over-predicts the tail
            # so much that 8e-7 of the mass leaves the grid)
            assert not warned
            np.testing.assert_allclose(ds[nm.TOTAL_NUMBER].values, np.exp(-np.asarray(times)),
                                       rtol=1e-8)
            assert _mass_distance(g, ds, 1, times[1]) < 0.1
    assert dist[0] / dist[1] > 1.8 and dist[1] / dist[2] > 1.8
    assert excess[0] / excess[1] > 1.8 and excess[1] / excess[2] > 1.8


# ================================================================================ case 3
# K = i j from n(0) = delta_k1 (M = 1) gels at t = 1. Before, N = 1 - t/2 exactly (each
# merger removes one aggregate, dN/dt = -M^2/2 on any grid where no pair leaves). After,
# the truncated grid removes what grows past its end, and the removed mass never returns:
# that is the Smoluchowski equation (loss against the sol only), whose sol mass is
# M(t) = 1/t for t >= 1 (along the characteristics of the mass generating function,
# ln M - M t + int_0^t M = 0, whose post-gel branch is M = 1/t) and N(t) = 1/(2t).

T3 = [0.5, 0.9, 2.0, 10.0]


def _product_exact(t, k):
    """n_k(t) = k^(k-3) t^(k-1) e^(-k t) / (k-1)! before gelation (t < 1)."""
    k = np.asarray(k, dtype=float)
    return np.exp((k - 3) * np.log(k) + (k - 1) * math.log(t) - k * t - special.gammaln(k))


@pytest.mark.parametrize("grid", [discrete_grid(64), sectional_grid(**BIG)],
                         ids=["discrete-64", "sectional-1e7"])
def test_product_kernel_past_gelation_reports_mass_leaving_the_grid(grid):
    n0 = _mono(grid.K)
    with pytest.warns(RuntimeWarning, match="left the grid"):
        ds = sm.integrate(n0, sm.ProductKernel(1.0), t_eval=T3, rtol=1e-10, atol=1e-16,
                          grid=grid)
    _check(ds, 1.0, mass_tol=1e-12, atol=1e-16)     # measured <= 2.6e-15
    a = ds.attrs
    assert a["mass_left_grid"] == 1 and a["mass_lost"] > 0.8
    M = ds[nm.TOTAL_MASS].values
    t = np.asarray(T3)
    # sol mass 1/t past gelation: the truncation at the grid's end costs 2.4e-4 (K = 64)
    # and 1.1e-4 (1e7) at t = 2, measured
    np.testing.assert_allclose(M[2:], 1.0 / t[2:], rtol=1e-3)
    n = ds[nm.CONCENTRATION].values
    if grid.is_discrete:
        ref = _product_exact(0.5, grid.x)
        big = ref > 1e-8
        assert (np.abs(n[0] - ref)[big] / ref[big]).max() < 2e-6     # measured 7.7e-8
    else:
        assert ds[nm.MASS_LOST].values[1] < 1e-20
        N = ds[nm.TOTAL_NUMBER].values
        np.testing.assert_allclose(N[:2], 1.0 - t[:2] / 2, rtol=1e-8)
        np.testing.assert_allclose(N[2:], 1.0 / (2 * t[2:]), rtol=1e-3)   # measured 2.4e-5
    with pytest.raises(sm.GridOverflowError, match="left the grid"):
        sm.integrate(n0, sm.ProductKernel(1.0), t_eval=T3, rtol=1e-10, atol=1e-16,
                     grid=grid, strict=True)


def test_scene_without_breakup_runs_away_with_the_books_closed():
    scene = load_scene("quick").updated({"run.fragmentation": False, "run.t_end": 20.0})
    with warnings.catch_warnings(record=True) as record:
        warnings.simplefilter("always")
        ds = sm.solve(scene, snapshots=2)
    msgs = _runtime_warnings(record)
    assert any("left the grid" in m for m in msgs)
    assert any("no steady state" in m for m in msgs)
    a = ds.attrs
    assert a["steady"] == 0 and math.isnan(a["alpha_inf"]) and math.isnan(a["tau_inf"])
    assert math.isnan(a["steady_time"]) and a["final_time"] == pytest.approx(2000.0)
    M0 = scene.particles.N0 / scene.flow.L**3
    assert a["mass_left_grid"] == 1 and a["mass_lost"] > 0.99 * M0    # measured 99.9 %
    _check_scene(ds, scene)                                          # measured 2.2e-15
    assert ds[nm.MASS_LOST].values[-1] > 0.1 * M0                    # already by t_end


# ================================================================================ case 4

# The quick scene keeps its own grid end, max_size = 1000. Whether a point has a steady state
# on it follows from Eq. 17 and the law of S: the largest size stable at the 5 % quantile
# of S (half of `auto_max_size`) is 32 at d_f 1.2 and 1.5 and gamma 0.1 and 1, 596 at
# d_f 2 (the scene's own), 9318 at gamma 10 and beyond the grid's end by far at d_f 2.5,
# 2.9 and gamma 100, 1000. Steady on the grid below its end, a reported runaway beyond.
STEADY, RUNAWAY = "steady", "runaway"
SWEEP = ([("aggregates.df", v, STEADY) for v in (1.2, 1.5, 2.0)]
         + [("aggregates.df", v, RUNAWAY) for v in (2.5, 2.9)]
         + [("aggregates.gamma", v, STEADY) for v in (0.1, 1.0)]
         + [("aggregates.gamma", 10.0, RUNAWAY)]
         + [pytest.param("aggregates.gamma", v, RUNAWAY, marks=pytest.mark.slow)
            for v in (100.0, 1000.0)])
# steady points reach their steady state by t = 2084 (d_f = 1.5: its slowest sizes hold
# ~1e-9 of the mass); a runaway has lost most of its mass long before 10 t_end
STEADY_LIMIT = 5000.0


@pytest.fixture(scope="module")
def sweep():
    cache = {}

    def run(key, value):
        if (key, value) not in cache:
            scene = load_scene("quick").updated({key: value})
            with warnings.catch_warnings(record=True) as record:
                warnings.simplefilter("always")
                ds = sm.solve(scene, snapshots=2, steady_limit=STEADY_LIMIT)
            cache[key, value] = scene, ds, _runtime_warnings(record)
        return cache[key, value]

    return run


@pytest.mark.parametrize("key, value, expected", SWEEP)
def test_sweep_point_is_steady_or_a_reported_runaway(sweep, key, value, expected):
    scene, ds, warned = sweep(key, value)
    from smoluchowski_model.grid import auto_max_size

    # the expectation above, from the physics (not from this solve)
    assert (auto_max_size(scene) // 2 < scene.meanfield.max_size) == (expected == STEADY)
    _check_scene(ds, scene)                  # measured <= 7e-14
    a = ds.attrs
    assert a["min_concentration"] > -1e-12
    x = ds[nm.SIZE].values.astype(float)
    if expected == STEADY:
        assert a["steady"] == 1
        alpha = a["alpha_inf"]
        assert np.isfinite(alpha) and alpha >= 1.0 and np.isfinite(a["tau_inf"])
        assert a["mass_left_grid"] == 0 and not warned
        sd = ds[nm.STEADY_DISTRIBUTION].values
        assert float(sd @ x / sd.sum()) == pytest.approx(alpha, rel=1e-12)
        assert float(sd.sum()) == pytest.approx(scene.particles.N0 / alpha, rel=1e-10)
        assert a["final_mean_size"] == alpha
    else:
        assert a["steady"] == 0
        assert math.isnan(a["alpha_inf"]) and math.isnan(a["tau_inf"])
        assert a["mass_left_grid"] == 1
        assert any("left the grid" in m for m in warned)
        assert any("no steady state" in m for m in warned)
        M0 = scene.particles.N0 / scene.flow.L**3
        assert a["mass_lost"] > 0.5 * M0     # measured 84 % to 99.9 %
        assert np.isfinite(a["final_mean_size"])


# pseudo-transient continuation stagnates when almost everything is a monomer (gamma = 0.1,
# alpha_inf = 1 + 1e-7): the scaled residual stays at ~3e7, so switched evolution relaxation
# never grows the pseudo step (n_2 reaches 2.6e-7 after 1000 iterations against ~2.8e-5 at
# the steady state); steady_state then says so and marches in time instead
STAGNATES = {("aggregates.gamma", 0.1)}


@pytest.mark.parametrize("key, value", [
    ("aggregates.df", 1.2), ("aggregates.df", 1.5), ("aggregates.df", 2.0),
    ("aggregates.gamma", 0.1), ("aggregates.gamma", 1.0)])
def test_steady_sweep_points_equal_the_direct_steady_state(sweep, key, value):
    """Time integration to the steady state and the direct (Newton) solve, both at the
    scene's rtol 1e-8: alpha_inf agrees to 1e-6 (measured <= 3e-10). Where the direct
    solve stagnates, steady_state warns and returns the time-marched steady state."""
    scene, ds, _ = sweep(key, value)
    assert ds.attrs["steady"] == 1
    with warnings.catch_warnings(record=True) as record:
        warnings.simplefilter("always")
        ss = sm.steady_state(scene)
    assert ss.attrs["steady"] == 1
    fell_back = any("did not converge" in m for m in _runtime_warnings(record))
    assert fell_back == ((key, value) in STAGNATES)
    if fell_back:
        assert ss.attrs["method"].startswith("time integration")
        # the time-marched stop criterion: rms(dn/dt) t <= atol + rtol rms(n)
        n = ss[nm.STEADY_CONCENTRATION].values
        mf = scene.meanfield
        bound = (mf.atol + mf.rtol * np.sqrt(np.mean(n**2))) / ds.attrs["steady_time"]
        assert ss.attrs["residual"] <= bound
    else:
        assert ss.attrs["method"].startswith("pseudo") and ss.attrs["residual"] < 1e-10
    assert ss.attrs["alpha_inf"] == pytest.approx(ds.attrs["alpha_inf"], rel=1e-6)
    np.testing.assert_allclose(ss[nm.STEADY_DISTRIBUTION], ds[nm.STEADY_DISTRIBUTION],
                               rtol=1e-5, atol=1e-9 * scene.particles.N0)


# ================================================================================ case 5

RTOLS = [1e-3, 1e-5, 1e-7, 1e-9, 1e-11]


@pytest.fixture(scope="module")
def tolerance_runs():
    base = load_scene("quick")
    out = {}
    for rtol in RTOLS:
        scene = base.updated({"meanfield.rtol": rtol})
        out[rtol] = scene, sm.solve(scene, snapshots=2, steady_limit=STEADY_LIMIT)
    return out


def test_books_are_closed_to_round_off_at_every_rtol(tolerance_runs):
    """c . J = 0 keeps every Newton correction on the mass hyperplane, whatever the
    tolerance, so the books move only by the round-off of each step's update: a few eps
    (the predictor sums up to six differences, the corrector adds one), bound 4 eps per
    step (1e-12 at 1258 steps; measured 1.6e-14 at 181 steps to 3.8e-14 at 1258)."""
    for scene, ds in tolerance_runs.values():
        assert ds.attrs["steady"] == 1
        books = _check_scene(ds, scene, mass_tol=4 * ds.attrs["n_steps"] * EPS)
        assert books <= 1e-12


def test_error_falls_with_rtol(tolerance_runs):
    """<a>(t) on the output grid against the rtol = 1e-11 run: measured 7.6e-5, 2.1e-6,
    3.8e-8, 1.4e-9 (0.08 to 1.4 rtol; 1.4 at 1e-9 includes the reference's own error)."""
    ref = tolerance_runs[RTOLS[-1]][1][nm.MEAN_SIZE].values
    errs = []
    for rtol in RTOLS[:-1]:
        y = tolerance_runs[rtol][1][nm.MEAN_SIZE].values
        errs.append(float(np.max(np.abs(y / ref - 1.0))))
        assert errs[-1] < 10 * rtol
    assert all(a > 10 * b for a, b in zip(errs[:-1], errs[1:]))


def test_alpha_inf_at_every_rtol_equals_the_direct_steady_state(tolerance_runs):
    """Measured 1.4e-5 at rtol 1e-3, 7e-8 at 1e-5, below 5e-11 from 1e-7."""
    ss = sm.steady_state(load_scene("quick"))
    for rtol, (_, ds) in tolerance_runs.items():
        assert ds.attrs["alpha_inf"] == pytest.approx(ss.attrs["alpha_inf"],
                                                      rel=max(10 * rtol, 1e-8))


# ================================================================================ case 6

T6 = np.concatenate([[0.0], np.logspace(-9, 6, 16)])


@pytest.mark.parametrize("grid", [discrete_grid(64), sectional_grid(**BIG)],
                         ids=["discrete-64", "sectional-1e7"])
def test_pure_fragmentation_from_the_top_over_15_decades(grid):
    """All mass at the largest size, break-up only (rate (x - 1)^1.5 / 2 on 1..64, x^(1/3)
    - 1 up to 1e7; the paper's large-scale split law). The linear system's exact solution
    is the matrix exponential of F = B diag(rate) - diag(rate); by t = 1e6 everything is a
    monomer, so N goes from 1 to M."""
    x = grid.x
    if grid.is_discrete:
        rate = 0.5 * (x - 1.0) ** 1.5
        B = fragments.daughter_matrix(grid.K, "large_scale")
    else:
        rate = x ** (1.0 / 3.0) - 1.0
        B = daughters_on_grid(grid, {"rule": "large_scale"})
    n0 = _top(grid.K)
    M0 = float(x[-1])
    ds = sm.integrate(n0, None, rate=rate, daughters=B, t_eval=T6, rtol=1e-10, atol=1e-16,
                      grid=grid)
    _check(ds, M0, mass_tol=1e-12, atol=1e-16)      # measured <= 1e-14
    F = B * rate[None, :] - np.diag(rate)
    ref = np.array([scipy.linalg.expm(F * t) @ n0 for t in T6])
    n = ds[nm.CONCENTRATION].values
    # 100 rtol, relative to the largest concentration at each time (measured 1.1e-9 on
    # 1..64, 4.2e-10 on the sectional grid)
    scale = ref.max(1, keepdims=True)
    assert np.max(np.abs(n - ref) / scale) < 1e-8
    N = ds[nm.TOTAL_NUMBER].values
    assert N[0] == 1.0
    assert np.all(np.diff(N) >= -1e-10 * N[1:])
    assert N[-1] == pytest.approx(M0, rel=1e-10)
    assert n[-1, 0] == pytest.approx(M0, rel=1e-10)


@pytest.mark.parametrize("kernel", [None, sm.ConstantKernel(1.0)], ids=["none", "constant"])
def test_zero_initial_state_stays_zero(kernel):
    """Accepted: the state stays exactly zero, the books are trivially closed, and the mean
    size of an empty population is NaN by design (number 0)."""
    K = 64
    x = np.arange(1, K + 1, dtype=float)
    ds = sm.integrate(np.zeros(K), kernel, rate=0.5 * (x - 1.0) ** 1.5,
                      daughters=fragments.daughter_matrix(K, "large_scale"), t_eval=T6)
    assert ds.attrs["status"] == "reached the end time"
    assert np.all(ds[nm.CONCENTRATION].values == 0.0)
    assert np.all(ds[nm.TOTAL_MASS].values == 0.0) and np.all(ds[nm.MASS_LOST].values == 0.0)
    assert ds.attrs["mass_error"] == 0.0 and ds.attrs["mass_left_grid"] == 0
    assert np.isnan(ds[nm.MEAN_SIZE].values).all()


@pytest.mark.parametrize("bad", [-1e-300, -1.0, np.nan, np.inf, -np.inf])
def test_bad_initial_states_are_refused(bad):
    n0 = _mono(8)
    n0[3] = bad
    with pytest.raises(ValueError, match="finite, non-negative"):
        sm.integrate(n0, sm.ConstantKernel(1.0), t_eval=[1.0])
