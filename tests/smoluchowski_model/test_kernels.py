"""Kernels: closed forms, separable factors, the ghost-collision flux and its limits."""

import math

import numpy as np
import pytest
from scipy import special

import smoluchowski_model  # noqa: F401
from compare.base.scene import load_scene
from compare.physics import modes as mode_laws
from compare.physics import shear as shear_laws
from smoluchowski_model import kernels
from smoluchowski_model.grid import sectional_grid


@pytest.mark.parametrize("k", [kernels.ConstantKernel(2.0), kernels.AdditiveKernel(0.5),
                               kernels.ProductKernel(3.0)])
def test_separable_factors_reproduce_the_matrix(k):
    x = np.array([1.0, 2.0, 5.0, 40.0])
    m = sum(np.outer(a, b) for a, b in k.factors(x))
    np.testing.assert_allclose(m, k.matrix(x), rtol=1e-14)
    np.testing.assert_allclose(k(x[:, None], x[None, :]), k.matrix(x), rtol=1e-14)


def test_closed_forms_conserve_mass_and_start_monodisperse():
    sizes = np.arange(1, 400)
    for k in (kernels.ConstantKernel(1.0), kernels.AdditiveKernel(1.0)):
        n = k.solution([0.0, 0.3], sizes, 2.0)
        assert n[0, 0] == 2.0 and np.all(n[0, 1:] == 0.0)
        assert np.dot(sizes, n[1]) == pytest.approx(2.0, rel=1e-9)


def test_shear_kernel_factors_and_value():
    r = np.array([0.004, 0.01, 0.03])
    m, f = kernels.shear_kernel(r, 1.7)
    R = r[:, None] + r[None, :]
    np.testing.assert_allclose(m, math.sqrt(8 * math.pi / 15) * R**3 * 1.7, rtol=1e-14)
    np.testing.assert_allclose(sum(np.outer(a, b) for a, b in f), m, rtol=1e-13)


def _isotropic_ghost(R, dW, mean_square):
    """docs/meanfield.md#aggregation-kernels:
    2 pi R^2 s [((u^2+1)/2) erf(u/sqrt 2) + u phi(u)] / u."""
    s = R * math.sqrt(mean_square / 15.0)
    u = dW / s
    phi = math.exp(-0.5 * u * u) / math.sqrt(2 * math.pi)
    return 2 * math.pi * R**2 * s * ((u * u + 1) / 2 * special.erf(u / math.sqrt(2)) + u * phi) / u


@pytest.mark.parametrize("dW", [1e-4, 0.02, 0.3, 5.0])
def test_ghost_flux_equals_the_isotropic_closed_form(dW):
    ms = 1.3
    F = kernels.ghost_flux_factor(mode_laws.isotropic_strain_covariance(ms))
    R = 0.05
    assert R**3 * F(dW / R) == pytest.approx(_isotropic_ghost(R, dW, ms), rel=1e-6)


def test_ghost_flux_limits_are_shear_and_settling():
    law = shear_laws.shear_law(load_scene("paper"))
    F = kernels.ghost_flux_factor(law.strain_covariance)
    # no settling difference: isotropic case gives Saffman-Turner with S_rms
    Fi = kernels.ghost_flux_factor(mode_laws.isotropic_strain_covariance(law.mean_square))
    assert Fi(0.0) == pytest.approx(math.sqrt(8 * math.pi / 15) * law.rms, rel=1e-6)
    assert F(1e8) == pytest.approx(math.pi * 1e8, rel=1e-6)    # pure settling
    w = np.logspace(-3, 3, 50)
    vals = F(w)
    assert np.all(np.diff(vals) > 0)
    np.testing.assert_allclose(vals, F.exact(w), rtol=1e-7)


def test_scene_kernels_split_into_shear_and_settling_parts():
    scene = load_scene("paper")
    x = sectional_grid(4000, 1.2, 16).x
    for name in ("shear", "settling", "additive", "quadrature", "ghost"):
        kp = kernels.scene_kernel(name, scene, x)
        total = sum(m for _, m in kp.parts)
        np.testing.assert_allclose(total, kp.matrix, rtol=1e-12)
        np.testing.assert_allclose(kp.matrix, kp.matrix.T, rtol=1e-12)
        assert np.all(kp.matrix >= 0)
    sh = kernels.scene_kernel("shear", scene, x).matrix
    st = kernels.scene_kernel("settling", scene, x).matrix
    np.testing.assert_allclose(kernels.scene_kernel("additive", scene, x).matrix, sh + st)
    q = kernels.scene_kernel("quadrature", scene, x).matrix
    assert np.all(q <= sh + st + 1e-300) and np.all(q >= np.maximum(sh, st) * (1 - 1e-12))
    with pytest.raises(ValueError, match="measured"):
        kernels.scene_kernel("measured", scene, x)
