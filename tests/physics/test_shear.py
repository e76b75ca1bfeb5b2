"""The law of S for the synthetic flow (docs/physics.md#law-of-s; closure F3,
docs/meanfield.md#f3-crossing).

Analytic checks (chi_5 when isotropic, chi_3 for the |k| = 1 shell, Kibble's series),
independent quadratures of the same quantities, and statistical checks against random flow
fields built from the mode set with the engine's conventions. Fixed seeds throughout;
statistical tolerances are 4 standard errors.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import integrate, special, stats

from compare.base.scene import load_scene
from compare.physics import crossings as cr
from compare.physics import modes as md
from compare.physics import shear as sh

PAPER = load_scene("paper")


def scene_with(kmax2):
    return PAPER.updated({"flow.kmax2": kmax2})


@pytest.fixture(scope="module")
def law():
    return sh.shear_law(PAPER)


@pytest.fixture(scope="module")
def iso():
    return sh.shear_law_from_covariance(md.isotropic_strain_covariance(1.5))


# ----------------------------------------------------------------------------- mode set
def test_mode_set_one_of_each_pair_sorted():
    k = md.mode_set(12)
    assert k.dtype == np.int64 and k.shape[1] == 3
    full = {tuple(v) for v in np.ndindex(9, 9, 9)}
    full = {tuple(c - 4 for c in v) for v in full}
    expected = {v for v in full if 0 < sum(c * c for c in v) <= 12}
    stored = {tuple(v) for v in k}
    assert len(stored) == len(k) == len(expected) // 2
    assert stored | {tuple(-c for c in v) for v in stored} == expected
    first = np.array([next(c for c in v if c != 0) for v in k])
    assert np.all(first > 0)
    key = [(int((v * v).sum()), tuple(v)) for v in k]
    assert key == sorted(key)
    np.testing.assert_array_equal(md.mode_set(1), [[0, 0, 1], [0, 1, 0], [1, 0, 0]])
    assert len(md.mode_set(3)) == 13


def test_spectrum_is_eq22():
    L, beta = 4.0, 5.2
    k = np.array([1.0, math.sqrt(2.0), math.sqrt(3.0)])
    x = 2 * math.pi * k / L
    np.testing.assert_allclose(md.spectrum(k, L, beta, 2.5), 2.5 * x**3 * np.exp(-beta * x),
                               rtol=1e-15)


def test_flow_modes_and_ou_coefficients_are_stationary():
    m = sh.flow_modes(PAPER)
    assert m.k.shape == (13, 3) and m.E.shape == (13,)
    np.testing.assert_allclose(m.E, md.spectrum(np.sqrt((m.k**2).sum(1)), 4.0, 5.2,
                                                sh.spectrum_constant(PAPER)), rtol=1e-14)
    np.testing.assert_allclose(m.sigma, np.sqrt(m.E / m.tau_f), rtol=1e-15)
    decay, noise = md.ou_coefficients(m, 0.01)
    # v <- decay v + noise (xi_r + i xi_i) keeps E|v|^2 = E: decay^2 E + 2 noise^2 = E
    np.testing.assert_allclose(decay**2 * m.E + 2 * noise**2, m.E, rtol=1e-13)
    assert decay == pytest.approx(math.exp(-0.01), rel=1e-15)


# ----------------------------------------------------------------------------- normalisation
@pytest.mark.parametrize("kmax2", [None, 1, 2, 6, 12])
def test_mean_shear_is_the_target(kmax2):
    scene = PAPER if kmax2 is None else scene_with(kmax2)
    law = sh.shear_law(scene)
    assert law.mean == pytest.approx(scene.flow.mean_shear, rel=1e-6)
    # two independent evaluations of E[S]: Ruben series and int_0^inf sf(s) ds
    assert law.moment(1.0) == pytest.approx(law.mean, rel=1e-12)
    quad = integrate.quad(law.sf, 0, np.inf, epsabs=0, epsrel=1e-12, limit=200)[0]
    assert quad == pytest.approx(law.mean, rel=1e-9)
    assert law.mean_square == pytest.approx(law.moment(2.0), rel=1e-12)
    # the normalised modes reproduce the same covariance
    m = sh.flow_modes(scene)
    np.testing.assert_allclose(md.strain_covariance(m.k, m.E, m.L), law.strain_covariance,
                               rtol=1e-12, atol=1e-15)


def test_shear_law_is_cached_and_scales_with_mean_shear():
    a = sh.shear_law(PAPER)
    assert sh.shear_law(load_scene("paper")) is a
    b = sh.shear_law(PAPER.updated({"flow.mean_shear": 2.0}))
    assert b.mean == pytest.approx(2.0, rel=1e-12)
    assert sh.spectrum_constant(PAPER.updated({"flow.mean_shear": 2.0})) == pytest.approx(
        4.0 * sh.spectrum_constant(PAPER), rel=1e-12)
    np.testing.assert_allclose(b.pdf([0.5, 2.0]), a.pdf([0.25, 1.0]) / 2.0, rtol=1e-12)


# ----------------------------------------------------------------------------- exact laws
def test_isotropic_covariance_gives_chi5(iso):
    assert len(iso.groups) == 1 and iso.groups[0][1] == 5
    assert iso.isotropy_ratio == pytest.approx(4.0 / 3.0, rel=1e-12)
    chi5 = stats.chi(5, scale=math.sqrt(1.5 / 5.0))
    s = np.concatenate([np.linspace(0.01, 3.0, 40), [4.0, 6.0, 8.0]])
    np.testing.assert_allclose(iso.pdf(s), chi5.pdf(s), rtol=1e-8)
    np.testing.assert_allclose(iso.cdf(s), chi5.cdf(s), rtol=1e-8)
    np.testing.assert_allclose(iso.sf(s), chi5.sf(s), rtol=1e-8)
    assert iso.sf(8.0) < 1e-40
    assert iso.mean == pytest.approx(chi5.mean(), rel=1e-12)


def test_k1_shell_gives_chi3_and_is_not_isotropic():
    law = sh.shear_law(scene_with(1))
    assert [m for _, m in law.groups] == [3]
    scale = math.sqrt(law.eigenvalues[0])
    chi3 = stats.chi(3, scale=scale)
    s = np.linspace(0.05, 4.0, 30)
    np.testing.assert_allclose(law.pdf(s), chi3.pdf(s), rtol=1e-10)
    np.testing.assert_allclose(law.sf(s), chi3.sf(s), rtol=1e-10)
    assert law.isotropy_ratio == pytest.approx(0.0, abs=1e-12)  # S_xx = 0 on this shell
    assert abs(law.isotropy_ratio - 4.0 / 3.0) > 1.0


def test_cubic_mode_sets_have_two_eigenvalue_groups():
    for kmax2 in (2, 3, 6, 12):
        law = sh.shear_law(scene_with(kmax2))
        assert [m for _, m in law.groups] == [2, 3]
        # diagonal (E_g, m = 2) and off-diagonal (T_2g, m = 3) groups: Var(S_xx) = mu_e / 3,
        # Var(S_xy) = mu_t / 4, so the isotropy ratio is (4/3) mu_e / mu_t
        mu_e, mu_t = law.groups[0][0], law.groups[1][0]
        assert law.isotropy_ratio == pytest.approx(4.0 / 3.0 * mu_e / mu_t, rel=1e-10)
        assert law.isotropy_ratio < 0.5


def test_sf_in_the_tail_against_independent_convolution(law):
    """S^2 = mu_e chi^2_2 + mu_t chi^2_3 and chi^2_2 / 2 is exponential:
    sf(s) = int_0^inf e^-u P(mu_t chi^2_3 > s^2 - 2 mu_e u) du."""
    (mu_e, me), (mu_t, mt) = law.groups
    assert (me, mt) == (2, 3)

    def sf_ref(s):
        x = s * s
        u_end = x / (2 * mu_e)
        def f(u):
            return math.exp(-u) * stats.chi2.sf((x - 2 * mu_e * u) / mu_t, 3)

        head = integrate.quad(f, 0, u_end, epsabs=0, epsrel=1e-12, limit=200)[0]
        return head + math.exp(-u_end)

    for s in (0.3, 1.0, 2.5, 4.0, 5.5, 7.0):
        assert law.sf(s) == pytest.approx(sf_ref(s), rel=1e-9)
    assert 1e-33 < law.sf(7.0) < 1e-30


def test_law_consistency(law):
    s = np.linspace(0.02, 5.0, 60)
    np.testing.assert_allclose(law.cdf(s) + law.sf(s), 1.0, rtol=1e-14)
    lower = law.cdf(s) < 0.5      # differentiate whichever of cdf, sf is small

    def deriv(h):
        d_cdf = (law.cdf(s + h) - law.cdf(s - h)) / (2 * h)
        d_sf = (law.sf(s - h) - law.sf(s + h)) / (2 * h)
        return np.where(lower, d_cdf, d_sf)

    h = 2e-4 * s
    richardson = (4 * deriv(h / 2) - deriv(h)) / 3
    np.testing.assert_allclose(richardson, law.pdf(s), rtol=1e-8)
    assert integrate.quad(law.pdf, 0, np.inf, epsabs=0, epsrel=1e-12)[0] == pytest.approx(
        1.0, rel=1e-10)
    p = np.array([1e-12, 1e-3, 0.2, 0.5, 0.8, 0.999])
    np.testing.assert_allclose(law.cdf(law.quantile(p)), p, rtol=1e-11)
    q = np.array([1e-3, 1e-12, 1e-30])
    np.testing.assert_allclose(law.sf(law.isf(q)), q, rtol=1e-11)
    assert law.cdf(0.0) == 0.0 and law.sf(0.0) == 1.0 and law.pdf(0.0) == 0.0
    assert law.rms == pytest.approx(math.sqrt(law.eigenvalues.sum()), rel=1e-15)


def test_covariance_inputs_round_trip(law):
    again = sh.shear_law_from_covariance(law.strain_covariance6)
    np.testing.assert_allclose(again.eigenvalues, law.eigenvalues, rtol=1e-12)
    np.testing.assert_allclose(again.strain_covariance, law.strain_covariance, rtol=1e-12,
                               atol=1e-15)
    with pytest.raises(ValueError):
        sh.shear_law_from_covariance(np.eye(3))


# ----------------------------------------------------------------------------- random fields
def random_field_strain(scene, n, seed):
    """Strain at one uniform random point of each of n independent stationary fields, built
    with the engine's conventions independently of `random_amplitudes`."""
    m = sh.flow_modes(scene)
    rng = np.random.default_rng(seed)
    shape = (n, m.M, 3)
    v = np.sqrt(m.E / 2.0)[None, :, None] * (rng.standard_normal(shape)
                                             + 1j * rng.standard_normal(shape))
    kk = m.k / np.linalg.norm(m.k, axis=1)[:, None]
    u_hat = v - kk[None] * np.einsum("nmc,mc->nm", v, kk)[..., None]
    x = rng.uniform(0.0, m.L, (n, 3))
    _, grad = md.strain_from_modes(m.k, u_hat, m.L, x)
    return 0.5 * (grad + grad.transpose(0, 2, 1)), grad


