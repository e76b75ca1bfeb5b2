"""First passage of S above a threshold (closure F4, docs/meanfield.md#f4-first-passage).

References, each independent of the code under test: the conditional variance rate of S
estimated from exact draws of the strain; Monte Carlo of the whitened strain process itself
(every component an exact OU update), whose first-passage times the Markov projection must
reproduce (exactly for one eigenvalue group, where S is a radial OU process; within the
projection's error for the paper's two groups); and the discrete-check shift against the
same Monte Carlo at a coarse check interval. Fixed seeds; statistical tolerances are 4
standard errors.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from compare.base.scene import load_scene
from compare.physics import modes as md
from compare.physics import passage as ps
from compare.physics import shear as sh


@pytest.fixture(scope="module")
def law():
    return sh.shear_law(load_scene("paper"))


@pytest.fixture(scope="module")
def iso():
    return sh.shear_law_from_covariance(md.isotropic_strain_covariance(1.5))


def _first_passage_mc(law, c, dt, n, rng, t_max=400.0):
    """Times at which S, started from its stationary law conditioned below c, is first
    seen above c at checks every dt: exact OU updates of the whitened components."""
    mu = law.eigenvalues
    Z = rng.standard_normal((4 * n, mu.size))
    Z = Z[np.sqrt((Z * Z) @ mu) < c][:n]
    T = np.full(Z.shape[0], np.nan)
    alive = np.arange(Z.shape[0])
    a, b = math.exp(-dt), math.sqrt(-math.expm1(-2.0 * dt))
    t = 0.0
    while alive.size and t < t_max:
        Z[alive] = a * Z[alive] + b * rng.standard_normal((alive.size, mu.size))
        t += dt
        hit = np.sqrt((Z[alive] ** 2) @ mu) > c
        T[alive[hit]] = t
        alive = alive[~hit]
    assert alive.size == 0
    return T


def test_one_group_diffusivity_is_its_eigenvalue_over_tau(iso):
    (mu, m), = iso.groups
    s = np.array([0.1, 1.0, 3.0])
    np.testing.assert_allclose(ps.shear_diffusivity(iso, s, tau_f=2.0), mu / 2.0, rtol=1e-14)


def test_two_group_diffusivity_is_the_conditional_variance_rate(law):
    # D(s) = E[sum mu_i^2 Z_i^2 / Q | Q = s^2] / tau: binned exact draws of the strain
    rng = np.random.default_rng(7)
    mu = law.eigenvalues
    Z = rng.standard_normal((2_000_000, mu.size))
    Q = (Z * Z) @ mu
    rate = ((Z * Z) @ (mu * mu)) / Q
    S = np.sqrt(Q)
    for s in (0.5, 1.0, 1.5, 2.2):
        sel = np.abs(S - s) < 0.02
        ref, se = rate[sel].mean(), rate[sel].std() / math.sqrt(sel.sum())
        assert abs(ps.shear_diffusivity(law, s) - ref) < 4 * se + 1e-3 * ref
    lo, hi = law.groups[0][0], law.groups[1][0]
    D = ps.shear_diffusivity(law, np.linspace(0.01, 5.0, 50))
    assert np.all((D > lo) & (D < hi)) and np.all(np.diff(D) > 0)


@pytest.mark.parametrize("q", [0.1, 0.02])
def test_mean_first_passage_of_a_radial_ou_process_is_exact(iso, q):
    # one group: S is exactly Markov, so Eq. P2 with the check shift must match the
    # strain process's own first-passage times at every dt (here 0.01 and 0.0025)
    rng = np.random.default_rng(11)
    c = float(iso.isf(q))
    for dt in (0.01, 0.0025):
        T = _first_passage_mc(iso, c, dt, 6000, rng)
        level = ps.checked_level(iso, c, dt)
        ref = ps.stationary_start_mean(iso, level)
        se = T.std() / math.sqrt(T.size)
        assert abs(T.mean() - ref) < 4 * se + 0.005 * ref, (dt, T.mean(), ref, se)


def test_mean_first_passage_of_the_paper_flow_within_the_projection_error(law):
    # two groups: the Markov projection of S is an approximation; measured 1-2 % off the
    # strain process at q = 0.1 (dt 0.01 .. 0.000625); allowed 3 % beside the sampling error
    rng = np.random.default_rng(12)
    c = float(law.isf(0.1))
    for dt in (0.01, 0.0025):
        T = _first_passage_mc(law, c, dt, 6000, rng)
        ref = ps.stationary_start_mean(law, ps.checked_level(law, c, dt))
        se = T.std() / math.sqrt(T.size)
        assert abs(T.mean() - ref) < 4 * se + 0.03 * ref, (dt, T.mean(), ref, se)


def test_the_continuous_limit_lies_below_every_checked_passage(law):
    c = float(law.isf(0.05))
    T0 = ps.stationary_start_mean(law, c)
    Ts = [ps.stationary_start_mean(law, ps.checked_level(law, c, dt))
          for dt in (0.01, 0.005, 0.0025)]
    assert T0 < Ts[2] < Ts[1] < Ts[0]
    # the shift is beta sigma sqrt(dt): halving dt twice halves it
    d = [ps.checked_level(law, c, dt) - c for dt in (0.01, 0.0025)]
    assert d[0] / d[1] == pytest.approx(2.0, rel=1e-12)
    assert ps.CHECK_SHIFT == pytest.approx(0.5826, abs=1e-4)


def test_mean_first_passage_time_from_a_point_is_eq_p2(law):
    # T(s0) by the trapezoid rule on a fine grid, an independent quadrature of Eq. P2
    c = 1.8
    y = np.linspace(0.7, c, 20001)
    f = law.cdf(y) / (ps.shear_diffusivity(law, y) * law.pdf(y))
    ref = float(np.sum(0.5 * (f[1:] + f[:-1]) * np.diff(y)))
    assert ps.mean_first_passage_time(law, 0.7, c) == pytest.approx(ref, rel=1e-7)
    assert ps.mean_first_passage_time(law, 2.0, c) == 0.0


def test_sweeping_factor_is_the_integral_time_of_the_strain_along_a_settling_path():
    # reference: each mode's correlation along x0 - W t e_2, exp(-t) cos(2 pi k_2 W t / L),
    # weighted by its strain variance and integrated in time by the trapezoid rule (the
    # closed form tau / (1 + (omega tau)^2) is what the code sums)
    from compare.physics.shear import flow_modes

    modes = flow_modes(load_scene("paper"))
    k = modes.k.astype(float)
    w = modes.E * (k * k).sum(1)
    t = np.linspace(0.0, 30.0, 300001)
    for W in (0.0, 0.6, 3.0):
        C = (w[:, None] * np.exp(-t[None, :])
             * np.cos(2 * np.pi * k[:, 1:2] * W * t[None, :] / modes.L)).sum(0) / w.sum()
        ref = 1.0 / float(np.sum(0.5 * (C[1:] + C[:-1]) * np.diff(t)))
        assert ps.sweeping_time_factor(modes, [W])[0] == pytest.approx(ref, rel=1e-6)
    assert ps.sweeping_time_factor(modes, [0.0])[0] == pytest.approx(1.0, rel=1e-12)
