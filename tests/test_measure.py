"""Measured kernels and break-up closures: synthetic tallies with known rates, and a real
pure-aggregation particle run against the ghost kernel."""

import math

import numpy as np
import pytest
import xarray as xr

from compare.analysis import measure
from compare.base import names
from compare.base.scene import Scene
from compare.physics import fragments

SCENE = Scene(name="synthetic")          # L = 4: V = 64
V = SCENE.flow.L ** 3


def synthetic_run(t_snap, N, collisions, *, breakups=None, breakup_fragments=None):
    """A particle-run Dataset with size snapshots N [snapshot, size] (exposure by the
    trapezoid rule on them) and the given tallies."""
    t_snap = np.asarray(t_snap, float)
    N = np.asarray(N, float)
    S = N.shape[1]
    w = np.zeros(t_snap.size)
    w[:-1] += np.diff(t_snap) / 2
    w[1:] += np.diff(t_snap) / 2
    zeros = np.zeros((S, S))
    data = {
        names.SIZE_SNAPSHOTS: ((names.SNAPSHOT_TIME, names.SIZE), N),
        names.EXPOSURE: (names.SIZE, w @ N),
        names.COLLISIONS: ((names.SIZE_I, names.SIZE_J), np.triu(collisions)),
        names.BREAKUPS: (names.SIZE, np.zeros(S) if breakups is None else breakups),
        names.BREAKUP_FRAGMENTS: ((names.SIZE_I, names.SIZE_J),
                                  zeros if breakup_fragments is None else breakup_fragments),
    }
    coords = {names.TIME: t_snap, names.SNAPSHOT_TIME: t_snap,
              names.SIZE: np.arange(1, S + 1), names.SIZE_I: np.arange(1, S + 1),
              names.SIZE_J: np.arange(1, S + 1)}
    return xr.Dataset(data, coords=coords, attrs={"pair_size_cap": S})


def pair_exposure_exact(N, T):
    """int N_i N_j dt (i != j), int N_i (N_i - 1) / 2 dt (i = j) for constant N."""
    X = np.outer(N, N) * T
    X[np.diag_indices(N.size)] = N * (N - 1) / 2 * T
    return X


def test_constant_populations_recover_a_known_kernel_with_either_exposure():
    rng = np.random.default_rng(1)
    S, T = 5, 50.0
    N0 = np.array([400.0, 150.0, 80.0, 40.0, 20.0])
    size = np.arange(1, S + 1)
    K_true = 1e-2 * (size[:, None] ** 0.5 + size[None, :] ** 0.5) ** 3
    C = rng.poisson(np.triu(K_true * pair_exposure_exact(N0, T) / V)).astype(float)
    for n_snap in (41, 5):             # snapshots, then the product of exposures
        t = np.linspace(0.0, T, n_snap)
        run = synthetic_run(t, np.tile(N0, (n_snap, 1)), C)
        mk = measure.measured_kernel([run], SCENE, max_size=S)
        assert mk.exposure_method == ("snapshots" if n_snap >= 20 else "product of exposures")
        np.testing.assert_allclose(mk.exposure, pair_exposure_exact(N0, T), rtol=1e-12)
        np.testing.assert_allclose(mk.K, mk.K.T)
        z = (mk.K - K_true) / (K_true / np.sqrt(mk.expected(K_true)))
        assert np.abs(z).max() < 4.0, z
        chi2 = float((z[np.triu_indices(S)] ** 2).sum())     # 15 dof: P(> 37.7) = 0.1 %
        assert chi2 < 37.7


def test_anticorrelated_populations_need_the_snapshots():
    """N1 = N e^-t, N2 = N (1 - e^-t) / 2: int N1 N2 dt differs from E1 E2 / T."""
    rng = np.random.default_rng(2)
    T, Ntot, K12 = 4.0, 2000.0, 0.5
    t = np.linspace(0.0, T, 801)
    N = np.stack([Ntot * np.exp(-t), Ntot * (1 - np.exp(-t)) / 2], 1)
    X12 = Ntot**2 / 2 * ((1 - np.exp(-T)) - (1 - np.exp(-2 * T)) / 2)
    C12 = float(rng.poisson(K12 * X12 / V))
    C = np.array([[0.0, C12], [0.0, 0.0]])
    mk = measure.measured_kernel([synthetic_run(t, N, C)], SCENE, max_size=2)
    assert mk.exposure_method == "snapshots"
    assert mk.exposure[0, 1] == pytest.approx(X12, rel=1e-5)
    assert abs(mk.K[0, 1] - K12) < 4 * mk.stderr[0, 1]
    coarse = synthetic_run(t[::100], N[::100], C)          # 9 snapshots: product method
    biased = measure.measured_kernel([coarse], SCENE, max_size=2)
    E = measure.pair_exposure(coarse, 2)[0]
    assert biased.exposure_method == "product of exposures"
    assert E[0, 1] / X12 > 1.2                          # the bias the docstring warns of
    assert biased.K[0, 1] < K12 - 4 * biased.stderr[0, 1]