@pytest.mark.parametrize("kmax2", [None, 6])
def test_law_against_random_flow_fields(kmax2):
    scene = PAPER if kmax2 is None else scene_with(kmax2)
    law = sh.shear_law(scene)
    S_ij, grad = random_field_strain(scene, 40_000, seed=11 + (kmax2 or 0))
    np.testing.assert_allclose(np.trace(grad, axis1=1, axis2=2), 0.0, atol=1e-12)
    S = np.sqrt(2.0 * (S_ij * S_ij).sum((1, 2)))
    se = S.std(ddof=1) / math.sqrt(S.size)
    assert abs(S.mean() - law.mean) < 4 * se
    assert stats.kstest(S, law.cdf).pvalue > 1e-3
    # isotropy ratio, delta-method standard error
    a = np.mean([S_ij[:, i, i] ** 2 for i in range(3)], 0)
    b = np.mean([S_ij[:, i, j] ** 2 for i, j in ((0, 1), (0, 2), (1, 2))], 0)
    r = a.mean() / b.mean()
    cov = np.cov(a, b) / a.size
    var_r = r * r * (cov[0, 0] / a.mean() ** 2 + cov[1, 1] / b.mean() ** 2
                     - 2 * cov[0, 1] / (a.mean() * b.mean()))
    assert abs(r - law.isotropy_ratio) < 4 * math.sqrt(var_r)
    # the full covariance, component by component
    emp = np.einsum("nij,nlm->ijlm", S_ij, S_ij) / S_ij.shape[0]
    sd = np.sqrt(np.einsum("ijij,lmlm->ijlm", law.strain_covariance,
                           law.strain_covariance) * 2 / S_ij.shape[0]) + 1e-12
    assert np.all(np.abs(emp - law.strain_covariance) < 5 * sd)


