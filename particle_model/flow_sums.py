"""The compiled sums of the flow's Fourier series at points (Eq. 20 and its gradient,
Eq. 18): `velocity_sum` for u, `gradient_sum` for S and grad u (`flow` calls them).

The series is summed with per-axis phase factors exp(i 2 pi x_d / L) raised to integer
powers: three sincos per point, then a few multiplies per mode. Where every |k_d| <= 1 (the
paper's kmax^2 = 3) the factors are exp(+-i theta_d) or 1, and each mode multiplies only its
nonzero ones (`_unit_plan`): the same products, without the ones by 1 and 0.

Inputs: x [n, 3] positions in [0, L); kk [M, 3] int64 wave vectors; ur + i ui = 2 u_k [M, 3];
w = 2 pi / L; K the largest |k_d|.
"""

from __future__ import annotations

import math

import numpy as np

from compare.base.jit import jit, pjit, prange

__all__ = ["velocity_sum", "gradient_sum"]

# points per block of the phase-factor evaluation
_BLOCK = 128
# points per unit of parallel work (scratch is allocated once per chunk)
_CHUNK = 16 * _BLOCK


@jit(inline="always")
def _cis_unit(r):
    """(cos, sin) of 2 pi r for r in [0, 1), in straight-line arithmetic that vectorises.

    With t = pi/2 r - pi/4 in [-pi/4, pi/4), exp(i 2 pi r) = -(exp(i t))^4; the Taylor series
    to t^16 is exact to 1e-17 there, and two squarings keep the error within a few ulp.
    """
    t = 1.5707963267948966 * r - 0.7853981633974483
    t2 = t * t
    c = 1.0 + t2 * (-1.0 / 2 + t2 * (1.0 / 24 + t2 * (-1.0 / 720 + t2 * (
        1.0 / 40320 + t2 * (-1.0 / 3628800 + t2 * (1.0 / 479001600 + t2 * (
            -1.0 / 87178291200 + t2 * (1.0 / 20922789888000))))))))
    s = t * (1.0 + t2 * (-1.0 / 6 + t2 * (1.0 / 120 + t2 * (-1.0 / 5040 + t2 * (
        1.0 / 362880 + t2 * (-1.0 / 39916800 + t2 * (1.0 / 6227020800 + t2 * (
            -1.0 / 1307674368000))))))))
    c2 = c * c - s * s
    s2 = 2.0 * c * s
    return -(c2 * c2 - s2 * s2), -(2.0 * c2 * s2)


@jit
def _phases(x, rows, lo, m, inv_L, K, pr, pi, cs, r0):
    """pr + i pi [d, K + p, b] = exp(i 2 pi p x_d / L) of point rows[lo + b] (or lo + b when
    rows is empty), p = -K..K, by powers of `_unit_phases`' factors (in cs)."""
    _unit_phases(x, rows, lo, m, inv_L, cs, r0)
    for d in range(3):
        for b in range(m):
            pr[d, K, b] = 1.0
            pi[d, K, b] = 0.0
            pr[d, K + 1, b] = cs[d, 0, b]
            pi[d, K + 1, b] = cs[d, 1, b]
            pr[d, K - 1, b] = cs[d, 0, b]
            pi[d, K - 1, b] = cs[d, 2, b]
        for p in range(2, K + 1):
            c1, s1 = cs[d, 0], cs[d, 1]
            for b in range(m):
                c = pr[d, K + p - 1, b] * c1[b] - pi[d, K + p - 1, b] * s1[b]
                s = pr[d, K + p - 1, b] * s1[b] + pi[d, K + p - 1, b] * c1[b]
                pr[d, K + p, b] = c
                pi[d, K + p, b] = s
                pr[d, K - p, b] = c
                pi[d, K - p, b] = -s


@jit
def _unit_plan(kk):
    """Per mode (every |k_d| <= 1): the number of nonzero components, then for each in axis
    order its axis and its sine row in `_unit_phases` (1: exp(+i theta_d), 2: exp(-i theta_d))."""
    M = kk.shape[0]
    plan = np.zeros((M, 7), dtype=np.int64)
    for q in range(M):
        m = 0
        for d in range(3):
            if kk[q, d] != 0:
                plan[q, 1 + 2 * m] = d
                plan[q, 2 + 2 * m] = 1 if kk[q, d] > 0 else 2
                m += 1
        plan[q, 0] = m
    return plan


