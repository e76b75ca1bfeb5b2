"""Time statistics of the shear rate at a fixed point: threshold-crossing probability of the
time-sampled S (closure F3, docs/meanfield.md#f3-crossing), its small-lag coefficient, and the
correlation times of S and of its exceedances, all without Monte Carlo.

At a fixed point the strain is a vector OU process with component correlation
rho(t) = exp(-|t| / tau_f): the pair (S(0), S(t)) is (X, rho X + sqrt(1 - rho^2) Y) with X, Y
independent copies of the strain of `compare.physics.shear.ShearLaw`.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import special, stats

from compare.physics.chi import group_law
from compare.physics.shear import ShearLaw

__all__ = [
    "crossing_probability",
    "crossing_coefficient",
    "shear_autocorrelation",
    "shear_correlation_time",
    "exceedance_correlation_time",
]

_SQRT_2PI = math.sqrt(2.0 * math.pi)


def check_correlation(dt: float, tau_f: float) -> float:
    """rho = exp(-dt / tau_f): the correlation of the strain between two break-up checks
    dt apart (the particle engine checks every step)."""
    return math.exp(-dt / tau_f)


def _lag_parameter(rho):
    rho = float(rho)
    if not 0.0 <= rho <= 1.0:
        raise ValueError(f"rho = {rho!r} is out of range: must be in [0, 1]")
    return rho, (1.0 - rho) * (1.0 + rho)


def crossing_probability(law: ShearLaw, s_c, rho: float):
    """P(S_n <= s_c < S_{n+1}) for the strain sampled at lag h, rho = exp(-h / tau_f).

    The pair is (X, rho X + sqrt(1 - rho^2) Y), X, Y independent copies of the strain.
    Exact limits: rho = 0 gives cdf(s_c) sf(s_c); rho = 1 gives 0; as rho -> 1 it equals
    `crossing_coefficient(law, s_c) * sqrt(1 - rho^2) * (1 + O(1 - rho^2))`, so the rate
    crossing_probability / h grows like h^(-1/2) (sqrt(1 - rho^2) ~ sqrt(2 h / tau_f)).

    Deterministic, vectorised over s_c. Within an eigenvalue group of multiplicity m the
    squared radius is a squared Bessel (CIR) process, so:
      one group (isotropic, or the |k| = 1 shell): Kibble's bivariate gamma series, a sum of
        positive terms, exact to ~1e-12 relatively (for 1 - rho^2 < ~c / (2e6 mu) the group
        is split in two and treated as below);
      two groups (every cubic mode set): the time-1 radii (r_1, r_2) are integrated by Gauss
        rules graded toward the boundary S = s_c, the time-2 radius of group 1 by Gauss rules
        against its noncentral chi density, and group 2 in closed form (noncentral chi_3);
        relative accuracy ~1e-7 (tested against the exact series and a 2D Kibble sum).
    More than two distinct eigenvalues are not supported.
    """
    rho, s2 = _lag_parameter(rho)
    s_c = np.asarray(s_c, dtype=float)
    flat = s_c.reshape(-1)
    out = np.zeros(flat.shape)
    if s2 > 0:
        groups = law.groups
        for i, sc in enumerate(flat):
            if sc <= 0:
                continue
            c = sc * sc
            if len(groups) == 1:
                mu, m = groups[0]
                if c / (2.0 * mu * s2) <= _KIBBLE_MAX_SHAPE or m == 1:
                    out[i] = _crossing_one_group(c, rho, s2, mu, m)
                else:     # gamma functions of huge shape lose accuracy: split the group
                    m2 = 3 if m >= 4 else 1
                    out[i] = _crossing_two_groups(c, rho, s2, [(mu, m - m2), (mu, m2)])
            elif len(groups) == 2:
                out[i] = _crossing_two_groups(c, rho, s2, groups)
            else:
                raise ValueError(f"crossing_probability supports strain covariances with "
                                 f"at most two distinct eigenvalues (every cubic mode set "
                                 f"has at most two); this one has {len(groups)}")
    return out.reshape(s_c.shape) if s_c.ndim else float(out[0])


_KIBBLE_MAX_SHAPE = 1e6   # beyond, scipy's regularised gamma loses ~1e-7 relatively


def _crossing_one_group(c, rho, s2, mu, m):
    """Kibble: given K ~ NB(m/2, rho^2), Q and Q' are independent mu s^2 chi^2_{m + 2K}."""
    y = c / (2.0 * mu * s2)
    # T (1 - T) confines K to y +/- O(sqrt y); below, the weights grow at most like
    # exp(s^2 (y - K)), which shifts the lower end by O(s^2 y) = O(c / mu)
    k_lo = max(0, int(y - 40.0 * math.sqrt(y) - 4.0 * c / (2.0 * mu) - 60.0))
    k_hi = int(y + 40.0 * math.sqrt(y) + 60.0)
    # the summand is analytic in K and varies on the scale sqrt(y): for large y a lattice
    # of step sqrt(y)/8 (trapezoid rule, error ~exp(-2 pi^2 64)) gives the same sum
    step = max(1, int(math.sqrt(y) / 8.0))
    K = np.arange(k_lo, k_hi + 1, step, dtype=float)
    a = 0.5 * m + K
    if rho > 0:
        # log NB(K; m/2, rho^2); poch keeps Gamma(K + m/2) / Gamma(K + 1) exact for huge K
        logw = (np.log(special.poch(K + 1.0, 0.5 * m - 1.0)) - special.gammaln(0.5 * m)
                + 0.5 * m * math.log(s2) + 2.0 * K * math.log(rho))
    else:
        logw = np.where(K == 0, 0.0, -np.inf)
    T = special.gammainc(a, y)
    U = special.gammaincc(a, y)
    return float(step * np.sum(np.exp(logw) * T * U))