def test_random_amplitudes_follow_the_conventions():
    m = sh.flow_modes(PAPER)
    u = md.random_amplitudes(m, np.random.default_rng(3), 20_000)
    assert u.shape == (20_000, m.M, 3)
    np.testing.assert_allclose(np.einsum("nmc,mc->nm", u, m.k.astype(float)), 0, atol=1e-12)
    # E|u_k|^2 = E tr P = 2 E, and circular: E[u u^T] = 0
    e2 = (np.abs(u) ** 2).sum(-1).mean(0)
    np.testing.assert_allclose(e2 / (2 * m.E), 1.0, atol=4 * math.sqrt(0.5 / 20_000))
    assert np.abs((u * u).sum(-1).mean(0)).max() < 0.05 * m.E.max()
    x = np.random.default_rng(4).uniform(0, m.L, (20_000, 3))
    vel, _ = md.strain_from_modes(m.k, u, m.L, x)
    emp = vel.T @ vel / vel.shape[0]
    np.testing.assert_allclose(emp, md.velocity_covariance(m.k, m.E), atol=0.05 * emp[0, 0])


def test_strain_from_modes_gradient_and_divergence():
    m = sh.flow_modes(scene_with(6))
    rng = np.random.default_rng(5)
    u_hat = md.random_amplitudes(m, rng)
    x = rng.uniform(0, m.L, (7, 3))
    u, grad = md.strain_from_modes(m.k, u_hat, m.L, x)
    h = 1e-6
    for j in range(3):
        dx = np.zeros(3)
        dx[j] = h
        up, _ = md.strain_from_modes(m.k, u_hat, m.L, x + dx)
        dn, _ = md.strain_from_modes(m.k, u_hat, m.L, x - dx)
        np.testing.assert_allclose((up - dn) / (2 * h), grad[:, :, j], atol=1e-8)
    np.testing.assert_allclose(np.trace(grad, axis1=1, axis2=2), 0, atol=1e-13)
    # periodic in L
    u2, _ = md.strain_from_modes(m.k, u_hat, m.L, x + m.L * np.array([1, -2, 3]))
    np.testing.assert_allclose(u2, u, atol=1e-12)
    # a single mode by hand
    k = np.array([[1, 2, 0]])
    a = np.array([[2.0 - 1.0j, -1.0 + 0.5j, 0.3j]])
    xx = np.array([[0.3, 0.1, 0.7]])
    uu, gg = md.strain_from_modes(k, a, 4.0, xx)
    ph = np.exp(1j * 2 * np.pi * (xx @ k.T) / 4.0)[0, 0]
    np.testing.assert_allclose(uu[0], 2 * (a[0] * ph).real)
    kap = 2 * np.pi * k[0] / 4.0
    np.testing.assert_allclose(gg[0], 2 * (1j * np.outer(a[0] * ph, kap)).real)