def test_several_runs_pool_their_tallies_and_exposures():
    t = np.linspace(0.0, 10.0, 21)
    N = np.tile([100.0, 10.0], (21, 1))
    C = np.array([[30.0, 5.0], [0.0, 0.0]])
    one = measure.measured_kernel([synthetic_run(t, N, C)], SCENE, max_size=2)
    two = measure.measured_kernel([synthetic_run(t, N, C)] * 2, SCENE, max_size=2)
    np.testing.assert_allclose(two.K, one.K)
    np.testing.assert_allclose(two.collisions, 2 * one.collisions)
    np.testing.assert_allclose(two.stderr, one.stderr / math.sqrt(2))
    # sizes beyond the tallies: never exposed, NaN
    wide = measure.measured_kernel([synthetic_run(t, N, C)], SCENE, max_size=4)
    assert np.isnan(wide.K[3, 3]) and wide.K[0, 1] == one.K[0, 1]


def test_breakup_rates_and_fragment_matrix_from_known_laws():
    """Each parent n breaks at rate r_n into a uniform binary split."""
    rng = np.random.default_rng(3)
    S = 12
    size = np.arange(1, S + 1)
    rate_true = np.where(size >= 2, 0.02 * size**1.5, 0.0)
    E = np.full(S, 400.0)
    B = rng.poisson(rate_true * E)
    F = np.zeros((S, S))
    for n in range(2, S + 1):
        a1 = rng.integers(1, n, B[n - 1])
        np.add.at(F[n - 1], a1 - 1, 1)
        np.add.at(F[n - 1], n - a1 - 1, 1)
    t = np.linspace(0.0, 1.0, 21)
    run = synthetic_run(t, np.tile(E, (21, 1)), np.zeros((S, S)), breakups=B,
                        breakup_fragments=F)
    mb = measure.measured_breakup([run], max_size=S)
    ok = B > 0
    z = (mb.rate[ok] - rate_true[ok]) / np.sqrt(rate_true[ok] / E[ok])
    assert np.abs(z).max() < 4.0
    assert mb.rate[0] == 0.0
    # every column carries its parent's mass exactly, and two fragments
    np.testing.assert_allclose(size @ mb.daughters[:, 1:], size[1:], rtol=1e-12)
    np.testing.assert_allclose(mb.daughters[:, 1:].sum(0), 2.0, rtol=1e-12)
    b = fragments.daughter_matrix(S, "uniform")
    se = np.sqrt(np.maximum(b, 1e-12) / np.maximum(B, 1)[None, :])
    assert np.abs((mb.daughters - b)[:, 1:] / se[:, 1:]).max() < 5.0


def test_kernel_on_grid_carries_the_measured_level_onto_every_pair():
    """Tallies from a kernel 1.5 x theory: the grid kernel is 1.5 x theory where the classes
    are rich, and the pooled sparse classes keep their own (noisier) ratio."""
    rng = np.random.default_rng(4)
    S = 40
    size = np.arange(1, S + 1.0)
    theory = 1e-3 * (size[:, None] ** 0.5 + size[None, :] ** 0.5) ** 3
    N = 4e3 * size**-2.0
    X = pair_exposure_exact(N, 100.0)
    C = rng.poisson(np.triu(1.5 * theory * X / V)).astype(float)
    t = np.linspace(0.0, 100.0, 21)
    mk = measure.measured_kernel([synthetic_run(t, np.tile(N, (21, 1)), C)], SCENE,
                                 max_size=S)
    K, info = measure.kernel_on_grid(mk, theory)
    np.testing.assert_allclose(K, K.T)
    ratio = K / theory
    assert info["overall_ratio"] == pytest.approx(1.5, rel=0.02)
    assert np.abs(ratio[:4, :4] - 1.5).max() < 0.15        # rich classes: within 10 %
    assert info["class_pairs_measured"] >= 20
    pooled = measure.pooled_kernel(mk, {"theory": theory}, row=1)
    good = pooled.collisions > 100
    np.testing.assert_allclose(pooled.K[good] / pooled.theory["theory"][good], 1.5,
                               rtol=0.15)
    diag = measure.pooled_kernel(mk, {"theory": theory})
    assert np.all(np.diff(diag.size[np.isfinite(diag.size)]) > 0)