@jit
def _unit_phases(x, rows, lo, m, inv_L, cs, r0):
    """cs[d, :, b] = (cos, sin, -sin) of 2 pi x_d / L of point rows[lo + b] (or lo + b when
    rows is empty): the factors at p = +-1. The sines and cosines are computed from the
    separate 1-d scratch array r0, which the compiler knows does not alias cs, so that the
    loop vectorises."""
    gather = rows.shape[0] > 0
    for d in range(3):
        if gather:
            for b in range(m):
                r0[b] = x[rows[lo + b], d] * inv_L
        else:
            for b in range(m):
                r0[b] = x[lo + b, d] * inv_L
        for b in range(m):
            r = r0[b] - math.floor(r0[b])
            c, s = _cis_unit(r)
            cs[d, 0, b] = c
            cs[d, 1, b] = s
            cs[d, 2, b] = -s


@jit
def _unit_velocity_sum(cs, plan, ur, ui, m, acc):
    """acc[:, b] += sum_q Re(2 u_q exp(i theta_q)) from `_unit_phases`: per mode the product
    of its nonzero axis factors in axis order, as `_phases`' tables give it (the factors 1
    left out change no bit but the sign of a zero), accumulated as it is formed."""
    for q in range(plan.shape[0]):
        nz = plan[q, 0]
        da, ja, db, jb, dc, jc = (plan[q, 1], plan[q, 2], plan[q, 3], plan[q, 4], plan[q, 5],
                                  plan[q, 6])
        a0r, a1r, a2r = ur[q, 0], ur[q, 1], ur[q, 2]
        a0i, a1i, a2i = ui[q, 0], ui[q, 1], ui[q, 2]
        if nz == 3:
            for b in range(m):
                pa, qa = cs[da, 0, b], cs[da, ja, b]
                pb, qb = cs[db, 0, b], cs[db, jb, b]
                re = pa * pb - qa * qb
                im = pa * qb + qa * pb
                cr = re * cs[dc, 0, b] - im * cs[dc, jc, b]
                ci = re * cs[dc, jc, b] + im * cs[dc, 0, b]
                acc[0, b] += a0r * cr - a0i * ci
                acc[1, b] += a1r * cr - a1i * ci
                acc[2, b] += a2r * cr - a2i * ci
        elif nz == 2:
            for b in range(m):
                pa, qa = cs[da, 0, b], cs[da, ja, b]
                pb, qb = cs[db, 0, b], cs[db, jb, b]
                cr = pa * pb - qa * qb
                ci = pa * qb + qa * pb
                acc[0, b] += a0r * cr - a0i * ci
                acc[1, b] += a1r * cr - a1i * ci
                acc[2, b] += a2r * cr - a2i * ci
        elif nz == 1:
            for b in range(m):
                cr = cs[da, 0, b]
                ci = cs[da, ja, b]
                acc[0, b] += a0r * cr - a0i * ci
                acc[1, b] += a1r * cr - a1i * ci
                acc[2, b] += a2r * cr - a2i * ci
        else:
            for b in range(m):
                acc[0, b] += a0r * 1.0 - a0i * 0.0
                acc[1, b] += a1r * 1.0 - a1i * 0.0
                acc[2, b] += a2r * 1.0 - a2i * 0.0


# `_unit_gradient_sum` repeats `_unit_velocity_sum`'s branches on purpose: with the branch
# on the mode's kind inside the point loop (one shared inline factor function) both kernels
# ran 7-9 % slower.
@jit(inline="always")
def _add_gradient(acc, b, cr, ci, a0r, a1r, a2r, a0i, a1i, a2i, f0, f1, f2):
    """acc[:, b] += d_j u_i of one mode at one point (`_gradient_kernel`'s products)."""
    g0 = a0r * ci + a0i * cr
    g1 = a1r * ci + a1i * cr
    g2 = a2r * ci + a2i * cr
    acc[0, b] += g0 * f0
    acc[1, b] += g0 * f1
    acc[2, b] += g0 * f2
    acc[3, b] += g1 * f0
    acc[4, b] += g1 * f1
    acc[5, b] += g1 * f2
    acc[6, b] += g2 * f0
    acc[7, b] += g2 * f1
    acc[8, b] += g2 * f2