_GL = {n: np.polynomial.legendre.leggauss(n) for n in (8, 10, 12, 16, 24, 32, 40, 48, 64)}


def _gauss(a, b, n):
    """Gauss-Legendre nodes and weights on [a, b] (arrays broadcast): shapes [..., n]."""
    x, w = _GL[n]
    a, b = np.asarray(a)[..., None], np.asarray(b)[..., None]
    half = 0.5 * (b - a)
    return a + half * (x + 1.0), half * w


def _chi_logpdf(r, m):
    """log density of the chi law with m degrees of freedom."""
    with np.errstate(divide="ignore"):
        logr = (m - 1.0) * np.log(r) if m != 1 else 0.0
        return logr - 0.5 * r * r - (0.5 * m - 1.0) * math.log(2.0) - special.gammaln(0.5 * m)


def _nc_chi_pdf(u, lam, m):
    """Density of |lam e + Z|, Z standard normal in R^m (noncentral chi), u, lam >= 0."""
    z = u * lam
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        if m == 2:
            return u * np.exp(-0.5 * (u - lam) ** 2) * special.i0e(z)
        nu = 0.5 * m - 1.0
        big = z > 1e-8
        zs = np.where(big, z, 1.0)
        gen = (u ** (0.5 * m) * np.where(big, lam, 1.0) ** (1.0 - 0.5 * m)
               * np.exp(-0.5 * (u - lam) ** 2) * special.ive(nu, zs))
        small = np.exp(_chi_logpdf(u, m) - 0.5 * lam * lam)
        return np.where(big, gen, small)


def _nc_chi_sf(T, M, m):
    """P(|M e + Z| > T), Z standard normal in R^m; closed forms for m = 1, 3."""
    if m == 1:
        return special.ndtr(M - T) + special.ndtr(-T - M)
    if m == 3:
        base = special.ndtr(M - T) + special.ndtr(-T - M)
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = np.where(M > 1e-300, -np.expm1(-2.0 * T * M) / np.where(M > 1e-300, M, 1.0),
                             2.0 * T)
        return base + np.exp(-0.5 * (T - M) ** 2) / _SQRT_2PI * ratio
    return stats.ncx2.sf(T * T, m, M * M)


def _inner_peak(lam, M, t_c, cs, mu1, mu2):
    """Maximiser and width of the inner integrand f1(t) g(T(t)) (crossing, two groups).

    With log f1 ~ -(t - lam)^2 / 2 and log g ~ -(T - M)^2 / 2 for T > M, T^2 =
    (cs - mu1 t^2) / mu2, the log-integrand has slope -h(t), h = (t - lam) + (T - M) T'
    (T' = -mu1 t / (mu2 T)); h <= 0 at lam and >= 0 at t_c, so bisection on [lam, t_c]
    finds the peak, and 1 / sqrt(h') its width (bounded to [1/4, t_c + 1]).
    """
    def h(t):
        T = np.sqrt(np.maximum(cs - mu1 * t * t, 1e-300) / mu2)
        return (t - lam) - np.maximum(T - M, 0.0) * mu1 * t / (mu2 * T)

    a = np.minimum(lam, t_c)
    b = np.maximum(lam, t_c)
    ha = h(a)
    for _ in range(60):
        m = 0.5 * (a + b)
        hm = h(m)
        left = (hm > 0) == (ha > 0)
        a = np.where(left, m, a)
        ha = np.where(left, hm, ha)
        b = np.where(left, b, m)
    t = 0.5 * (a + b)
    d = 1e-4 * np.maximum(t, 1.0)
    slope = np.abs(h(t + d) - h(np.maximum(t - d, 0.0))) / (t + d - np.maximum(t - d, 0.0))
    sig = 1.0 / np.sqrt(np.maximum(slope, 1e-300))
    return t, np.clip(sig, 0.25, t_c + 1.0)


