"""The measured closure past the tallies (`compare.analysis.measured_closure`): synthetic tallies
made from the theory closure's own rates, which the continuation must give back, and a mean field
with the theory kernel that ran away with the last class's rate held past the tallies."""

import warnings

import numpy as np
import pytest

from compare.analysis.measure import MeasuredBreakup, MeasuredKernel, breakup_on_grid
from compare.analysis.measured_closure import formations, measured_closure_on_grid, theory_breakup
from compare.base import names
from compare.base.scene import load_scene

S = 240


@pytest.fixture(scope="module")
def quick():
    return load_scene("quick").updated({"meanfield.grid": "discrete", "meanfield.max_size": S})


@pytest.fixture(scope="module")
def theory(quick):
    return theory_breakup(quick, S)


def tallies(theory, N, K, V, *, T=1000.0, factor=1.0, upto=S):
    """Tallies of a population N [S] held for a time T with kernel K [S, S]: collisions
    K N_i N_j T / V, and factor x the events the theory predicts for them (F3 on the
    exposure, F1 on every aggregate formed), with the theory's fragments; nothing of the
    sizes above `upto` (the runs never reached them). Returns (MeasuredBreakup,
    MeasuredKernel)."""
    C = K * np.outer(N, N) * T / V
    C[np.diag_indices(S)] = np.diag(K) * N * N / 2 * T / V
    mk = MeasuredKernel(K, K, C, np.outer(N, N) * T, "constant", V)
    F = formations(mk)
    E = N * T
    B3 = factor * theory.rate * E
    B1 = factor * theory.formation_break * F
    B = B3 + B1
    cascade = theory.formation - np.diag(np.diag(theory.formation))   # F1's pieces
    with np.errstate(invalid="ignore", divide="ignore"):
        D = np.where(B > 0, (theory.binary * B3 + cascade * factor * F) / B, 0.0)
    cut = np.arange(S) >= upto
    B, E, F = np.where(cut, 0.0, B), np.where(cut, 0.0, E), np.where(cut, 0.0, F)
    D[:, cut] = 0.0
    with np.errstate(invalid="ignore", divide="ignore"):
        rate = np.where(E > 0, B / np.where(E > 0, E, 1.0), 0.0)
    return MeasuredBreakup(rate, np.sqrt(B) / np.maximum(E, 1e-300), D, B, E), F


def test_formations_count_each_pair_once_at_its_sum():
    C = np.zeros((4, 4))
    C[0, 0] = 3.0                    # 1 + 1 -> 2
    C[0, 1] = C[1, 0] = 5.0          # 1 + 2 -> 3
    C[1, 1] = 7.0                    # 2 + 2 -> 4
    C[0, 2] = C[2, 0] = 11.0         # 1 + 3 -> 4
    C[1, 2] = C[2, 1] = 13.0         # 2 + 3 -> 5: off the grid
    mk = MeasuredKernel(C, C, C, C, "x", 1.0)
    np.testing.assert_array_equal(formations(mk), [0.0, 3.0, 5.0, 18.0])


def _population(quick):
    from smoluchowski_model.kernels import scene_kernel

    x = np.arange(1, S + 1.0)
    N = 2e4 * x ** -2.5
    return N, scene_kernel("ghost", quick, x).matrix, quick.flow.L ** 3