@jit
def _unit_gradient_sum(cs, plan, kk, ur, ui, w, m, acc):
    """acc[3 i + j, b] += d_j u_i from `_unit_phases` (the products of
    `_unit_velocity_sum`)."""
    for q in range(plan.shape[0]):
        nz = plan[q, 0]
        da, ja, db, jb, dc, jc = (plan[q, 1], plan[q, 2], plan[q, 3], plan[q, 4], plan[q, 5],
                                  plan[q, 6])
        f0, f1, f2 = -w * kk[q, 0], -w * kk[q, 1], -w * kk[q, 2]
        a0r, a1r, a2r = ur[q, 0], ur[q, 1], ur[q, 2]
        a0i, a1i, a2i = ui[q, 0], ui[q, 1], ui[q, 2]
        if nz == 3:
            for b in range(m):
                pa, qa = cs[da, 0, b], cs[da, ja, b]
                pb, qb = cs[db, 0, b], cs[db, jb, b]
                re = pa * pb - qa * qb
                im = pa * qb + qa * pb
                cr = re * cs[dc, 0, b] - im * cs[dc, jc, b]
                ci = re * cs[dc, jc, b] + im * cs[dc, 0, b]
                _add_gradient(acc, b, cr, ci, a0r, a1r, a2r, a0i, a1i, a2i, f0, f1, f2)
        elif nz == 2:
            for b in range(m):
                pa, qa = cs[da, 0, b], cs[da, ja, b]
                pb, qb = cs[db, 0, b], cs[db, jb, b]
                cr = pa * pb - qa * qb
                ci = pa * qb + qa * pb
                _add_gradient(acc, b, cr, ci, a0r, a1r, a2r, a0i, a1i, a2i, f0, f1, f2)
        elif nz == 1:
            for b in range(m):
                _add_gradient(acc, b, cs[da, 0, b], cs[da, ja, b], a0r, a1r, a2r, a0i, a1i,
                              a2i, f0, f1, f2)
        else:
            for b in range(m):
                _add_gradient(acc, b, 1.0, 0.0, a0r, a1r, a2r, a0i, a1i, a2i, f0, f1, f2)


@pjit
def velocity_sum(x, lo_all, hi_all, kk, ur, ui, w, K, u):
    """u[i] for lo_all <= i < hi_all (Eq. 20)."""
    n = hi_all - lo_all
    nchunks = (n + _CHUNK - 1) // _CHUNK
    M = kk.shape[0]
    none = np.empty(0, dtype=np.int64)
    inv_L = w / (2.0 * np.pi)
    unit = K == 1
    plan = _unit_plan(kk)
    for ch in prange(nchunks):
        pr = np.empty((3, 0 if unit else 2 * K + 1, _BLOCK))   # the general tables
        pi = np.empty((3, 0 if unit else 2 * K + 1, _BLOCK))
        cs = np.empty((3, 3, _BLOCK))
        r0 = np.empty(_BLOCK)
        acc = np.empty((3, _BLOCK))
        hi_ch = min(hi_all, lo_all + (ch + 1) * _CHUNK)
        for lo in range(lo_all + ch * _CHUNK, hi_ch, _BLOCK):
            m = min(_BLOCK, hi_ch - lo)
            acc[:] = 0.0
            if unit:
                _unit_phases(x, none, lo, m, inv_L, cs, r0)
                _unit_velocity_sum(cs, plan, ur, ui, m, acc)
            else:
                _phases(x, none, lo, m, inv_L, K, pr, pi, cs, r0)
            for q in range(0 if unit else M):
                k0 = kk[q, 0] + K
                k1 = kk[q, 1] + K
                k2 = kk[q, 2] + K
                a0r, a1r, a2r = ur[q, 0], ur[q, 1], ur[q, 2]
                a0i, a1i, a2i = ui[q, 0], ui[q, 1], ui[q, 2]
                for b in range(m):
                    re = pr[0, k0, b] * pr[1, k1, b] - pi[0, k0, b] * pi[1, k1, b]
                    im = pr[0, k0, b] * pi[1, k1, b] + pi[0, k0, b] * pr[1, k1, b]
                    cr = re * pr[2, k2, b] - im * pi[2, k2, b]
                    ci = re * pi[2, k2, b] + im * pr[2, k2, b]
                    acc[0, b] += a0r * cr - a0i * ci
                    acc[1, b] += a1r * cr - a1i * ci
                    acc[2, b] += a2r * cr - a2i * ci
            for b in range(m):
                u[lo + b, 0] = acc[0, b]
                u[lo + b, 1] = acc[1, b]
                u[lo + b, 2] = acc[2, b]