def _crossing_two_groups(c, rho, s2, groups, n_r=8, n_phi=32, n_t=16):
    """P(Q <= c < Q') for Q = mu_1 r_1^2 + mu_2 r_2^2 (whitened radii r_g ~ chi_{m_g}).

    Outer: elliptic polar r_1 = R cos(phi) / sqrt(mu_1), r_2 = R sin(phi) / sqrt(mu_2),
    R graded toward sqrt(c). Inner: the time-2 radius t of group 1 (noncentral chi, centre
    rho r_1, scale s) by panels split where the group-2 conditional sf turns over; the event
    mu_1 t^2 + mu_2 t_2^2 > c for group 2 in closed form.
    """
    # the closed-form group goes second
    (mu1, m1), (mu2, m2) = groups
    if m1 in (1, 3) and m2 not in (1, 3):
        (mu1, m1), (mu2, m2) = (mu2, m2), (mu1, m1)
    s = math.sqrt(s2)
    sqc = math.sqrt(c)
    mu_min, mu_max = min(mu1, mu2), max(mu1, mu2)
    # R panels: widths ell, 2 ell, 4 ell, ... down from sqrt(c), capped at sqrt(mu_max) / 2
    ell = min(0.25 * s * math.sqrt(mu_min), 0.25 * mu_min / sqc, 0.5 * sqc)
    cap = 0.5 * math.sqrt(mu_max)
    edges = [sqc]
    width = ell
    while edges[-1] - width > 0:
        edges.append(edges[-1] - width)
        width = min(2.0 * width, cap)
    edges.append(0.0)
    edges = np.array(edges[::-1])
    R, wR = _gauss(edges[:-1], edges[1:], n_r)
    R, wR = R.reshape(-1), wR.reshape(-1)
    phi, wphi = _gauss(0.0, 0.5 * math.pi, n_phi)
    R, phi = R[:, None], phi[None, :]
    r1 = R * np.cos(phi) / math.sqrt(mu1)
    r2 = R * np.sin(phi) / math.sqrt(mu2)
    logw = (_chi_logpdf(r1, m1) + _chi_logpdf(r2, m2) + np.log(R)
            - 0.5 * math.log(mu1 * mu2))
    w_out = (wR[:, None] * wphi[None, :] * np.exp(logw)).reshape(-1)
    r1, r2 = r1.reshape(-1), r2.reshape(-1)
    # |rho x + s y| <= rho |x| + s |y| in the metric norm, so P(Q' > c | x) <=
    # sf_S((sqrt(c) - rho R) / s): drop nodes that cannot matter (relative 1e-18)
    gap = sqc - rho * R[:, 0]
    reach = np.where(gap > 0, group_law(tuple(groups)).sf(np.maximum(gap, 0.0) / s), 1.0)
    bound = w_out * np.repeat(reach, n_phi)
    keep = (w_out > 0) & (bound >= 1e-18 * bound.sum())
    w_out, r1, r2 = w_out[keep], r1[keep], r2[keep]
    # inner integral over the time-2 group-1 radius t, in units of s
    lam1 = rho * r1 / s
    M2 = rho * r2 / s
    cs = c / s2                                           # threshold in units of s^2
    t_star = math.sqrt(cs / mu1)                          # group 1 alone crosses beyond here
    t_c = np.sqrt(np.maximum(cs - mu2 * M2 * M2, 0.0) / mu1)   # group-2 sf turns over here
    dt_c = mu2 * np.maximum(M2, 1.0) / (mu1 * np.maximum(t_c, 1.0))
    t_pk, sig = _inner_peak(lam1, M2, t_c, cs, mu1, mu2)
    W = 10.0
    lo = np.maximum(np.minimum(lam1 - W, t_pk - W * sig), 0.0)
    hi = np.maximum(np.sqrt(lam1 * lam1 + (m1 - 1.0)) + W, t_pk + W * sig)
    brk = np.stack([t_c - dt_c, t_c + dt_c, t_pk - 3 * sig, t_pk - sig, t_pk + sig,
                    t_pk + 3 * sig], -1)
    # t < t_star: the group-2 threshold T ~ sqrt(t_star - t) is singular at t_star, so
    # integrate in v = sqrt(t_star - t) there (T is smooth in v)
    top = np.minimum(hi, t_star)
    v_hi = np.sqrt(np.maximum(t_star - lo, 0.0))
    v_lo = np.sqrt(np.maximum(t_star - top, 0.0))
    vb = np.sort(np.clip(np.sqrt(np.maximum(t_star - brk, 0.0)), v_lo[:, None], v_hi[:, None]), -1)
    vpts = np.concatenate([v_lo[:, None], vb, v_hi[:, None]], -1)
    v, wv = _gauss(vpts[:, :-1], vpts[:, 1:], n_t)
    t_low = t_star - v * v
    w_low = wv * 2.0 * v
    T = v * np.sqrt(mu1 * (t_star + t_low) / mu2)
    low = (w_low * _nc_chi_pdf(t_low, lam1[:, None, None], m1)
           * _nc_chi_sf(T, M2[:, None, None], m2)).sum((1, 2))
    # t > t_star: group 1 alone exceeds the threshold
    bot = np.maximum(lo, t_star)
    end = np.maximum(hi, bot)
    peak = np.sqrt(lam1 * lam1 + (m1 - 1.0))
    dec = 1.0 / np.maximum(bot - lam1, 1.0)               # decay length of f1 beyond bot
    ub = np.stack([peak - 2.0, peak + 2.0, bot + dec, bot + 4.0 * dec, bot + 16.0 * dec], -1)
    ub = np.sort(np.clip(ub, bot[:, None], end[:, None]), -1)
    upts = np.concatenate([bot[:, None], ub, end[:, None]], -1)
    t, wt = _gauss(upts[:, :-1], upts[:, 1:], n_t)
    high = (wt * _nc_chi_pdf(t, lam1[:, None, None], m1)).sum((1, 2))
    return float(np.sum(w_out * (low + high)))