@pytest.mark.parametrize("factor", [2.0, 0.5])
def test_past_the_tallies_the_theory_closure_at_the_measured_ratio(quick, theory, factor):
    N, K, V = _population(quick)
    mb, F = tallies(theory, N, K, V, factor=factor, upto=30)
    rate, D, Phi, info = measured_closure_on_grid(mb, theory, F)
    top = info["theory_beyond_size"]
    assert 10 < top <= 30
    assert info["ratio_to_theory"] == pytest.approx(factor, rel=1e-9)
    np.testing.assert_allclose(rate[top:], factor * theory.rate[top:], rtol=1e-12)
    np.testing.assert_allclose(D[:, top:], theory.binary[:, top:], rtol=1e-12)
    # F1 at the same level in its integrated hazard: stable (1 - p1)^factor, and what
    # breaks, F1's own cascade in its own proportions
    p1 = 1.0 - np.diag(theory.formation)[top:]
    np.testing.assert_allclose(np.diag(Phi)[top:], (1.0 - p1) ** factor, rtol=1e-10)
    cascade = theory.formation[:, top:] - np.diag(np.diag(theory.formation))[:, top:]
    got = Phi[:, top:] - np.diag(np.diag(Phi))[:, top:]
    ok = p1 > 1e-6
    np.testing.assert_allclose(got[:, ok] * p1[ok], cascade[:, ok] * (1 - (1 - p1[ok]) ** factor),
                               rtol=1e-9, atol=1e-14)


def test_where_the_tallies_are_dense_the_closure_is_unchanged(quick, theory):
    N, K, V = _population(quick)
    mb, F = tallies(theory, N, K, V, upto=60)
    rate, D, Phi, info = measured_closure_on_grid(mb, theory, F)
    top = info["theory_beyond_size"]
    r_old, D_old, _ = breakup_on_grid(mb, theory.binary)
    assert top > 30
    np.testing.assert_array_equal(rate[:top], r_old[:top])
    np.testing.assert_array_equal(D[:, :top], D_old[:, :top])
    np.testing.assert_array_equal(Phi[:, :top], np.eye(S)[:, :top])
    # the dense sizes' rates are their own tallies: the theory's own events, F1 included
    own = mb.events >= 5
    np.testing.assert_allclose(rate[own], mb.events[own] / mb.exposure[own], rtol=1e-12)


def test_fragments_and_formation_map_carry_the_parents_mass(quick, theory):
    N, K, V = _population(quick)
    x = np.arange(1, S + 1.0)
    for factor in (0.3, 1.0, 3.0):
        mb, F = tallies(theory, N, K, V, factor=factor, upto=25)
        rate, D, Phi, _ = measured_closure_on_grid(mb, theory, F)
        breaks = rate > 0
        assert breaks[30:].all()                 # every size past the tallies breaks
        np.testing.assert_allclose((x @ D)[breaks], x[breaks], rtol=1e-10)
        np.testing.assert_allclose(x @ Phi, x, rtol=1e-10)
        assert (D >= 0).all() and (Phi >= -1e-15).all()


def test_parents_without_their_fragment_tally_split_as_the_theory(quick, theory):
    """A parent that broke but whose fragments were not tallied (beyond a run's pair size
    cap) gets the theory's binary split, so that its column still carries its mass."""
    N, K, V = _population(quick)
    mb, F = tallies(theory, N, K, V, upto=60)
    D = mb.daughters.copy()
    D[:, 40:] = 0.0
    mb = MeasuredBreakup(mb.rate, mb.rate_stderr, D, mb.events, mb.exposure)
    rate, Dg, _, info = measured_closure_on_grid(mb, theory, F)
    top = info["theory_beyond_size"]
    assert top > 41 and info["sizes_with_untallied_fragments"] == top - 40
    np.testing.assert_allclose(Dg[:, 40:top], theory.binary[:, 40:top])
    np.testing.assert_array_equal(Dg[:, :40], D[:, :40])
    x = np.arange(1, S + 1.0)
    np.testing.assert_allclose((x @ Dg)[rate > 0], x[rate > 0], rtol=1e-10)


def test_a_short_theory_grid_is_refused(theory):
    m = S + 1
    mb = MeasuredBreakup(np.zeros(m), np.zeros(m), np.zeros((m, m)), np.zeros(m), np.zeros(m))
    with pytest.raises(ValueError, match="shorter than the tallies"):
        measured_closure_on_grid(mb, theory, np.zeros(m))


