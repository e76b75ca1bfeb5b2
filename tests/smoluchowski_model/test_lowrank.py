"""Kernels compressed to separable factors: error within tolerance, the ranks of kernels of
known rank, the same solution as the dense path, full-rank kernels left dense, and the
closed forms of docs/numerics.md#analytic-checks through array kernels."""

import numpy as np
import pytest

import smoluchowski_model as sm
from compare.physics import fragments
from smoluchowski_model.grid import discrete_grid
from smoluchowski_model.kernels import KernelParts, kernel_parts
from smoluchowski_model.lowrank import compress, kernel_tolerance
from smoluchowski_model.operators import build_system


def _x(K):
    return np.arange(1, K + 1, dtype=float)


def _brownian(x):
    """(i^1/3 + j^1/3)(i^-1/3 + j^-1/3) = 2 + (i/j)^1/3 + (j/i)^1/3: rank 3."""
    c = x ** (1.0 / 3.0)
    return (c[:, None] + c[None, :]) * (1.0 / c[:, None] + 1.0 / c[None, :])


# kernels whose rank is known from their algebra: constant 1, additive 2, Brownian 3,
# (r_i + r_j)^3 = sum_p C(3, p) r_i^p r_j^(3-p) 4 (here spanning 1e6 over the sizes)
KNOWN_RANK = {
    "constant": (lambda x: np.ones((x.size, x.size)), 1),
    "additive": (lambda x: x[:, None] + x[None, :], 2),
    "brownian": (_brownian, 3),
    "shear": (lambda x: (x[:, None] ** 0.5 + x[None, :] ** 0.5) ** 3, 4),
}


def _approx(factors, K):
    out = np.zeros((K, K))
    for a, b in factors:
        out += a[:, None] * b[None, :]
    return out


@pytest.mark.parametrize("name", sorted(KNOWN_RANK))
@pytest.mark.parametrize("tol", [1e-10, 1e-6])
def test_compressed_kernel_is_within_its_tolerance_at_its_rank(name, tol):
    K = 400
    make, rank = KNOWN_RANK[name]
    m = make(_x(K))
    factors = compress(m, tol)
    assert factors is not None and len(factors) == rank
    err = np.abs(_approx(factors, K) - m) / m        # elementwise, against the dense kernel
    assert err.max() <= tol
    # one rank fewer cannot meet the tolerance: the rank found is the kernel's
    assert compress(m, tol, rank_limit=rank - 1) is None


def test_compressed_kernel_is_symmetric_and_conserves_mass():
    K = 300
    grid = discrete_grid(K)
    m = _brownian(grid.x)
    parts = kernel_parts(m, grid.x, tol=kernel_tolerance(1e-8))
    A = _approx(parts.factors, K)
    np.testing.assert_allclose(A, A.T, rtol=1e-13, atol=0.0)
    system = build_system(grid, parts)
    rng = np.random.default_rng(5)
    y = np.concatenate([rng.random(K) * np.exp(-grid.x / 30.0), [0.0]])
    f = np.asarray(system.rhs(y))
    scale = np.sum(np.abs(grid.x * f[:K])) + abs(f[K])
    assert abs(np.dot(grid.x, f[:K]) + f[K]) < 1e-13 * scale


def test_full_rank_kernel_is_not_compressed():
    K = 200
    rng = np.random.default_rng(0)
    a = rng.random((K, K))
    m = a + a.T
    assert compress(m, 1e-6) is None
    assert kernel_parts(m, _x(K), tol=1e-6).factors is None


def test_zero_entries_must_stay_zero():
    """A kernel with structural zeros (here: no pair with a size above 50 collides) is
    compressed only where the zeros come out exactly zero."""
    K = 100
    x = _x(K)
    m = np.where((x[:, None] <= 50) & (x[None, :] <= 50), 1.0, 0.0)
    factors = compress(m, 1e-10)
    assert factors is not None and len(factors) == 1
    assert np.array_equal(_approx(factors, K) == 0, m == 0)


def _problem(K, lam):
    x = _x(K)
    n0 = np.zeros(K)
    n0[0] = 1.0
    return n0, lam * (x - 1.0), fragments.daughter_matrix(K, "uniform")


@pytest.mark.filterwarnings("ignore:mass .* left the grid")   # booked alike on both paths
@pytest.mark.parametrize("K", [64, 300])     # direct convolutions below 192 sizes, FFT above
def test_compressed_kernel_gives_the_dense_solution_to_the_tolerance(K):
    rtol = 1e-8
    n0, rate, B = _problem(K, 0.1)
    m = _brownian(_x(K))
    kw = dict(rate=rate, daughters=B, t_eval=[1.0, 5.0, 20.0], rtol=rtol, atol=1e-14)
    comp = sm.integrate(n0, m, **kw)
    dense = sm.integrate(n0, KernelParts.single(m), **kw)
    assert comp.attrs["kernel_rank"] == 3 and dense.attrs["kernel_rank"] == 0
    nc, nd = comp.concentration.values, dense.concentration.values
    big = nd > 1e-10
    assert np.max(np.abs(nc - nd)[big] / nd[big]) < rtol
    assert comp.attrs["mass_error"] < 1e-13