def test_exact_sampling(law):
    rng = np.random.default_rng(7)
    assert stats.kstest(law.sample(50_000, rng), law.cdf).pvalue > 1e-3
    S_ij = law.sample_strain(50_000, rng)
    np.testing.assert_allclose(np.trace(S_ij, axis1=1, axis2=2), 0, atol=1e-12)
    S = np.sqrt(2 * (S_ij**2).sum((1, 2)))
    assert stats.kstest(S, law.cdf).pvalue > 1e-3


# ----------------------------------------------------------------------------- collisions
def test_collision_weighted_law(law):
    cw = law.collision_weighted
    assert integrate.quad(cw.pdf, 0, np.inf, epsabs=0, epsrel=1e-12)[0] == pytest.approx(
        1.0, rel=1e-10)
    assert cw.weights.sum() == pytest.approx(1.0, rel=1e-12)
    assert cw.mean == pytest.approx(law.mean_square / law.mean, rel=1e-12)
    assert cw.mean_square == pytest.approx(law.moment(3.0) / law.mean, rel=1e-12)
    s = np.linspace(0.05, 6.0, 25)
    np.testing.assert_allclose(cw.pdf(s), s * law.pdf(s) / law.mean, rtol=1e-11)
    ref = [integrate.quad(lambda t: t * law.pdf(t), v, np.inf, epsabs=0, epsrel=1e-12)[0]
           for v in s[::4]]
    np.testing.assert_allclose(cw.sf(s[::4]), np.array(ref) / law.mean, rtol=1e-9)
    np.testing.assert_allclose(cw.cdf(s) + cw.sf(s), 1.0, rtol=1e-14)
    p = np.array([0.01, 0.5, 0.99])
    np.testing.assert_allclose(cw.cdf(cw.quantile(p)), p, rtol=1e-11)
    assert stats.kstest(cw.sample(30_000, np.random.default_rng(8)), cw.cdf).pvalue > 1e-3


