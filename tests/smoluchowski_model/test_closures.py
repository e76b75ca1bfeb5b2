"""Fragmentation closures on hand-computable one- and two-size cases, and the cascade
averaged over thresholds against the shared cascade tables."""

import math

import numpy as np
import pytest

import smoluchowski_model  # noqa: F401
from compare.base.scene import load_scene
from compare.physics import fragments
from compare.physics import modes as mode_laws
from compare.physics import shear as shear_laws
from smoluchowski_model import closures
from smoluchowski_model.grid import discrete_grid, sectional_grid
from smoluchowski_model.kernels import SETTLING, SHEAR


class ExponentialLaw:
    """S ~ Exp(1): cdf 1 - e^-s; its collision-weighted law is Gamma(2)."""

    def cdf(self, s):
        return -np.expm1(-np.asarray(s, dtype=float))

    def sf(self, s):
        return np.exp(-np.asarray(s, dtype=float))

    @property
    def collision_weighted(self):
        return Gamma2Law()


class Gamma2Law(ExponentialLaw):
    def cdf(self, s):
        return 1.0 - self.sf(s)

    def sf(self, s):
        s = np.asarray(s, dtype=float)
        return (1.0 + s) * np.exp(-s)


S_CRIT = np.array([np.inf, 1.5, 0.7])   # sizes 1, 2, 3


def test_formation_map_three_sizes_by_hand():
    """Uniform rule: 2 -> 1 + 1; 3 -> 1 + 2, and the 2 breaks again if S > S_crit(2)."""
    law = ExponentialLaw()
    B = fragments.daughter_matrix(3, "uniform")
    Phi = closures.formation_map(B, law, S_CRIT)
    p2, p3 = law.sf(1.5), law.sf(0.7)        # P(size 2 breaks), P(size 3 breaks)
    expected = np.array([
        [1.0, 2.0 * p2, (p3 - p2) * 1.0 + p2 * 3.0],
        [0.0, 1.0 - p2, (p3 - p2) * 1.0],
        [0.0, 0.0, 1.0 - p3],
    ])
    np.testing.assert_allclose(Phi, expected, rtol=1e-14)
    np.testing.assert_allclose(np.arange(1, 4) @ Phi, np.arange(1, 4), rtol=1e-14)


def test_renewal_three_sizes_by_hand():
    law = ExponentialLaw()
    tau = 0.5
    B = fragments.daughter_matrix(3, "uniform")
    F, rate = closures.renewal_closure(B, law, S_CRIT, tau)
    p2, p3 = law.sf(1.5), law.sf(0.7)
    np.testing.assert_allclose(rate, [0.0, p2 / tau, p3 / tau], rtol=1e-14)
    # fragments of a break-up of 3, conditional on S > S_crit(3)
    frag3 = np.array([(p3 - p2) + 3.0 * p2, p3 - p2, 0.0]) / p3
    np.testing.assert_allclose(F[:, 2], rate[2] * frag3 - np.array([0, 0, rate[2]]), rtol=1e-13)
    np.testing.assert_allclose(F[:, 1], [2.0 * rate[1], -rate[1], 0.0], rtol=1e-14)
    np.testing.assert_allclose(np.arange(1, 4) @ F, 0.0, atol=1e-15)


def test_crossing_rates_independent_checks_by_hand():
    """rho = 0 (checks far apart): P(S_n <= s < S_n+1) = cdf(s) sf(s) exactly."""
    law = shear_laws.shear_law_from_covariance(mode_laws.isotropic_strain_covariance(1.2))
    s = np.array([np.inf, 2.0, 1.0])
    dt = 0.25
    rate = closures.crossing_rates(s, dt, 0.0, law=law)
    np.testing.assert_allclose(rate[1:], law.cdf(s[1:]) * law.sf(s[1:]) / dt, rtol=1e-12)
    assert rate[0] == 0.0


def test_crossing_rate_grows_like_inverse_sqrt_dt():
    law = shear_laws.shear_law_from_covariance(mode_laws.isotropic_strain_covariance(1.0))
    s = np.array([1.3])
    r = [closures.crossing_rates(s, dt, math.exp(-dt), law=law)[0] for dt in (1e-3, 4e-3)]
    assert r[0] / r[1] == pytest.approx(2.0, rel=0.02)


