"""Fractal aggregate laws (Eqs. 7, 10-12, 17) against hand values and Eq. 17 itself."""

import numpy as np
import pytest

from compare.base.scene import load_scene
from compare.physics import aggregates as ag


def test_primary_values():
    assert ag.radius(1, 0.004, 2.0) == pytest.approx(0.004)
    assert ag.density(1, 2.0, 0.4) == pytest.approx(1.0)
    assert ag.stokes_number(1, 1e-5, 2.0, 0.4) == pytest.approx(1e-5)
    assert ag.settling_velocity(1, 0.1, 2.0) == pytest.approx(0.1)


def test_hand_values_df2():
    # df = 2: r = sqrt(a) r1; rho/rho1 = 0.4 + 0.6 a^-0.5; W = W1 sqrt(a)
    a = 100.0
    assert ag.radius(a, 0.004, 2.0) == pytest.approx(0.04)
    assert ag.density(a, 2.0, 0.4) == pytest.approx(0.46)
    assert ag.stokes_number(a, 1e-5, 2.0, 0.4) == pytest.approx(1e-5 * 100 * 0.46)
    assert ag.settling_velocity(a, 0.1, 2.0) == pytest.approx(1.0)


def test_settling_velocity_is_stokes_law():
    # W ∝ r^2 (rho_a - rhoF): check the exponent 1 - 1/df from Eqs. 7 and 10 directly
    a = np.array([1.0, 7.0, 300.0])
    for df in (1.5, 2.0, 2.7):
        r = ag.radius(a, 1.0, df)
        excess = ag.density(a, df, 0.4) - 0.4
        ratio = (r**2 * excess) / (r[0] ** 2 * excess[0])
        np.testing.assert_allclose(ag.settling_velocity(a, 1.0, df), ratio, rtol=1e-12)


def test_critical_shear_eq17():
    # gamma (1-zeta^2)^(df/3)/(1-zeta) a^(2/3-2/df)
    assert ag.critical_shear(8.0, 8.0, 2.0, 0.0) == pytest.approx(8.0 * 8.0 ** (-1 / 3))
    z = 0.6
    expected = 8.0 * (1 - z * z) ** (2 / 3) / (1 - z) * 27.0 ** (2 / 3 - 1)
    assert ag.critical_shear(27.0, 8.0, 2.0, z) == pytest.approx(expected)


@pytest.mark.parametrize("df", [1.5, 2.0, 2.3, 2.9])
@pytest.mark.parametrize("zeta", [0.0, 0.6])
def test_max_stable_size_agrees_with_eq17(df, zeta):
    rng = np.random.default_rng(1)
    S = rng.uniform(0.05, 20.0, 400)
    m = ag.max_stable_size(S, 8.0, df, zeta, cap=10**9)
    crit_m = ag.critical_shear(m.astype(float), 8.0, df, zeta)
    crit_next = ag.critical_shear((m + 1).astype(float), 8.0, df, zeta)
    stable = (m == 1) | ~(S > crit_m)
    assert np.all(stable), "m* must itself be stable"
    assert np.all((S > crit_next) | (m == 10**9)), "m* + 1 must break"


def test_max_stable_size_exact_boundary_and_limits():
    # S exactly at S_crit(a) does not break (strict '>')
    for a in (2, 8, 64, 1000):
        s = ag.critical_shear(float(a), 8.0, 2.0, 0.0)
        assert ag.max_stable_size(s, 8.0, 2.0, 0.0) >= a
    assert ag.max_stable_size(0.0, 8.0, 2.0, cap=5000) == 5000
    assert ag.max_stable_size(1e9, 8.0, 2.0) == 1


def test_laws_from_scene():
    s = load_scene("paper").updated({"aggregates.rule": "erosion"})
    laws = ag.AggregateLaws.from_scene(s)
    assert laws.zeta == 0.6
    assert laws.critical_shear(10.0) == pytest.approx(ag.critical_shear(10.0, 8.0, 2.0, 0.6))
    assert laws.stokes_number(4.0) == pytest.approx(ag.stokes_number(4.0, 1e-5, 2.0, 0.4))