# ----------------------------------------------------------------------------- crossing
def kibble_two_groups(law, s_c, rho, nmax=60, nr=500):
    """Independent reference: Kibble's series for both groups (J, K), each term's cdf by
    Ruben's series in N. Practical only for moderate rho."""
    (mu1, m1), (mu2, m2) = law.groups
    s2 = 1 - rho * rho
    J = np.arange(nmax)[:, None, None]
    K = np.arange(nmax)[None, :, None]
    N = np.arange(nr)[None, None, :]

    def nb(k, r, q):        # P(k) of NB with r successes, failure prob q
        return np.exp(special.gammaln(r + k) - special.gammaln(r) - special.gammaln(k + 1)
                      + r * np.log1p(-q) + k * np.log(q))

    g = 1 - mu1 / mu2
    wN = nb(N, m2 / 2 + K, g)
    y = s_c**2 / (2 * mu1 * s2)
    a = (m1 + m2) / 2 + J + K + N
    A = (wN * special.gammainc(a, y)).sum(-1)
    B = (wN * special.gammaincc(a, y)).sum(-1)
    w = nb(J[..., 0], m1 / 2, rho**2) * nb(K[..., 0], m2 / 2, rho**2)
    return float((w * A * B).sum())


def test_crossing_limits(law, iso):
    s = np.array([0.2, 0.7, 1.5, 3.0, 5.0])
    for L in (law, iso):
        np.testing.assert_allclose(cr.crossing_probability(L, s, 0.0), L.cdf(s) * L.sf(s),
                                   rtol=1e-8)
        np.testing.assert_array_equal(cr.crossing_probability(L, s, 1.0), 0.0)
        near = cr.crossing_probability(L, s, 1 - 1e-14)
        assert np.all(near < 1e-5 * L.cdf(s) * L.sf(s))
    assert cr.crossing_probability(law, 0.0, 0.5) == 0.0
    with pytest.raises(ValueError):
        cr.crossing_probability(law, 1.0, 1.5)


def test_crossing_two_group_code_against_exact_isotropic_series():
    """The two-group quadrature on an isotropic law split into groups (2, 3) reproduces
    Kibble's one-group series, in the bulk and deep in the tail."""
    mu = 0.3
    for rho in (0.2, 0.9, math.exp(-0.01), math.exp(-1e-4)):
        s2 = (1 - rho) * (1 + rho)
        for s_c in (0.1, 0.8, 2.0, 4.0, 6.0):
            exact = cr._crossing_one_group(s_c**2, rho, s2, mu, 5)
            quad = cr._crossing_two_groups(s_c**2, rho, s2, [(mu, 2), (mu, 3)])
            assert quad == pytest.approx(exact, rel=1e-6)


@pytest.mark.parametrize("s_c", [0.4, 1.2, 3.5])
def test_crossing_against_two_group_kibble_series(law, s_c):
    ref = kibble_two_groups(law, s_c, 0.5)
    assert cr.crossing_probability(law, s_c, 0.5) == pytest.approx(ref, rel=1e-7)


def test_crossing_against_monte_carlo_of_the_pair(law):
    rng = np.random.default_rng(12)
    n = 1_000_000
    s_c = np.array([0.4, 1.0, 1.8, 2.6])
    for rho in (0.3, math.exp(-0.01)):
        X = law.sample_strain(n, rng)
        Y = law.sample_strain(n, rng)
        Z = rho * X + math.sqrt(1 - rho * rho) * Y
        S1 = np.sqrt(2 * (X**2).sum((1, 2)))
        S2 = np.sqrt(2 * (Z**2).sum((1, 2)))
        emp = np.array([np.mean((S1 <= c) & (S2 > c)) for c in s_c])
        P = cr.crossing_probability(law, s_c, rho)
        assert np.all(np.abs(emp - P) < 4 * np.sqrt(P * (1 - P) / n))