def test_breakup_on_grid_fills_unseen_sizes_with_pooled_rates_and_binary_splits():
    S = 30
    E = np.zeros(S)
    E[:20] = 100.0
    B = np.zeros(S)
    B[9:20] = [1, 2, 3, 6, 8, 10, 12, 20, 25, 30, 40]
    D = np.zeros((S, S))
    for n in range(10, 21):
        D[n // 2 - 1, n - 1] += 1
        D[n - n // 2 - 1, n - 1] += 1
    with np.errstate(divide="ignore", invalid="ignore"):
        rate = np.where(E > 0, B / E, 0.0)
    mb = measure.MeasuredBreakup(rate, np.sqrt(B) / np.maximum(E, 1), D, B, E)
    binary = fragments.daughter_matrix(S, "large_scale")
    r, Dg, info = measure.breakup_on_grid(mb, binary, min_events=5)
    edges = measure.size_classes(S)
    assert np.all(r[B >= 5] == rate[B >= 5])
    assert np.all(r[20:] > 0)                       # beyond the largest seen: extrapolated
    assert r[0] == 0.0
    filled = (B == 0) & (r > 0)
    np.testing.assert_allclose(Dg[:, filled], binary[:, filled])
    size = np.arange(1, S + 1)
    np.testing.assert_allclose((size @ Dg)[r > 0], size[r > 0], rtol=1e-12)
    assert edges[0] == 1 and edges[-1] == S + 1 and np.all(np.diff(edges) > 0)
    assert info["sizes_with_own_rate"] == int((B >= 5).sum())


# ------------------------------------------------------------------------ a real run
def _early_scene(T=0.5):
    return Scene(name="early").updated({
        "particles.N0": 20000, "particles.r1": 0.025, "run.dt": 0.02, "run.t_end": T,
        "run.output_interval": 0.02, "run.fragmentation": False})


def test_measured_kernel_of_primaries_matches_the_ghost_kernel_in_a_real_run():
    """K_11 from a pure-aggregation run over [0, 0.5] tau_f from separated primaries lies
    in the band of the particle engine's own test, 0.75 .. 1 + 3 sigma of the ghost kernel;
    from a uniform start the overlapping pairs merge in the first step and K_11 is far
    above it."""
    from smoluchowski_model.kernels import scene_kernel

    scene = _early_scene()
    ghost = scene_kernel("ghost", scene, np.arange(1.0, 3.0)).matrix
    runs = [measure.separated_start_run(scene, seed=s) for s in range(3)]
    # the early transient itself: the whole run's tallies
    mk = measure.measured_kernel(runs, scene, max_size=2, tallies="all")
    assert mk.exposure_method == "snapshots"
    ratio = [mk.collisions[0, 0] / mk.expected(ghost)[0, 0]
             for mk in (measure.measured_kernel([r], scene, max_size=2, tallies="all")
                        for r in runs)]
    r = mk.K[0, 0] / ghost[0, 0]
    sigma = max(float(np.std(ratio, ddof=1)) / math.sqrt(len(runs)),
                1.0 / math.sqrt(mk.collisions[0, 0]))
    assert mk.collisions[0, 0] > 500
    assert 0.75 <= r <= 1.0 + 3.0 * sigma, (r, sigma)

    import particle_model

    uniform = particle_model.run(scene, seed=0, snapshot_interval=0.02)
    K11 = measure.measured_kernel([uniform], scene, max_size=2, tallies="all").K[0, 0]
    assert K11 / ghost[0, 0] > 2.0


def test_kernel_on_grid_gives_no_kernel_to_pairs_never_exposed():
    """Contacts of a pair the snapshots never saw together (a fleeting aggregate) set no
    kernel: the pair's kernel is 0, and they count neither in its class nor in the pooled
    ratio of the sparse classes."""
    S = 8
    theory = np.ones((S, S))
    X = np.full((S, S), 100.0)
    X[6:, 6:] = 0.0                       # sizes 7 and 8 never seen together
    C = np.full((S, S), 3.0)
    C[6:, 6:] = 50.0
    mk = measure.MeasuredKernel(K=np.where(X > 0, C / np.where(X > 0, X, 1), np.nan),
                                stderr=np.zeros((S, S)), collisions=C, exposure=X,
                                exposure_method="snapshots", volume=1.0)
    K, info = measure.kernel_on_grid(mk, theory, edges=np.array([1, 2, 3, 5, 7, 9]),
                                     min_collisions=10)
    assert (K[6:, 6:] == 0).all()
    exposed = X > 0
    # every exposed pair: 3 contacts over an exposure of 100 at a kernel of 1
    np.testing.assert_allclose(K[exposed], 0.03, rtol=1e-12)
    assert info["collisions_of_unexposed_pairs"] == pytest.approx(C[~exposed].sum() / 2)