def test_full_rank_kernel_keeps_the_dense_path_and_its_answer():
    K = 200
    rng = np.random.default_rng(1)
    a = rng.random((K, K))
    m = 0.5 + (a + a.T) / 4.0
    n0, rate, B = _problem(K, 0.1)
    kw = dict(rate=rate, daughters=B, t_eval=[2.0, 10.0], rtol=1e-8, atol=1e-14)
    ds = sm.integrate(n0, m, **kw)
    dense = sm.integrate(n0, KernelParts.single(m), **kw)
    assert ds.attrs["kernel_rank"] == 0
    assert np.array_equal(ds.concentration.values, dense.concentration.values)


@pytest.mark.filterwarnings("ignore:mass .* left the grid")   # the far tail, as for K_ij
@pytest.mark.parametrize("K", [64, pytest.param(256, marks=pytest.mark.slow)])  # FFT: 36 s
def test_array_kernels_reproduce_the_closed_forms(K):
    """np.ones and i + j as arrays (compressed to ranks 1 and 2) against the closed forms
    of the constant and additive kernels from a monodisperse start."""
    sizes = _x(K)
    cases = [(2.0 * np.ones((K, K)), sm.ConstantKernel(2.0), [0.25, 1.0, 2.0, 4.0], 0.5, 1),
             (sizes[:, None] + sizes[None, :], sm.AdditiveKernel(1.0), [0.05, 0.2, 0.4, 0.6],
              1.0, 2)]
    for m, kernel, times, M, rank in cases:
        n0 = np.zeros(K)
        n0[0] = M
        ds = sm.integrate(n0, m, t_eval=times, rtol=1e-10, atol=1e-16)
        assert ds.attrs["kernel_rank"] == rank
        ref = kernel.solution(times, sizes, M)
        big = ref > 1e-8 * M
        assert (np.abs(ds.concentration.values - ref)[big] / ref[big]).max() < 2e-6
        assert ds.attrs["mass_error"] < 1e-13


def test_callable_kernel_is_compressed():
    K = 256
    ds = sm.integrate(_problem(K, 0.1)[0], lambda i, j: (i + j) / 2.0, t_eval=[0.5],
                      rtol=1e-8)
    assert ds.attrs["kernel_rank"] == 2


def test_factors_without_matrix_give_the_same_rates():
    """A separable kernel given by its factors alone (no K x K matrix) gives the rates and
    Jacobian of the same kernel given with its matrix."""
    K = 300
    grid = discrete_grid(K)
    f = sm.AdditiveKernel(0.5).factors(grid.x)
    m = 0.5 * (grid.x[:, None] + grid.x[None, :])
    full = build_system(grid, KernelParts.single(m, factors=f))
    bare = build_system(grid, KernelParts.single(None, factors=f))
    dense = build_system(grid, KernelParts.single(m))
    rng = np.random.default_rng(2)
    y = np.concatenate([rng.random(K) * np.exp(-grid.x / 40.0), [0.0]])
    np.testing.assert_array_equal(np.asarray(full.rhs(y)), np.asarray(bare.rhs(y)))
    rd = np.asarray(dense.rhs(y))
    np.testing.assert_allclose(np.asarray(bare.rhs(y)), rd, rtol=1e-10,
                               atol=1e-14 * np.abs(rd).max())
    np.testing.assert_allclose(np.asarray(bare.jac(y)), np.asarray(dense.jac(y)),
                               rtol=1e-13, atol=1e-15)


@pytest.mark.filterwarnings("ignore:scene 'quick'")   # a tiny scene's run: no steady state
def test_solve_compresses_a_measured_kernel_array_as_integrate_does():
    """solve(scene, kernel=array) on the discrete grid takes the separable path where the
    array has a low rank (its model's system says so), and gives the dense answer to the
    integrator's tolerance."""
    from compare.analysis.sweep import get_scale
    from smoluchowski_model.integrate import kernel_rank
    from smoluchowski_model.model import build_model

    scene = get_scale("tiny").base_scene().updated({"meanfield.grid": "discrete",
                                                    "meanfield.max_size": 120})
    m = 2.0e-3 * _brownian(_x(120))
    model = build_model(scene, kernel=m)
    assert kernel_rank(model.system) == 3
    assert kernel_rank(build_model(scene, kernel=KernelParts.single(m)).system) == 0
    comp = sm.solve(scene, kernel=m)
    dense = sm.solve(scene, kernel=KernelParts.single(m))
    a, b = comp["mean_size"].values, dense["mean_size"].values
    assert np.max(np.abs(a - b) / b) < 10 * scene.meanfield.rtol