def test_unmeasured_large_sizes_no_longer_run_away(quick, theory):
    """Tallies of the theory's own steady state, up to size 25 only. With the last class's
    rate held past them (what `breakup_on_grid` alone gives) the theory kernel carries the
    mass off the grid; continued by the theory's closure the mean field is steady at the
    theory's alpha_inf (within what F1 read as a per-size rate moves it, 2 % here)."""
    import smoluchowski_model as sm

    def run(closure, until=10.0):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            return sm.solve(quick, closure=closure, steady_limit=until * quick.run.t_end)

    tt = run(None)
    assert tt.attrs["steady"] == 1
    N = tt[names.STEADY_DISTRIBUTION].values
    mass = float(np.arange(1, S + 1) @ N)
    _, K, V = _population(quick)
    mb, F = tallies(theory, N, K, V, upto=25)
    r_old, D_old, _ = breakup_on_grid(mb, theory.binary)
    old = run(sm.MeasuredClosure(r_old, D_old), until=2.0)
    assert old.attrs["steady"] == 0 and old.attrs["mass_lost"] > 1e-3 * mass
    rate, D, Phi, _ = measured_closure_on_grid(mb, theory, F)
    new = run(sm.MeasuredClosure(rate, D, Phi))
    assert new.attrs["steady"] == 1 and new.attrs["mass_lost"] < 1e-6 * mass
    assert new.attrs["alpha_inf"] == pytest.approx(tt.attrs["alpha_inf"], rel=0.05)
    assert new.attrs["tau_inf"] == pytest.approx(tt.attrs["tau_inf"], rel=0.1)


# ------------------------------------------------------------------ onto a sectional grid
@pytest.fixture(scope="module")
def sectional(quick):
    """The quick scene on a sectional grid exact to 16, to 20 S, and its theory."""
    from smoluchowski_model.grid import grid_from_scene

    scene = quick.updated({"meanfield.grid": "sectional", "meanfield.discrete_below": 16,
                           "meanfield.max_size": 20 * S})
    grid = grid_from_scene(scene)
    return scene, grid, theory_breakup(scene, grid)


def test_sizes_spread_on_pivots_keep_number_and_mass(sectional):
    from compare.analysis.measured_closure import spread_matrix

    _, grid, _ = sectional
    W = spread_matrix(grid, S)
    s = np.arange(1, S + 1.0)
    np.testing.assert_allclose(W.sum(0), 1.0, rtol=1e-14)
    np.testing.assert_allclose(grid.x @ W, s, rtol=1e-14)
    on = grid.x[grid.x <= S].astype(int) - 1            # a size at a pivot stays there
    np.testing.assert_array_equal(W[:, on], np.eye(grid.K)[:, : on.size])
    assert (W >= 0).all() and ((W > 0).sum(0) <= 2).all()
    with pytest.raises(ValueError, match="do not all lie on the grid"):
        spread_matrix(grid, grid.max_size + 1)


@pytest.mark.parametrize("factor", [1.0, 2.5])
def test_on_a_sectional_grid_pivots_take_their_sizes_and_the_theory_goes_on(
        quick, theory, sectional, factor):
    """Tallies of the theory's closure at `factor` times its level up to size 30, on a grid
    exact to 16 and geometric past it: each pivot to the closure's last size takes its
    size's rate, its fragments keep their number and mass on the pivots, and every pivot
    past it breaks as the sectional theory at the factor."""
    from compare.analysis.measured_closure import on_sectional_grid

    _, grid, th_k = sectional
    N, K, V = _population(quick)
    mb, F = tallies(theory, N, K, V, factor=factor, upto=30)
    rate, D, Phi, info = measured_closure_on_grid(mb, theory, F)
    top = info["theory_beyond_size"]
    r_k, D_k, Phi_k = on_sectional_grid(rate, D, Phi, info, th_k, grid)
    x = grid.x
    on = x <= top
    assert 16 < top and x[on].size < top                 # pivots past 16 skip sizes
    np.testing.assert_array_equal(r_k[on], rate[x[on].astype(int) - 1])
    np.testing.assert_allclose(D_k[:, on].sum(0), D[:, x[on].astype(int) - 1].sum(0),
                               rtol=1e-12)               # the fragments' number
    np.testing.assert_allclose(r_k[~on], factor * th_k.rate[~on], rtol=1e-12)
    np.testing.assert_array_equal(D_k[:, ~on], th_k.binary[:, ~on])
    breaks = r_k > 0
    np.testing.assert_allclose((x @ D_k)[breaks], x[breaks], rtol=1e-10)
    np.testing.assert_allclose(x @ Phi_k, x, rtol=1e-10)
    # F1 past it at the same level: stable with (1 - p1)^ratio, p1 the theory's
    np.testing.assert_allclose(np.diag(Phi_k)[~on],
                               np.diag(th_k.formation)[~on] ** info["ratio_to_theory"],
                               rtol=1e-6, atol=1e-300)
    with pytest.raises(ValueError, match="must lie on the per-size closure"):
        on_sectional_grid(rate[:top - 1], D, Phi, info, th_k, grid)