@pjit
def gradient_sum(x, rows, kk, ur, ui, w, K, S, G):
    """S = sqrt(2 S_ij S_ij) (Eq. 18) at x[rows[r]] into S[r]; the full gradient
    G[r, i, j] = du_i/dx_j as well when G has rows. d_j u_i = -2 w k_j Im(u_k,i e^(i theta))."""
    n = rows.shape[0]
    nchunks = (n + _CHUNK - 1) // _CHUNK
    M = kk.shape[0]
    full = G.shape[0] > 0
    inv_L = w / (2.0 * np.pi)
    unit = K == 1
    plan = _unit_plan(kk)
    for ch in prange(nchunks):
        pr = np.empty((3, 0 if unit else 2 * K + 1, _BLOCK))   # the general tables
        pi = np.empty((3, 0 if unit else 2 * K + 1, _BLOCK))
        cs = np.empty((3, 3, _BLOCK))
        r0 = np.empty(_BLOCK)
        acc = np.empty((9, _BLOCK))
        hi_ch = min(n, (ch + 1) * _CHUNK)
        for lo in range(ch * _CHUNK, hi_ch, _BLOCK):
            m = min(_BLOCK, hi_ch - lo)
            acc[:] = 0.0
            if unit:
                _unit_phases(x, rows, lo, m, inv_L, cs, r0)
                _unit_gradient_sum(cs, plan, kk, ur, ui, w, m, acc)
            else:
                _phases(x, rows, lo, m, inv_L, K, pr, pi, cs, r0)
            for q in range(0 if unit else M):
                k0 = kk[q, 0] + K
                k1 = kk[q, 1] + K
                k2 = kk[q, 2] + K
                f0, f1, f2 = -w * kk[q, 0], -w * kk[q, 1], -w * kk[q, 2]
                a0r, a1r, a2r = ur[q, 0], ur[q, 1], ur[q, 2]
                a0i, a1i, a2i = ui[q, 0], ui[q, 1], ui[q, 2]
                for b in range(m):
                    re = pr[0, k0, b] * pr[1, k1, b] - pi[0, k0, b] * pi[1, k1, b]
                    im = pr[0, k0, b] * pi[1, k1, b] + pi[0, k0, b] * pr[1, k1, b]
                    cr = re * pr[2, k2, b] - im * pi[2, k2, b]
                    ci = re * pi[2, k2, b] + im * pr[2, k2, b]
                    _add_gradient(acc, b, cr, ci, a0r, a1r, a2r, a0i, a1i, a2i, f0, f1, f2)
            for b in range(m):
                s01 = 0.5 * (acc[1, b] + acc[3, b])
                s02 = 0.5 * (acc[2, b] + acc[6, b])
                s12 = 0.5 * (acc[5, b] + acc[7, b])
                ss = (acc[0, b] ** 2 + acc[4, b] ** 2 + acc[8, b] ** 2
                      + 2.0 * (s01 * s01 + s02 * s02 + s12 * s12))
                S[lo + b] = math.sqrt(2.0 * ss)
                if full:
                    for c in range(9):
                        G[lo + b, c // 3, c % 3] = acc[c, b]
