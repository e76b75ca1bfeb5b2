"""The size x shear population balance (closure F4, docs/meanfield.md#f4-first-passage).

Invariants (the law of S kept where nothing breaks, mass conserved by every term), the
shear chain's first-passage times against Eq. P2 as the cells are refined, the collision
Jacobian against finite differences, and a cross-model check: with a kernel that does not
depend on S and no break-up, summing over S must give the size-only Smoluchowski model.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from compare.base.errors import UsageError
from compare.base.scene import load_scene
from compare.physics import passage as ps
from compare.physics import shear as sh
from smoluchowski_model import shear_resolved as sr
from smoluchowski_model import solve
from smoluchowski_model.grid import discrete_grid, sectional_grid
from smoluchowski_model.kernels import SETTLING, KernelParts
from smoluchowski_model.model import initial_state
from smoluchowski_model.resolved_solve import solve_resolved

QUICK = load_scene("quick").updated({"meanfield.closure": "first_passage"})


@pytest.fixture(scope="module")
def model():
    return sr.build_resolved(QUICK, sectional_grid(400), n_cells=24)


def _size_block(m, a, with_fragments=False):
    """Rows and columns of size index a in the flattened state."""
    idx = np.arange(m.M) * m.K + a
    return m.A[idx][:, idx].toarray()


def test_shear_transport_keeps_the_law_of_s_where_nothing_breaks(model):
    # primaries never break: their chain must leave the cell probabilities unchanged
    Ablock = _size_block(model, 0)
    np.testing.assert_allclose(Ablock @ model.cells.P, 0.0, atol=1e-12)
    assert np.all(np.diag(Ablock) <= 0) and np.all(Ablock - np.diag(np.diag(Ablock)) >= 0)


def test_every_linear_term_conserves_mass(model):
    x = np.tile(model.x, model.M)
    np.testing.assert_allclose(x @ model.A, 0.0, atol=1e-9 * np.abs(model.A).max())


def _bracket(centres, s):
    """The cells whose centres bracket s, with linear weights (one cell beyond the ends)."""
    j = int(np.searchsorted(centres, s))
    if j == 0:
        return np.array([0]), np.array([1.0])
    if j >= centres.size:
        return np.array([centres.size - 1]), np.array([1.0])
    w = (s - centres[j - 1]) / (centres[j] - centres[j - 1])
    return np.array([j - 1, j]), np.array([1.0 - w, w])


@pytest.mark.parametrize("scene", [QUICK, load_scene("paper").updated(
    {"meanfield.closure": "first_passage", "aggregates.rule": "erosion"})])
def test_first_passage_fragments_enter_as_one_parent_and_fragment_at_a_time(scene):
    """The fragment entries of the transport matrix, built for all parents at once, are
    those of a loop over each parent, its absorbing cells and each fragment size."""
    from compare.physics import fragments as frag_laws
    from smoluchowski_model.closures import daughters_on_grid

    m = sr.build_resolved(scene, sectional_grid(400), n_cells=24)
    _, _, centre = sr.cell_domains(m.cells, sh.shear_law(scene), m.barrier)
    B = daughters_on_grid(m.grid, frag_laws.law_kwargs_from_scene(scene))
    K = m.K
    rows, cols, vals = [], [], []
    for a in range(K):
        if not np.any(m.absorb[a, :, 1]):
            continue
        for cell, coef in m.absorb[a]:
            col = int(cell) * K + a
            for k in np.flatnonzero(B[:, a]):
                cells_k, w = _bracket(centre[: m.last[k] + 1, k], m.barrier[a])
                rows += list(cells_k * K + k)
                cols += [col] * cells_k.size
                vals += list(w * B[k, a] * coef)
            rows.append(m.last[a] * K + a)
            cols.append(col)
            vals.append(-coef)
    n = m.M * K
    want = sp.coo_matrix((vals, (rows, cols)), shape=(n, n)).toarray()
    r, c, v = sr.fragment_entries(B, m.absorb, m.barrier, m.last, centre)
    got = sp.coo_matrix((v, (r, c)), shape=(n, n)).toarray()
    assert np.count_nonzero(want) > 10 * K
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12 * np.abs(want).max())


def test_collisions_conserve_mass_with_what_leaves_the_grid(model):
    rng = np.random.default_rng(3)
    N = rng.random((model.M, model.K)) * model.Pa
    gain, loss, lost = sr.collisions(model, N)
    change = float(((gain - loss * N) @ model.x).sum())
    assert lost > 0
    assert change + lost == pytest.approx(0.0, abs=1e-12 * lost)


def test_collision_jacobian_is_the_derivative(model):
    rng = np.random.default_rng(4)
    N = rng.random((model.M, model.K)) * model.Pa + 1e-3 * model.Pa
    J = sr.collision_jacobian(model, N)

    def F(N):
        g, l, _ = sr.collisions(model, N)
        return g - l * N

    i, k = 5, 3
    h = 1e-6 * N[i, k]
    Np, Nm = N.copy(), N.copy()
    Np[i, k] += h
    Nm[i, k] -= h
    fd = (F(Np) - F(Nm)) / (2 * h)
    np.testing.assert_allclose(J[i, :, k], fd[i], rtol=1e-6, atol=1e-9 * np.abs(fd).max())
    others = np.delete(fd, i, axis=0)
    assert np.abs(others).max() == 0.0          # cells do not exchange by collisions


def _chain_mean_passage(m, a):
    """Mean absorption time of size index a started from S's law below its barrier, from
    the chain alone (transport and absorption, no fragments): -1^T A_a^-1 N0."""
    idx = m.last[a] + 1
    A = _size_block(m, a)[:idx, :idx]
    A[idx - 1, idx - 1] += 0.0
    N0 = m.Pa[:idx, a] / m.Pa[:idx, a].sum()
    return float(-np.ones(idx) @ np.linalg.solve(A, N0))


def test_the_chain_first_passage_converges_to_eq_p2():
    law = sh.shear_law(QUICK)
    grid = sectional_grid(400)
    errs = []
    for cells in (24, 48, 96):
        m = sr.build_resolved(QUICK.updated({"run.dt": 0.01}), grid, n_cells=cells, dt=0.0,
                              sweeping="off")     # the chain at rest against Eq. P2
        a = int(np.searchsorted(grid.x, 60))       # threshold near the bulk of S
        ref = ps.stationary_start_mean(law, m.barrier[a])
        errs.append(abs(_chain_mean_passage(m, a) / ref - 1.0))
    assert errs[2] < 0.02
    assert errs[2] < 0.6 * errs[0]


def test_without_breakup_a_shear_free_kernel_gives_the_size_only_model():
    # a constant kernel marked as settling-driven does not depend on S, and gamma = 1e6
    # leaves every barrier beyond the cells: the sum over S is the plain Smoluchowski
    # equation, here against the size-only solver
    scene = QUICK.updated({"aggregates.gamma": 1e6, "run.t_end": 40.0,
                           "meanfield.max_size": 120, "meanfield.grid": "discrete"})
    grid = discrete_grid(120)
    kernel = KernelParts.single(np.full((grid.K, grid.K), 2e-4), driver=SETTLING)
    ds = solve_resolved(scene, grid=grid, kernel=kernel, n_cells=16, steady_limit=40.0,
                        rtol=1e-8)
    ref = solve(scene.updated({"meanfield.closure": "formation"}), grid=grid,
                kernel=np.full((grid.K, grid.K), 2e-4), steady_limit=40.0)
    assert ref.attrs["mass_lost"] < 1e-6 * ref["total_mass"].values[0]
    a, b = ds["mean_size"].values, ref["mean_size"].values
    assert a[-1] > 2.0
    np.testing.assert_allclose(a, b, rtol=1e-5)


def test_first_passage_is_the_scenes_closure_through_solve():
    ds = solve(QUICK.updated({"meanfield.shear_cells": 16}))
    assert ds.attrs["closure"] == "first_passage" and ds.attrs["steady"] == 1
    assert ds.attrs["shear_cells"] == 16
    # mass on the grid is conserved to the integrator's tolerance
    m = ds["total_mass"].values
    np.testing.assert_allclose(m, m[0], rtol=1e-5)
    assert np.isfinite(ds.attrs["alpha_inf"]) and np.isfinite(ds.attrs["tau_inf"])


def test_initial_cells_spread_each_size_by_the_law_below_its_barrier(model):
    n0 = initial_state(QUICK, model.grid)
    N = sr.initial_cells(model, n0)
    np.testing.assert_allclose(N.sum(0), n0, rtol=1e-12)
    np.testing.assert_allclose(N[:, 0] / n0[0], model.cells.P / model.cells.P.sum(),
                               rtol=1e-12)


_ = (sp, spla)


def test_a_check_interval_too_coarse_for_the_barrier_shift_is_one_clear_error():
    with pytest.raises(UsageError, match=r"run.dt = 0.5 is out of range .*first_passage.* "
                                         r"0 <= dt <= 0.1 flow.tau_f"):
        sr.build_resolved(QUICK.updated({"run.dt": 0.5}), sectional_grid(100), n_cells=8)


def test_the_size_only_solvers_refuse_first_passage_instead_of_dropping_its_breakup():
    from smoluchowski_model import steady_state

    with pytest.raises(UsageError, match="'first_passage' is a balance in size x shear"):
        steady_state(QUICK)


def test_the_integrator_keeps_its_factors_across_step_changes_and_stays_exact():
    """`BandedBDF` on a stiff linear system with a known solution, y' = A y with rates
    1 to 1e5 coupled in a chain: the solution is exp(A t) y0 to the tolerance, and it
    factors I - c J far less often than scipy's BDF, which refactors at every change of
    step size."""
    from scipy.integrate import solve_ivp
    from scipy.linalg import expm

    from smoluchowski_model.resolved_solve import BandedBDF

    n = 40
    rates = np.geomspace(1.0, 1e5, n)
    A = sp.diags([-rates, rates[:-1] * 0.5], [0, -1], format="csc")
    y0 = np.linspace(1.0, 2.0, n)
    t_end = 10.0
    exact = expm(A.toarray() * t_end) @ y0
    out = {}
    for method in ("BDF", BandedBDF):
        sol = solve_ivp(lambda t, y: A @ y, (0.0, t_end), y0, method=method,
                        jac=lambda t, y: A, rtol=1e-8, atol=1e-12)
        assert sol.success
        out[method if isinstance(method, str) else "banded"] = sol
        np.testing.assert_allclose(sol.y[:, -1], exact, rtol=1e-5, atol=1e-10)
    assert out["banded"].nlu < 0.7 * out["BDF"].nlu, (out["banded"].nlu, out["BDF"].nlu)