@pytest.mark.parametrize("rule", ["large_scale", "erosion", "uniform"])
def test_cascade_over_thresholds_matches_cascade_tables(rule):
    """Phi[:, a] = P(m* >= a) e_a + sum_{m < a} P(m* = m) E_m(a, .), E_m from the shared
    cascade_table."""
    K = 14
    law = ExponentialLaw()
    x = np.arange(1, K + 1, dtype=float)
    s = np.where(x >= 2, 3.0 * x ** (-1.0 / 3.0), np.inf)
    B = fragments.daughter_matrix(K, rule)
    Phi = closures.formation_map(B, law, s)
    expected = np.diag(law.cdf(np.where(np.isfinite(s), s, 1e300)))
    for m in range(1, K):
        w = law.cdf(s[m - 1] if m > 1 else 1e300) - law.cdf(s[m])   # P(m* = m)
        T = fragments.cascade_table(K, m, rule)
        for a in range(m + 1, K + 1):
            expected[:, a - 1] += w * T[a - 1]
    np.testing.assert_allclose(Phi, expected, rtol=1e-11, atol=1e-15)


def test_sectional_daughters_conserve_number_and_mass():
    grid = sectional_grid(10**7, 1.15, 16)
    for kw in (dict(rule="large_scale"), dict(rule="erosion"), dict(rule="uniform")):
        B = closures.daughters_on_grid(grid, kw)
        cols = slice(1, None)
        np.testing.assert_allclose(B[:, cols].sum(0), 2.0, rtol=1e-12)
        np.testing.assert_allclose(grid.x @ B[:, cols], grid.x[cols], rtol=1e-12)
        assert np.all(B >= 0)


def test_sectional_daughters_equal_discrete_on_the_discrete_part():
    grid = sectional_grid(200, 1.2, 40)
    B = closures.daughters_on_grid(grid, dict(rule="large_scale"))
    D = fragments.daughter_matrix(40, "large_scale")
    np.testing.assert_allclose(B[:40, :40], D, rtol=1e-12, atol=1e-15)


def test_scene_closures_build_and_conserve_mass():
    scene = load_scene("quick").updated({"meanfield.max_size": 60, "run.dt": 0.05})
    grid = discrete_grid(60)
    x = grid.x
    for name in ("formation", "renewal", "crossing", "formation_renewal",
                 "formation_crossing"):
        c = closures.build_closure(scene, grid, [SHEAR, SETTLING], name)
        if name.startswith("formation"):
            for d in (SHEAR, SETTLING):
                np.testing.assert_allclose(x @ c.maps[d], x, rtol=1e-12)
            # collisions driven by shear see larger S: more break-up at formation
            assert np.trace(c.maps[SHEAR]) < np.trace(c.maps[SETTLING])
        if c.operator is not None:
            np.testing.assert_allclose(x @ c.operator, 0.0, atol=1e-12 * np.abs(c.rate).max())
            assert c.rate[0] == 0 and np.all(np.diff(c.rate[1:]) >= 0)
    off = closures.build_closure(scene.updated({"run.fragmentation": False}), grid, [SHEAR])
    assert off.name == "none" and off.operator is None and not off.maps


def test_measured_closure_rejects_inconsistent_tallies():
    grid = discrete_grid(3)
    rate = np.array([0.0, 1.0, 1.0])
    D = fragments.daughter_matrix(3, "uniform")
    closures.build_closure(load_scene("quick"), grid, [SHEAR], closures.MeasuredClosure(rate, D))
    bad = D.copy()
    bad[0, 2] = 0.0
    with pytest.raises(ValueError, match="mass"):
        closures.build_closure(load_scene("quick"), grid, [SHEAR],
                               closures.MeasuredClosure(rate, bad))
    with pytest.raises(ValueError, match="MeasuredClosure"):
        closures.build_closure(load_scene("quick"), grid, [SHEAR], "measured")
