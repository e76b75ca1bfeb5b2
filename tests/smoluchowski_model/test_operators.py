"""Right-hand side and Jacobian: analytic Jacobian against autodiff, conservation of mass."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import smoluchowski_model  # noqa: F401  (enables float64)
from compare.physics import fragments
from smoluchowski_model.closures import fragmentation_operator
from smoluchowski_model.grid import discrete_grid, sectional_grid
from smoluchowski_model.kernels import SETTLING, SHEAR, KernelParts, shear_kernel
from smoluchowski_model.operators import build_system


def _shear_parts(grid):
    r = 0.01 * grid.x ** 0.5
    m, f = shear_kernel(r, 1.3)
    return KernelParts(m, ((SHEAR, m),), f)


def _split_parts(grid):
    m, _ = shear_kernel(0.01 * grid.x ** 0.5, 1.0)
    st = 0.02 * np.abs(grid.x[:, None] ** 0.5 - grid.x[None, :] ** 0.5)
    return KernelParts(m + st, ((SHEAR, m), (SETTLING, st)))


def _state(grid, rng, extra=1):
    n = rng.random(grid.K) * np.exp(-grid.x / 8.0)
    return jnp.asarray(np.concatenate([n, np.zeros(extra)]))


def _random_map(grid, rng):
    """A mass-conserving formation map: each column keeps or spreads its mass downwards."""
    K = grid.K
    x = grid.x
    Phi = np.zeros((K, K))
    for n in range(K):
        keep = rng.random()
        Phi[n, n] = keep
        if n > 0:
            j = rng.integers(0, n)
            Phi[j, n] += (1.0 - keep) * x[n] / x[j]
        else:
            Phi[0, 0] = 1.0
    return Phi


@pytest.mark.parametrize("case", ["dense", "fft", "sectional", "maps", "sectional_maps"])
def test_analytic_jacobian_matches_autodiff(case):
    rng = np.random.default_rng(1)
    grid = sectional_grid(400, 1.3, 8) if case.startswith("sectional") else discrete_grid(24)
    parts = _split_parts(grid) if "maps" in case else _shear_parts(grid)
    maps = [_random_map(grid, rng) for _ in parts.parts] if "maps" in case else None
    B = fragments.daughter_matrix(grid.K, "large_scale") if grid.is_discrete else None
    F = None if B is None else fragmentation_operator(0.1 * (grid.x - 1.0), B)
    system = build_system(grid, parts, maps=maps, fragmentation=F, track_mean=True,
                          fft=(case == "fft"))
    y = _state(grid, rng, extra=2)
    J = np.asarray(system.jac(y))
    J_ad = np.asarray(jax.jacfwd(system.rhs)(y))
    np.testing.assert_allclose(J, J_ad, rtol=1e-12, atol=1e-14 * np.abs(J_ad).max())


@pytest.mark.parametrize("sectional", [False, True])
def test_rate_of_mass_is_zero_to_round_off(sectional):
    """sum_k x_k dn_k/dt + d(mass lost)/dt = 0 for any state, with fragmentation."""
    rng = np.random.default_rng(2)
    grid = sectional_grid(1000, 1.2, 10) if sectional else discrete_grid(30)
    B = fragments.daughter_matrix(grid.K, "erosion") if not sectional else None
    rate = rng.random(grid.K)
    rate[0] = 0.0   # a primary cannot break
    F = None if B is None else fragmentation_operator(rate, B)
    system = build_system(grid, _shear_parts(grid), fragmentation=F)
    y = _state(grid, rng)
    f = np.asarray(system.rhs(y))
    c = np.asarray(system.conserved())
    scale = np.sum(np.abs(c * f))
    assert abs(np.dot(c, f)) <= 1e-14 * scale
    assert f[-1] > 0   # pairs beyond the last pivot leave, and are counted


@pytest.mark.parametrize("rule", ["large_scale", "erosion", "uniform"])
def test_fragmentation_alone_conserves_mass_with_shared_daughters(rule):
    K = 40
    grid = discrete_grid(K)
    B = fragments.daughter_matrix(K, rule)
    F = fragmentation_operator(np.linspace(0.0, 2.0, K), B)
    system = build_system(grid, None, fragmentation=F)
    y = _state(grid, np.random.default_rng(3))
    f = np.asarray(system.rhs(y))
    np.testing.assert_allclose(grid.x @ F, 0.0, atol=1e-13)
    assert abs(np.dot(grid.x, f[:K])) < 1e-15 * np.sum(np.abs(grid.x * f[:K]))
    assert f[K] == 0.0


def test_discrete_gain_paths_agree():
    """FFT convolution, anti-diagonal sums and the fixed-pivot pair scatter give the same
    formation rates on the discrete grid."""
    grid = discrete_grid(50)
    parts = _shear_parts(grid)
    y = _state(grid, np.random.default_rng(4))
    direct = build_system(grid, parts, fft=False).rhs(y)
    fft = build_system(grid, parts, fft=True).rhs(y)
    np.testing.assert_allclose(fft, direct, rtol=1e-10, atol=1e-15 * float(jnp.abs(direct).max()))
    # the default below 192 sizes: the direct convolution of the separable factors, which
    # is exact in every entry (no absolute FFT round-off on the small ones)
    auto = build_system(grid, parts)
    assert auto.agg.fft[0] is not None and not auto.agg.use_fft
    np.testing.assert_allclose(auto.rhs(y), direct, rtol=1e-13, atol=0.0)