def test_the_theory_s_own_tallies_on_a_sectional_grid_give_its_steady_state(quick, theory,
                                                                           sectional):
    """Tallies of the theory's own steady state to size 25, continued past them and spread
    on the sectional grid: the mean field on that grid with them is steady at the theory's
    alpha_inf there, and at the same closure's on the discrete grid
    (`test_unmeasured_large_sizes_no_longer_run_away`)."""
    import smoluchowski_model as sm
    from compare.analysis.measured_closure import on_sectional_grid

    scene, grid, th_k = sectional
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        tt = sm.solve(quick, steady_limit=10 * quick.run.t_end)
        N = tt[names.STEADY_DISTRIBUTION].values
        _, K, V = _population(quick)
        mb, F = tallies(theory, N, K, V, upto=25)
        rate, D, Phi, info = measured_closure_on_grid(mb, theory, F)
        closure = sm.MeasuredClosure(*on_sectional_grid(rate, D, Phi, info, th_k, grid))
        on_discrete = sm.solve(quick, closure=sm.MeasuredClosure(rate, D, Phi),
                               steady_limit=10 * quick.run.t_end)
        theirs = sm.solve(scene, steady_limit=10 * quick.run.t_end)
        ours = sm.solve(scene, closure=closure, steady_limit=10 * quick.run.t_end)
    assert ours.attrs["steady"] == 1 and theirs.attrs["steady"] == 1
    assert ours.attrs["alpha_inf"] == pytest.approx(theirs.attrs["alpha_inf"], rel=0.05)
    # the same closure on the two grids: 6.4164 and 6.4194 when written (the sectional
    # grid's own error, that of the theory on it: 6.6135 against 6.6147)
    assert ours.attrs["alpha_inf"] == pytest.approx(on_discrete.attrs["alpha_inf"], rel=0.005)
    assert ours.attrs["tau_inf"] == pytest.approx(on_discrete.attrs["tau_inf"], rel=0.02)


def test_a_closure_and_kernel_given_per_pivot_solve_as_the_named_ones(sectional):
    """The solver takes a kernel array and a `MeasuredClosure` per pivot of a sectional grid:
    the theory's own (shear kernel, formation_crossing) given so solves as the names do."""
    import smoluchowski_model as sm
    from smoluchowski_model.kernels import scene_kernel

    scene, grid, th_k = sectional
    scene = scene.updated({"meanfield.kernel": "shear"})
    named = sm.solve(scene)
    given = sm.solve(scene, kernel=scene_kernel("shear", scene, grid.x).matrix,
                     closure=sm.MeasuredClosure(th_k.rate, th_k.binary, th_k.formation))
    assert named.attrs["steady"] == 1 and given.attrs["steady"] == 1
    assert given.attrs["alpha_inf"] == pytest.approx(named.attrs["alpha_inf"], rel=1e-4)
    assert given.attrs["tau_inf"] == pytest.approx(named.attrs["tau_inf"], rel=1e-3)
    with pytest.raises(ValueError, match=r"per pivot: \[\d+, \d+\] on this sectional grid"):
        sm.solve(scene, kernel=np.ones((grid.K + 1, grid.K + 1)))
