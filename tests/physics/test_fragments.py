"""Fragment laws (Eq. 19, uniform rule; docs/physics.md#fragment-sizes): sum rules, hand and
analytic values, independent brute-force evaluations, and the Numba samplers against the exact
laws."""

import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import integrate, stats

from compare.base.scene import load_scene
from compare.physics import fragments as fr
from particle_model import sampling

RULES = ("large_scale", "erosion", "uniform")
LAWS = [(rule, pre) for rule in RULES for pre in ("volume", "printed")]
P_MIN = 1e-3  # goodness-of-fit threshold (fixed seeds: the outcome is deterministic)


def pooled_chisquare(observed, expected, min_expected=5.0):
    """chi-square p-value after merging neighbouring bins until each expects >= min_expected."""
    observed = np.asarray(observed, dtype=float)
    expected = np.asarray(expected, dtype=float) * observed.sum() / np.sum(expected)
    obs, exp, o, e = [], [], 0.0, 0.0
    for oi, ei in zip(observed, expected):
        o, e = o + oi, e + ei
        if e >= min_expected:
            obs.append(o)
            exp.append(e)
            o, e = 0.0, 0.0
    if obs:
        obs[-1] += o
        exp[-1] += e
    if len(obs) < 2:
        return 1.0
    return stats.chisquare(obs, exp).pvalue


# -- parameters ------------------------------------------------------------------------
def test_cap_fraction_values():
    assert fr.cap_fraction(0.0) == pytest.approx(0.5, abs=1e-15)
    assert round(fr.cap_fraction(0.6), 3) == 0.104
    assert fr.cap_fraction(0.0, "printed") == pytest.approx(8.0 / 9.0, abs=1e-15)
    assert fr.cap_fraction(0.6, "printed") == pytest.approx(0.185, abs=5e-4)
    z = np.linspace(0.0, 0.99, 7)
    assert np.allclose(fr.cap_fraction(z), 0.75 * (2 / 3 - z + z**3 / 3), rtol=1e-12)
    assert np.allclose(fr.cap_fraction(z, "printed"), 4 / 3 * (2 / 3 - z + z**3 / 3), rtol=1e-12)


def test_unknown_prefactor_and_rule_name_the_options():
    with pytest.raises(ValueError, match="'volume', 'printed'"):
        fr.cap_fraction(0.0, "typo")
    with pytest.raises(ValueError, match="'large_scale', 'erosion', 'uniform'"):
        fr.law_parameters("shatter")
    with pytest.raises(ValueError, match="zeta"):
        fr.law_parameters("erosion", zeta=1.0)
    with pytest.raises(ValueError, match="sigma"):
        fr.law_parameters("erosion", sigma=0.0)


def test_law_parameters_defaults_and_scene():
    assert fr.law_parameters("large_scale") == (fr.GAUSSIAN, 0.5, 0.2)
    code, c, sigma = fr.law_parameters("erosion")
    assert code == fr.GAUSSIAN and round(c, 3) == 0.104 and sigma == 0.2
    assert fr.law_parameters("uniform")[0] == fr.UNIFORM
    scene = load_scene("paper").updated({"aggregates.rule": "erosion", "aggregates.sigma_F": 0.3})
    assert fr.law_parameters_from_scene(scene) == fr.law_parameters("erosion", sigma=0.3)