def crossing_coefficient(law: ShearLaw, s_c):
    """A(s_c) = lim_{rho -> 1} crossing_probability(law, s_c, rho) / sqrt(1 - rho^2).

    With Q = S^2 and whitened z, Q' - Q ~ 2 sqrt(1 - rho^2) sum mu_i z_i w_i, so
    A = (2 / sqrt(2 pi)) E[delta(Q - c) sqrt(sum_g mu_g Q_g)], Q_g the group parts of Q
    (c = s_c^2). For one group this is f_S(s_c) sqrt(mu / (2 pi)). The crossing rate per
    unit time is then ~ A sqrt(2 / (h tau_f)) for small h.
    """
    s_c = np.asarray(s_c, dtype=float)
    c = s_c.reshape(-1) ** 2
    groups = law.groups
    if len(groups) == 1:
        mu, m = groups[0]
        A = law.pdf(np.sqrt(c)) * math.sqrt(mu / (2.0 * math.pi))
    elif len(groups) == 2:
        (mu1, m1), (mu2, m2) = groups
        # u = Q_1 = c cos^2 th: f_1(u) f_2(c - u) du smooth in th
        th, w = _GL[64]
        th = 0.25 * math.pi * (th + 1.0)
        w = 0.25 * math.pi * w
        cc = c[:, None]
        u = cc * np.cos(th) ** 2
        v = cc * np.sin(th) ** 2
        with np.errstate(divide="ignore"):
            logf = (stats.gamma.logpdf(u, 0.5 * m1, scale=2 * mu1)
                    + stats.gamma.logpdf(v, 0.5 * m2, scale=2 * mu2)
                    + np.log(2.0 * cc * np.sin(th) * np.cos(th)))
        integrand = np.exp(logf) * np.sqrt(mu1 * u + mu2 * v)
        A = 2.0 / _SQRT_2PI * (integrand * w).sum(1)
        A = np.where(c > 0, A, 0.0)
    else:
        raise ValueError("crossing_coefficient supports strain covariances with at most two "
                         "distinct eigenvalues (every cubic mode set has at most two)")
    A = np.asarray(A).reshape(s_c.shape)
    return A if s_c.ndim else float(A)