def test_crossing_rate_grows_like_h_to_minus_half(law, iso):
    s_c = np.array([0.5, 1.0, 2.0, 4.0])
    for L in (law, iso):
        A = cr.crossing_coefficient(L, s_c)
        dev = []
        for h in (1e-2, 1e-3, 1e-4, 1e-5):
            rho = math.exp(-h)
            P = cr.crossing_probability(L, s_c, rho)
            dev.append(P / (A * math.sqrt(1 - rho * rho)) - 1)
        dev = np.abs(np.array(dev))
        # leading-order coefficient A, relative correction O(1 - rho^2) = O(h)
        assert np.all(dev[-1] < 1e-4)
        ratio = dev[:-1] / dev[1:]
        assert np.all((ratio > 8.0) & (ratio < 12.0))      # a factor 10 per decade of h
        # hence rate = P / h ~ h^(-1/2): local log-log slope of P against h is 1/2
        P3 = cr.crossing_probability(L, s_c, math.exp(-1e-4))
        P4 = cr.crossing_probability(L, s_c, math.exp(-1e-5))
        np.testing.assert_allclose(np.log10(P3 / P4), 0.5, atol=0.01)
    # one group: A = f_S(s_c) sqrt(mu / 2 pi)
    mu = iso.groups[0][0]
    np.testing.assert_allclose(cr.crossing_coefficient(iso, s_c),
                               iso.pdf(s_c) * math.sqrt(mu / (2 * math.pi)), rtol=1e-14)


# ----------------------------------------------------------------------------- correlation times
def iso_corr_exact(iso, rho):
    """Kibble: E[S S'] = sum_K NB(K; 5/2, rho^2) (E[S | K])^2."""
    mu, m = iso.groups[0]
    s2 = 1 - rho * rho
    K = np.arange(4000.0)
    lw = (special.gammaln(m / 2 + K) - special.gammaln(m / 2) - special.gammaln(K + 1)
          + m / 2 * np.log(s2) + 2 * K * np.log(rho))
    mk = np.sqrt(2 * mu * s2) * np.exp(special.gammaln(K + (m + 1) / 2)
                                       - special.gammaln(K + m / 2))
    return (np.sum(np.exp(lw) * mk * mk) - iso.mean**2) / (iso.mean_square - iso.mean**2)


def test_shear_autocorrelation_and_time(iso, law):
    for rho in (0.05, 0.4, 0.8, 0.97):
        assert cr.shear_autocorrelation(iso, rho) == pytest.approx(iso_corr_exact(iso, rho),
                                                                   rel=1e-9)
    assert cr.shear_autocorrelation(law, 1.0) == pytest.approx(1.0, rel=1e-9)
    assert abs(cr.shear_autocorrelation(law, 0.0)) < 1e-12
    tau_ref = integrate.quad(lambda t: iso_corr_exact(iso, math.exp(-t)), 1e-12, 60,
                             epsabs=1e-12, limit=200)[0]
    assert cr.shear_correlation_time(iso, tau_f=2.0) == pytest.approx(2 * tau_ref, rel=1e-6)
    # S is even in the Gaussian strain: only even Wiener chaoses, Corr <= rho^2, tau_S <= 1/2
    tau = cr.shear_correlation_time(law)
    assert 0.45 < tau < 0.5


def test_exceedance_correlation_time(iso):
    s_c = np.array([0.7, 2.0])
    got = cr.exceedance_correlation_time(iso, s_c)
    norm = iso.sf(s_c) * iso.cdf(s_c)
    for g, c, nrm in zip(got, s_c, norm):
        def f(t, c=c, nrm=nrm):
            return 1 - cr.crossing_probability(iso, c, math.exp(-t)) / nrm

        t0 = 1e-6     # below t0: 1 - A sqrt(2 t) / nrm to leading order
        A = cr.crossing_coefficient(iso, c)
        head = t0 - A / nrm * math.sqrt(2.0) * (2.0 / 3.0) * t0**1.5
        ref = head + integrate.quad(f, t0, 40, epsabs=1e-10, limit=200,
                                    points=[1e-4, 1e-2, 1.0])[0]
        assert g == pytest.approx(ref, rel=1e-5)