# -- sum rules -------------------------------------------------------------------------
@pytest.mark.parametrize("rule,prefactor", LAWS)
@pytest.mark.parametrize("a", [2, 3, 5, 17, 100, 1001])
def test_sum_rules(rule, prefactor, a):
    p = fr.fragment_pmf(a, rule, prefactor=prefactor)
    assert p.shape == (a - 1,) and np.all(p >= 0)
    assert p.sum() == pytest.approx(1.0, abs=1e-13)
    k = np.arange(1, a)
    b = fr.daughter_kernel(a, rule, prefactor=prefactor)
    assert (k * b).sum() == pytest.approx(a, rel=1e-13)
    assert b.sum() == pytest.approx(2.0, rel=1e-13)
    for m in (1, 3, a // 2 + 1):
        E = fr.cascade_counts(a, m, rule, prefactor=prefactor)
        assert (np.arange(1, a + 1) * E).sum() == pytest.approx(a, rel=1e-12)
        assert np.all(E[m:] == 0.0)


@settings(max_examples=40, deadline=None)
@given(a=st.integers(2, 3000), zeta=st.floats(0.0, 0.99), sigma=st.floats(1e-3, 10.0),
       rule=st.sampled_from(RULES), prefactor=st.sampled_from(("volume", "printed")))
def test_sum_rules_property(a, zeta, sigma, rule, prefactor):
    kw = dict(zeta=zeta, sigma=sigma, prefactor=prefactor)
    p = fr.fragment_pmf(a, rule, **kw)
    assert np.all(p >= 0) and p.sum() == pytest.approx(1.0, abs=1e-12)
    b = fr.daughter_kernel(a, rule, **kw)
    assert (np.arange(1, a) * b).sum() == pytest.approx(a, rel=1e-12)
    j = np.array([0, 1, a // 3, a - 2, a - 1])
    assert np.allclose(fr.fragment_cdf(a, j, rule, **kw), np.r_[0.0, np.cumsum(p)][j],
                       rtol=1e-11, atol=1e-14)


def test_single_primary_has_no_split():
    assert fr.fragment_pmf(1, "erosion").shape == (0,)
    assert np.array_equal(fr.cascade_counts(1, 1, "erosion"), [1.0])


# -- the exact law against independent evaluations --------------------------------------
def brute_force_pmf(a, c, sigma):
    """Integrate the normal density of c + xi over each rounding interval, then normalise."""
    dens = stats.norm(c, sigma).pdf
    mass = [integrate.quad(dens, (j - 0.5) / a, (j + 0.5) / a, epsabs=0, epsrel=1e-12)[0]
            for j in range(1, a)]
    z = integrate.quad(dens, 0.5 / a, (a - 0.5) / a, epsabs=0, epsrel=1e-12,
                       points=[c] if 0.5 / a < c < (a - 0.5) / a else None, limit=200)[0]
    return np.array(mass) / z


@pytest.mark.parametrize("a", [2, 3, 5, 50, 400])
@pytest.mark.parametrize("rule,zeta,sigma", [("large_scale", None, 0.2), ("erosion", None, 0.2),
                                             ("erosion", None, 0.02), ("erosion", 0.9, 0.05)])
def test_pmf_against_quadrature(a, rule, zeta, sigma):
    code, c, sigma = fr.law_parameters(rule, zeta=zeta, sigma=sigma)
    p = fr.fragment_pmf(a, rule, zeta=zeta, sigma=sigma)
    ref = brute_force_pmf(a, c, sigma)
    # full relative precision, including tail entries down to ~1e-300
    big = ref > 1e-290
    assert np.allclose(p[big], ref[big], rtol=1e-9, atol=0.0)


def test_pmf_tail_is_not_lost_to_cancellation():
    # sigma = 0.03 erosion at a = 50: the last entry is ~1e-183 (Phi differences give 0)
    p = fr.fragment_pmf(50, "erosion", sigma=0.03)
    assert np.all(p > 0)
    assert p[-1] < 1e-180
    ref = brute_force_pmf(50, fr.cap_fraction(0.6), 0.03)
    assert np.allclose(p, ref, rtol=1e-9, atol=0.0)


def literal_rule_numpy(a, c, sigma, size, rng):
    """Eq. 19 as the paper states it, with numpy's RNG: draw, round, redraw if out of range."""
    out = np.zeros(size, dtype=np.int64)
    todo = np.arange(size)
    while todo.size:
        a1 = np.floor((c + rng.normal(0.0, sigma, todo.size)) * a + 0.5).astype(np.int64)
        ok = (a1 >= 1) & (a1 <= a - 1)
        out[todo[ok]] = a1[ok]
        todo = todo[~ok]
    return out


@pytest.mark.parametrize("a,rule,prefactor", [(3, "erosion", "volume"),
                                              (5, "large_scale", "printed"),
                                              (50, "erosion", "volume"),
                                              (400, "large_scale", "volume")])
def test_pmf_against_literal_numpy_monte_carlo(a, rule, prefactor):
    code, c, sigma = fr.law_parameters(rule, prefactor=prefactor)
    draws = literal_rule_numpy(a, c, sigma, 40_000, np.random.default_rng(11))
    observed = np.bincount(draws, minlength=a)[1:]
    assert pooled_chisquare(observed, fr.fragment_pmf(a, rule, prefactor=prefactor)) > P_MIN


def test_uniform_pmf():
    assert np.allclose(fr.fragment_pmf(7, "uniform"), 1 / 6)


def test_erosion_fragments_average_a_fifth():
    # the redraw truncates the normal at 0: mean fraction c + sigma phi(alpha)/(...) ~ 0.204
    a = 1000
    code, c, sigma = fr.law_parameters("erosion")
    mean_fraction = (np.arange(1, a) * fr.fragment_pmf(a, "erosion")).sum() / a
    continuum = stats.truncnorm(-c / sigma, (1 - c) / sigma, loc=c, scale=sigma).mean()
    assert mean_fraction == pytest.approx(continuum, abs=2e-3)
    assert 0.19 < mean_fraction < 0.22  # about 0.2 a, not the 0.1 a of the untruncated law


# -- cdf and section probabilities ------------------------------------------------------
@pytest.mark.parametrize("rule", RULES)
def test_cdf_matches_cumulative_pmf(rule):
    a = 237
    p = fr.fragment_pmf(a, rule)
    j = np.array([-3.0, 0.0, 0.99, 1.0, 1.5, 17.2, 118.0, 235.9, 236.0, 500.0])
    want = np.r_[0.0, np.cumsum(p)][np.clip(np.floor(j), 0, a - 1).astype(int)]
    assert np.allclose(fr.fragment_cdf(a, j, rule), want, rtol=1e-12, atol=1e-15)
    lo, hi = np.array([3.0, 10.0, 100.0]), np.array([9.0, 200.0, 236.0])
    want = [p[int(x):int(y)].sum() for x, y in zip(lo, hi)]
    assert np.allclose(fr.fragment_interval(a, lo, hi, rule), want, rtol=1e-12)


def test_section_tail_keeps_relative_precision():
    a = 400
    p = fr.fragment_pmf(a, "erosion", sigma=0.05)
    tail = fr.fragment_interval(a, 300, a, "erosion", sigma=0.05)
    assert 0 < tail < 1e-30  # far below round-off of 1 - cdf
    assert tail == pytest.approx(p[300:].sum(), rel=1e-12)


def test_cdf_at_huge_sizes_is_the_continuum_law():
    a = 10**7
    x = np.linspace(0.0, 1.0, 101)
    for rule in ("large_scale", "erosion"):
        code, c, sigma = fr.law_parameters(rule)
        F = fr.fragment_cdf(a, x * a, rule)
        cont = stats.truncnorm(-c / sigma, (1 - c) / sigma, loc=c, scale=sigma).cdf(x)
        assert np.all(np.diff(F) >= 0) and F[0] == 0.0 and F[-1] == 1.0
        assert np.allclose(F, cont, atol=1e-6)
    # large_scale is symmetric: P(a1 <= a/2 - 1) = P(a1 >= a/2 + 1)
    lo = fr.fragment_cdf(a, a / 2 - 1, "large_scale")
    hi = fr.fragment_interval(a, a / 2, a, "large_scale")
    assert lo == pytest.approx(hi, rel=1e-12)


def test_cdf_rejects_sizes_below_two():
    with pytest.raises(ValueError, match="integers >= 2"):
        fr.fragment_cdf(1, 0, "erosion")


# -- daughter matrix -------------------------------------------------------------------
@pytest.mark.parametrize("rule", RULES)
def test_daughter_matrix_columns_are_daughter_kernels(rule):
    K = 300
    D = fr.daughter_matrix(K, rule, block=64)
    assert D.shape == (K, K) and np.all(D[:, 0] == 0)
    for n in (2, 3, 64, 65, 129, 300):
        col = np.zeros(K)
        col[: n - 1] = fr.daughter_kernel(n, rule)
        assert np.allclose(D[:, n - 1], col, rtol=1e-13, atol=0)
    k = np.arange(1, K + 1)
    assert np.allclose(k @ D, np.r_[0, k[1:]], rtol=1e-13)


# -- cascades --------------------------------------------------------------------------
def test_cascade_hand_values():
    for rule in RULES:
        assert np.allclose(fr.cascade_counts(3, 1, rule), [3, 0, 0], rtol=1e-14, atol=0)
        assert np.allclose(fr.cascade_counts(4, 1, rule), [4, 0, 0, 0], rtol=1e-14, atol=0)
        assert np.array_equal(fr.cascade_counts(6, 6, rule), [0, 0, 0, 0, 0, 1.0])
    # uniform, a = 4, m = 2: (1,3) and (3,1) give {1,1,2}, (2,2) gives {2,2}
    assert np.allclose(fr.cascade_counts(4, 2, "uniform"), [4 / 3, 4 / 3, 0, 0], rtol=1e-14)
    # Gaussian, a = 4, m = 2: the 3 always gives {1, 2}
    P1, P2, P3 = fr.fragment_pmf(4, "erosion")
    want = [2 * (P1 + P3), (P1 + P3) + 2 * P2, 0, 0]
    assert np.allclose(fr.cascade_counts(4, 2, "erosion"), want, rtol=1e-14)


def test_uniform_cascade_analytic():
    # uniform rule: E_m(a, k) = 2a / (m (m + 1)) for every k <= m, a > m
    for m in (1, 7, 40):
        T = fr.cascade_table(150, m, "uniform", compact=True)
        a = np.arange(m + 1, 151)
        assert np.allclose(T[m:], (2 * a / (m * (m + 1)))[:, None], rtol=1e-12)
        assert np.allclose(fr.mean_fragments_per_event(a, m, "uniform"), 2 * a / (m + 1),
                           rtol=1e-12)


def naive_cascade(amax, m, rule):
    """E_m(a, .) by the recursion of docs/physics.md#cascade-and-placement, one size at a time."""
    E = np.zeros((amax + 1, amax + 1))
    for a in range(1, amax + 1):
        if a <= m:
            E[a, a] = 1.0
        else:
            b = fr.daughter_kernel(a, rule)
            E[a] = b @ E[1:a]
    return E[1:, 1:]


@pytest.mark.parametrize("rule", RULES)
@pytest.mark.parametrize("m", [7, 150, 400])
def test_cascade_table_against_naive_recursion(rule, m):
    amax = 300
    T = fr.cascade_table(amax, m, rule)
    assert T.shape == (amax, amax)
    assert np.allclose(T, naive_cascade(amax, m, rule), rtol=1e-11, atol=1e-13)
    assert np.allclose(fr.cascade_table(amax, m, rule, compact=True), T[:, : min(m, amax)])
    for a in (1, 8, 200, 300):
        assert np.allclose(fr.cascade_counts(a, m, rule), T[a - 1, :a], rtol=1e-13, atol=1e-15)


def test_cascade_table_3000_mass():
    T = fr.cascade_table(3000, 100, "erosion", compact=True)
    k = np.arange(1, 101)
    assert np.allclose(T @ k, np.arange(1, 3001), rtol=1e-12)


@pytest.mark.parametrize("a,m,rule", [(50, 5, "large_scale"), (400, 10, "large_scale"),
                                      (400, 40, "erosion"), (120, 7, "uniform")])
def test_cascade_counts_against_monte_carlo(a, m, rule):
    n = 6000
    draws = sampling.draw_cascades(a, m, rule, size=n, seed=2024)
    counts = draws.size_counts()
    assert np.all(counts.sum(axis=1) == draws.n_fragments)
    assert np.all(counts @ np.arange(1, a + 1) == a)
    E = fr.cascade_counts(a, m, rule)
    frequent = E * n >= 20
    mean, sem = counts.mean(axis=0), counts.std(axis=0, ddof=1) / np.sqrt(n)
    assert np.all(np.abs(mean - E)[frequent] <= 4.5 * sem[frequent])
    rare = counts[:, ~frequent].sum(axis=1)
    if E[~frequent].sum() * n >= 5:
        assert abs(rare.mean() - E[~frequent].sum()) <= 4.5 * rare.std(ddof=1) / np.sqrt(n)
    else:
        assert rare.sum() <= 5 + 5 * np.sqrt(5)


def test_sample_cascade_buffers_replay_to_the_parent():
    code, c, sigma = fr.law_parameters("erosion")
    a, m = 500, 12
    bufs = [np.full(a, -7, dtype=np.int64) for _ in range(4)]
    sampling.seed_numba(5)
    for _ in range(20):
        n = sampling.sample_cascade(a, m, code, c, sigma, *bufs)
        sizes, parent, s1, s2 = (b[:n].copy() for b in bufs)
        assert parent[0] == -1 and np.all(sizes <= m) and sizes.sum() == a
        assert np.all(parent[1:] < np.arange(1, n)) and np.all(parent[1:] >= 0)
        for i in range(n - 1, 0, -1):  # undo splits, latest first
            assert sizes[i] == s2[i] and sizes[parent[i]] == s1[i]
            sizes[parent[i]] += sizes[i]
            sizes[i] = 0
        assert sizes[0] == a
    assert sampling.sample_cascade(5, 5, code, c, sigma, *bufs) == 1 and bufs[0][0] == 5
    with pytest.raises(ValueError):
        sampling.sample_cascade(a + 1, m, code, c, sigma, *bufs)


# -- fragments per event ---------------------------------------------------------------
def test_fragments_per_event_hand_values():
    assert np.allclose(fr.fragments_per_event_pmf(4, 2, "uniform"), [0, 1 / 3, 2 / 3, 0])
    P1, P2, P3 = fr.fragment_pmf(4, "large_scale")
    assert np.allclose(fr.fragments_per_event_pmf(4, 2, "large_scale"), [0, P2, P1 + P3, 0])
    assert np.array_equal(fr.fragments_per_event_pmf(9, 9, "erosion"), np.eye(9)[0])
    assert np.allclose(fr.fragments_per_event_pmf(9, 1, "erosion"), np.eye(9)[8])


@pytest.mark.parametrize("rule", RULES)
def test_fragments_per_event_sums_and_mean(rule):
    a, m = 300, 9
    exact = fr.fragments_per_event_pmf(a, m, rule, tol=0.0)
    q = fr.fragments_per_event_pmf(a, m, rule)
    assert exact.sum() == pytest.approx(1.0, abs=1e-12)
    assert np.allclose(q, exact, rtol=0, atol=1e-15)
    mean = fr.mean_fragments_per_event(a, m, rule)
    assert (np.arange(1, a + 1) * exact).sum() == pytest.approx(mean, rel=1e-12)
    assert mean == pytest.approx(fr.cascade_counts(a, m, rule).sum(), rel=1e-12)
    # truncation at nmax keeps the listed entries exact
    assert np.allclose(fr.fragments_per_event_pmf(a, m, rule, nmax=45, tol=0.0), exact[:45],
                       rtol=1e-12, atol=1e-300)


@pytest.mark.parametrize("rule", RULES)
def test_fragments_table_beyond_nmax_times_m_is_exactly_empty(rule):
    """N >= a / m (no fragment exceeds m): rows a > nmax m list nothing, and the table
    skips them; every listed entry is the untruncated one."""
    amax, m, nmax = 260, 6, 20
    full = fr.fragments_per_event_table(amax, m, rule, tol=0.0)
    cut = fr.fragments_per_event_table(amax, m, rule, nmax=nmax, tol=0.0)
    np.testing.assert_allclose(cut, full[:, :nmax], rtol=1e-12, atol=1e-300)
    assert not cut[nmax * m:].any() and not full[nmax * m:, :nmax].any()


@pytest.mark.parametrize("a,m,rule", [(60, 5, "large_scale"), (400, 30, "erosion"),
                                      (200, 11, "uniform")])
def test_fragments_per_event_against_monte_carlo(a, m, rule):
    draws = sampling.draw_cascades(a, m, rule, size=20_000, seed=77)
    observed = np.bincount(draws.n_fragments, minlength=a + 1)[1:]
    assert pooled_chisquare(observed, fr.fragments_per_event_pmf(a, m, rule)) > P_MIN


def test_fragments_per_event_mixture():
    a = 80
    q1 = fr.fragments_per_event_pmf(a, 5, "erosion")
    q2 = fr.fragments_per_event_pmf(a, 20, "erosion")
    mix = fr.fragments_per_event_mixture(a, [5, 20, 5], [1.0, 2.0, 1.0], "erosion")
    assert np.allclose(mix, 0.5 * q1 + 0.5 * q2, rtol=1e-13)


# -- samplers --------------------------------------------------------------------------
@pytest.mark.parametrize("rule,prefactor", LAWS)
@pytest.mark.parametrize("a", [3, 5, 50, 400])
def test_sampler_against_exact_pmf(rule, prefactor, a):
    draws = sampling.draw_first_fragments(a, rule, size=20_000, seed=1000 + a, prefactor=prefactor)
    assert draws.min() >= 1 and draws.max() <= a - 1
    observed = np.bincount(draws, minlength=a)[1:]
    assert pooled_chisquare(observed, fr.fragment_pmf(a, rule, prefactor=prefactor)) > P_MIN


def test_sampler_a2_and_uniform_range():
    assert np.all(sampling.draw_first_fragments(2, "erosion", size=200, seed=1) == 1)
    assert np.all(sampling.draw_first_fragments(2, "uniform", size=200, seed=1) == 1)


@pytest.mark.parametrize("a,zeta,sigma", [(50, 0.0, 5.0), (7, 0.0, 40.0), (4, 0.6, 0.015),
                                          (30, 0.97, 0.01)])
def test_sampler_fallback_draws_the_same_law(a, zeta, sigma):
    # here the redraw loop would accept less than MIN_ACCEPTANCE of its draws
    code, c, sigma = fr.law_parameters("erosion", zeta=zeta, sigma=sigma)
    lo, hi = (0.5 / a - c) / sigma, ((a - 0.5) / a - c) / sigma
    assert stats.norm.cdf(hi) - stats.norm.cdf(lo) < fr.MIN_ACCEPTANCE
    draws = sampling.draw_first_fragments(a, "erosion", zeta=zeta, sigma=sigma, size=20_000, seed=3)
    p = fr.fragment_pmf(a, "erosion", zeta=zeta, sigma=sigma)
    assert draws.min() >= 1 and draws.max() <= a - 1
    assert pooled_chisquare(np.bincount(draws, minlength=a)[1:], p) > P_MIN


@pytest.mark.parametrize("lo,hi", [(-0.3, 0.4), (-1.0, 5.0), (0.5, 3.0), (2.0, 2.1), (3.0, 50.0),
                                   (6.0, 6.5), (-8.0, -5.0), (-30.0, -29.0)])
def test_truncated_normal_is_exact(lo, hi):
    sampling.seed_numba(9)
    z = np.array([sampling.truncated_normal(lo, hi) for _ in range(20_000)])
    assert np.all((z >= lo) & (z < hi))
    assert stats.kstest(z, stats.truncnorm(lo, hi).cdf).pvalue > P_MIN


def test_samplers_are_deterministic_for_a_seed():
    one = sampling.draw_cascades(300, 10, "erosion", size=50, seed=4)
    two = sampling.draw_cascades(300, 10, "erosion", size=50, seed=4)
    assert np.array_equal(one.sizes, two.sizes)
    other = sampling.draw_cascades(300, 10, "erosion", size=50, seed=5)
    assert not np.array_equal(one.sizes, other.sizes)


# -- timing (reported figures) ---------------------------------------------------------
@pytest.mark.slow
@pytest.mark.parametrize("m", [10, 100, 1000])
def test_cascade_table_3000_timing(m):
    t0 = time.perf_counter()
    T = fr.cascade_table(3000, m, "large_scale")
    elapsed = time.perf_counter() - t0
    print(f"cascade_table(3000, {m}): {elapsed:.2f} s")
    assert np.allclose(T @ np.arange(1, 3001), np.arange(1, 3001), rtol=1e-12)


@pytest.mark.slow
def test_daughter_matrix_4000_timing():
    t0 = time.perf_counter()
    D = fr.daughter_matrix(4000, "erosion")
    print(f"daughter_matrix(4000): {time.perf_counter() - t0:.2f} s")
    k = np.arange(1, 4001)
    assert np.allclose(k @ D, np.r_[0, k[1:]], rtol=1e-12)