def _laplace_grid(lo=-64.0, hi=40.0, step=0.25):
    """Trapezoid nodes in y = log(a sum mu): the integrand is analytic in |Im y| < pi and
    decays like exp(-|y|/2) (y -> -inf) or faster (y -> +inf)."""
    y = np.arange(lo, hi + step / 2, step)
    return y, np.full(y.size, step)


def shear_autocorrelation(law: ShearLaw, rho):
    """Corr(S(0), S(t)) of the shear at a fixed point when the strain components have
    correlation rho = exp(-|t| / tau_f).

    Cov(S, S') = (1 / 4 pi) int int [L(a, b) - L(a, 0) L(0, b)] a^-3/2 b^-3/2 da db with the
    joint Laplace transform L(a, b) = prod_i [1 + 2 mu_i (a + b) + 4 mu_i^2 a b (1 - rho^2)]^-1/2
    of (S^2, S'^2) (from sqrt(q) = (1 / 2 sqrt pi) int (1 - e^-tq) t^-3/2 dt). The double
    integral is a trapezoid rule in log a, log b (exponentially convergent for this analytic,
    exponentially decaying integrand); relative accuracy ~1e-9.
    """
    rho = np.asarray(rho, dtype=float)
    mu = law.eigenvalues
    scale = mu.sum()
    y, w = _laplace_grid()
    a = np.exp(y) / scale
    wa = w * np.exp(-0.5 * y) * math.sqrt(scale)            # a^-3/2 da = e^{-y/2} dy / sqrt..
    la = np.log1p(2.0 * mu[None, :] * a[:, None])           # [n, d]
    L1 = np.exp(-0.5 * la.sum(1))                            # L(a, 0)
    out = []
    for r in rho.reshape(-1):
        s2 = (1.0 - r) * (1.0 + r)
        ab = a[:, None, None] * a[None, :, None]
        D = (2.0 * mu[None, None, :] * (a[:, None, None] + a[None, :, None])
             + 4.0 * mu[None, None, :] ** 2 * ab * s2)
        # L(a,b) - L(a,0) L(0,b) = L(a,0) L(0,b) expm1(1/2 sum log1p(4 mu^2 a b rho^2/(1+D)))
        X = 0.5 * np.log1p(4.0 * mu[None, None, :] ** 2 * ab * r * r / (1.0 + D)).sum(-1)
        diff = L1[:, None] * L1[None, :] * np.expm1(X)
        cov = (wa[:, None] * wa[None, :] * diff).sum() / (4 * math.pi)
        out.append(cov)
    var = law.mean_square - law.mean**2
    out = np.array(out) / var
    return out.reshape(rho.shape) if rho.ndim else float(out[0])


def shear_correlation_time(law: ShearLaw, tau_f: float = 1.0) -> float:
    """Eulerian integral time of S: int_0^inf Corr(S(0), S(t)) dt = tau_f int_0^1 Corr / rho
    drho (rho = exp(-t / tau_f)). Corr(rho) ~ rho^2 at 0 and is smooth up to rho = 1 in
    theta = arccos(rho); Gauss-Legendre in theta, relative accuracy ~1e-7."""
    th, w = _GL[32]
    th = 0.25 * math.pi * (th + 1.0)
    w = 0.25 * math.pi * w
    rho = np.cos(th)
    corr = shear_autocorrelation(law, rho)
    return float(tau_f * np.sum(w * corr * np.sin(th) / rho))


def exceedance_correlation_time(law: ShearLaw, s_c, tau_f: float = 1.0, n: int = 24):
    """Integral time of the indicator 1{S > s_c} at a fixed point (renewal closure F2):
    tau = int_0^inf [P(S_0 > s_c, S_t > s_c) - sf^2] / (sf cdf) dt
        = tau_f int_0^1 (1 - crossing_probability(rho) / (sf cdf)) drho / rho.
    Gauss-Legendre in theta = arccos(rho) (the integrand has a sqrt(1 - rho) cusp at 1);
    relative accuracy ~1e-9 with n = 24 (against n = 48)."""
    s_c = np.asarray(s_c, dtype=float)
    flat = s_c.reshape(-1)
    th, w = _GL[n]
    th = 0.25 * math.pi * (th + 1.0)
    w = 0.25 * math.pi * w
    norm = law.sf(flat) * law.cdf(flat)
    acc = np.zeros(flat.shape)
    for t, wt in zip(th, w):
        r = math.cos(t)
        P = crossing_probability(law, flat, r)
        acc += wt * (1.0 - P / norm) * math.sin(t) / r
    out = tau_f * acc
    return out.reshape(s_c.shape) if s_c.ndim else float(out[0])
