"""The NDF integrator's linear algebra: float32 factors against float64 ones, the switch to
float64 when float32 factors fail, factors by blocks, the fragmentation product by row
blocks."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import smoluchowski_model as sm
from compare.physics import fragments
from smoluchowski_model.closures import fragmentation_operator
from smoluchowski_model.grid import discrete_grid
from smoluchowski_model.kernels import kernel_parts
from smoluchowski_model.linalg import lu_factor, lu_solve
from smoluchowski_model.ndf import MIXED_MIN, ndf_solve
from smoluchowski_model.operators import build_system, row_blocks

K = 200   # above MIXED_MIN, so float32 factors are the default here


def _stiff_system(K, lam=0.25):
    """Constant aggregation with uniform binary break-up at rate lam (k - 1): the Newton
    matrices are dominated by the dense fragmentation operator (rates up to lam K)."""
    grid = discrete_grid(K)
    rate = lam * (grid.x - 1.0)
    F = fragmentation_operator(rate, fragments.daughter_matrix(K, "uniform"))
    system = build_system(grid, kernel_parts(sm.ConstantKernel(1.0), grid.x), fragmentation=F)
    y0 = np.zeros(K + 1)
    y0[0] = 1.0
    return grid, system, y0


def _solve(system, y0, **kw):
    r = ndf_solve(system, y0, [10.0], rtol=1e-8, atol=1e-14, **kw)
    jax.block_until_ready(r.y)
    return r


def test_float32_factors_give_the_float64_answer_and_keep_the_mass():
    assert K >= MIXED_MIN
    grid, system, y0 = _stiff_system(K)
    mixed, exact = _solve(system, y0), _solve(system, y0, mixed=False)
    assert int(mixed.status) == int(exact.status) == 1
    # the default here is float32 factors throughout, float64 when asked
    assert int(mixed.stats["n_lu_f64"]) == 0 < int(mixed.stats["n_lu"])
    assert int(exact.stats["n_lu_f64"]) == int(exact.stats["n_lu"])
    n_m, n_e = np.asarray(mixed.y)[:K], np.asarray(exact.y)[:K]
    big = n_e > 1e-10
    # the same solution to well within the tolerance (both are ~1e-7 from the truth)
    assert np.max(np.abs(n_m[big] / n_e[big] - 1.0)) < 1e-7
    # the mass on the grid plus the mass lost, to round-off: each Newton residual carries
    # the previous float32 correction's departure from the invariant, and takes it back
    y = np.asarray(mixed.y)
    assert abs(grid.x @ y[:K] + y[K] - 1.0) < 1e-14


class _HalvedJacobian(eqx.Module):
    """A system whose Jacobian is half the true one."""

    inner: object

    def rhs(self, y):
        return self.inner.rhs(y)

    def jac(self, y):
        return 0.5 * self.inner.jac(y)

    def conserved(self):
        return self.inner.conserved()


def test_float32_factors_that_fail_give_way_to_float64_ones():
    """With half the Jacobian the simplified Newton iteration contracts ever more slowly
    as c rho grows and fails even with fresh factors, which the integrator first answers
    with float64 factors for the rest of the run (then by halving the step); the answer is
    the float64 run's."""
    grid, system, y0 = _stiff_system(K)
    halved = _HalvedJacobian(system)
    mixed = _solve(halved, y0, mixed=True)
    exact = _solve(halved, y0, mixed=False)
    assert int(mixed.status) == int(exact.status) == 1
    assert 0 < int(mixed.stats["n_lu_f64"]) < int(mixed.stats["n_lu"])
    n_m, n_e = np.asarray(mixed.y)[:K], np.asarray(exact.y)[:K]
    big = n_e > 1e-10
    assert np.max(np.abs(n_m[big] / n_e[big] - 1.0)) < 1e-6


@pytest.mark.parametrize("n", [100, 300])
def test_float32_factors_solve_to_their_precision_and_return_float64(n):
    rng = np.random.default_rng(3)
    a = jnp.asarray(np.eye(n) + 0.1 * rng.standard_normal((n, n)) / np.sqrt(n))
    b = jnp.asarray(rng.standard_normal(n))
    f32, f64 = lu_factor(a, jnp.float32), lu_factor(a)
    assert f32.dtype == jnp.float32 and f64.dtype == jnp.float64
    x32, x64 = lu_solve(f32, b), lu_solve(f64, b)
    assert x32.dtype == jnp.float64
    res64 = np.linalg.norm(np.asarray(a @ x64 - b)) / np.linalg.norm(np.asarray(b))
    res32 = np.linalg.norm(np.asarray(a @ x32 - b)) / np.linalg.norm(np.asarray(b))
    assert res64 < 1e-13
    assert 1e-9 < res32 < 1e-5     # float32 round-off, not float64's


@pytest.mark.parametrize("upper", [True, False])
def test_row_blocks_give_the_matrix_product(upper):
    rng = np.random.default_rng(4)
    M = rng.standard_normal((300, 300))
    if upper:
        M = np.triu(M)
    rb = row_blocks(M, block=128)
    v = rng.standard_normal(300)
    np.testing.assert_allclose(np.asarray(rb @ jnp.asarray(v)), M @ v, rtol=1e-12,
                               atol=1e-12)
    # an upper triangle is read from each block's diagonal on, anything else in full
    assert [lo for lo, _ in rb.spans] == ([0, 128, 256] if upper else [0, 0, 0])


def test_system_uses_row_blocks_for_large_grids_and_gives_the_dense_product():
    Kr = 300
    grid, system, y0 = _stiff_system(Kr)
    assert system.frag_rows is not None and _stiff_system(64)[1].frag_rows is None
    n = jnp.asarray(np.random.default_rng(5).random(Kr) * np.exp(-grid.x / 20.0))
    y = jnp.concatenate([n, jnp.zeros(1)])
    dense = system.agg.rates(n)[0] + system.frag @ n
    np.testing.assert_allclose(np.asarray(system.rhs(y)[:Kr]), np.asarray(dense), rtol=1e-12,
                               atol=1e-15)
