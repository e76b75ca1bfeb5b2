"""The synthetic flow at the aggregates (docs/physics.md#flow; paper Eqs. 20-22).

u(x, t) = sum_k 2 Re(u_k(t) exp(i 2 pi k.x / L)) over one of each +/-k pair, with
u_k = (I - k k^T / |k|^2) v_k and every complex component of v_k an Ornstein-Uhlenbeck
process of stationary variance E(|k|) (E/2 for the real and for the imaginary part). The mode
set, E(|k|) and sigma(k) come from `compare.physics.modes` (its `FlowModes`) with the
normalisation of `compare.physics.shear.flow_modes`, so this flow and the mean-field closures
share one law of S.

The series is summed with per-axis phase factors exp(i 2 pi x_d / L) raised to integer
powers: three sincos per point, then a few multiplies per mode. Where every |k_d| <= 1 (the
paper's kmax^2 = 3) the factors are exp(+-i theta_d) or 1, and each mode multiplies only its
nonzero ones (`_unit_plan`): the same products, without the ones by 1 and 0.

Shapes: x [n, 3] positions in [0, L); v, u_hat [M, 3] complex amplitudes; u [n, 3].
"""

from __future__ import annotations

import math

import numpy as np

from compare.base.jit import jit, pjit, prange
from compare.physics.modes import FlowModes, ou_coefficients, project
from compare.physics.shear import flow_modes

__all__ = [
    "modes_from_scene",
    "stationary_amplitudes",
    "ou_step",
    "projected",
    "shear_bound",
    "velocity",
    "shear",
    "velocity_gradient",
    "StepFlow",
]

# points per block of the phase-factor evaluation
_BLOCK = 128
# points per unit of parallel work (scratch is allocated once per chunk)
_CHUNK = 16 * _BLOCK


def modes_from_scene(scene) -> FlowModes:
    """The mode set of `scene`, normalised so that <S> = flow.mean_shear."""
    return flow_modes(scene)


def _kmax(modes: FlowModes) -> int:
    """Largest |k_d| over the axes: the highest phase-factor power needed."""
    return int(np.abs(modes.k).max())


def _complex_normal(rng: np.random.Generator, shape) -> np.ndarray:
    """xi_r + i xi_i with independent standard normal parts."""
    z = rng.standard_normal((*shape, 2))
    return z[..., 0] + 1j * z[..., 1]


def stationary_amplitudes(modes: FlowModes, rng: np.random.Generator) -> np.ndarray:
    """v_k [M, 3] drawn from the OU stationary law (E|v|^2 = E per component), so the flow
    starts stationary and its statistics do not drift at t = 0."""
    return np.sqrt(modes.E / 2.0)[:, None] * _complex_normal(rng, (modes.k.shape[0], 3))


def ou_step(v: np.ndarray, modes: FlowModes, h: float, rng: np.random.Generator) -> np.ndarray:
    """Exact OU update over h: v e^(-h/tau_f) + sigma sqrt(tau_f (1 - e^(-2h/tau_f)) / 2) xi."""
    decay, noise = ou_coefficients(modes, h)
    return v * decay + noise[:, None] * _complex_normal(rng, v.shape)


def projected(modes: FlowModes, v: np.ndarray) -> np.ndarray:
    """u_k = (I - k k^T/|k|^2) v_k, so that k . u_k = 0 (incompressible)."""
    return project(modes.k, v)


def shear_bound(modes: FlowModes, u_hat: np.ndarray) -> float:
    """An upper bound of S over the whole box for these amplitudes.

    S_ij = sum_k Re(A_k e^(i theta_k)) with A_k = i (2 pi / L)(k u_k^T + u_k k^T), and
    |Re(A e^(i theta))|_F <= |A|_F = (2 pi / L) sqrt(2) |k| |u_k| (k . u_k = 0), so
    S = sqrt(2) |S_ij|_F <= 2 (2 pi / L) sum_k |k| |u_k|. Aggregates whose S_crit exceeds
    it cannot break at this step, and their gradient is not needed.
    """
    kn = np.sqrt((modes.k.astype(float) ** 2).sum(1))
    u_hat = np.asarray(u_hat)
    un = np.sqrt((u_hat.real ** 2 + u_hat.imag ** 2).sum(1))
    return float(2.0 * (2.0 * np.pi / modes.L) * (kn * un).sum()) * (1.0 + 1e-12)


def _mode_arrays(modes: FlowModes, u_hat: np.ndarray):
    """Kernel inputs: wave vectors and 2 u_k split into real and imaginary parts."""
    u2 = 2.0 * np.asarray(u_hat, dtype=np.complex128)
    return (np.ascontiguousarray(modes.k, dtype=np.int64), np.ascontiguousarray(u2.real),
            np.ascontiguousarray(u2.imag), 2.0 * np.pi / modes.L, _kmax(modes))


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
def _velocity_kernel(x, lo_all, hi_all, kk, ur, ui, w, K, u):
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
def _gradient_kernel(x, rows, kk, ur, ui, w, K, S, G):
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


def velocity(modes: FlowModes, u_hat: np.ndarray, x: np.ndarray, out=None, lo=0, hi=None):
    """u at x[lo:hi] (written into out[lo:hi]); returns out."""
    x = np.ascontiguousarray(x, dtype=float)
    hi = x.shape[0] if hi is None else hi
    if out is None:
        out = np.zeros((x.shape[0], 3))
    kk, ur, ui, w, K = _mode_arrays(modes, u_hat)
    _velocity_kernel(x, lo, hi, kk, ur, ui, w, K, out)
    return out


def shear(modes: FlowModes, u_hat: np.ndarray, x: np.ndarray, rows=None) -> np.ndarray:
    """S = sqrt(2 S_ij S_ij) at x[rows] (all points when rows is None)."""
    x = np.ascontiguousarray(x, dtype=float)
    rows = np.arange(x.shape[0]) if rows is None else np.ascontiguousarray(rows, np.int64)
    S = np.empty(rows.shape[0])
    kk, ur, ui, w, K = _mode_arrays(modes, u_hat)
    _gradient_kernel(x, rows, kk, ur, ui, w, K, S, np.empty((0, 3, 3)))
    return S


def velocity_gradient(modes: FlowModes, u_hat: np.ndarray, x: np.ndarray):
    """(S, G) at every point of x: shear [n] and gradient G[n, i, j] = du_i/dx_j."""
    x = np.ascontiguousarray(x, dtype=float)
    rows = np.arange(x.shape[0])
    S = np.empty(rows.shape[0])
    G = np.empty((rows.shape[0], 3, 3))
    kk, ur, ui, w, K = _mode_arrays(modes, u_hat)
    _gradient_kernel(x, rows, kk, ur, ui, w, K, S, G)
    return S, G


@jit
def _block_sum(a, lo, n):
    """a[lo:lo + n].sum() for n <= 128 in NumPy's order (its pairwise sum's leaf: 8 running
    sums, then the rest), so that a bound summed here has np.sum's bits."""
    if n < 8:
        res = 0.0
        for i in range(lo, lo + n):
            res += a[i]
        return res
    r = np.empty(8)
    for j in range(8):
        r[j] = a[lo + j]
    i = 8
    while i < n - n % 8:
        for j in range(8):
            r[j] += a[lo + i + j]
        i += 8
    res = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]))
    while i < n:
        res += a[lo + i]
        i += 1
    return res


@jit
def _amplitudes(v, unit, kn, u_hat, ur, ui, terms):
    """u_hat = (I - k k^T / |k|^2) v (`projected`), ur + i ui = 2 u_hat (the kernels'
    inputs), and the terms |k| |u_k| of `shear_bound`'s sum, in NumPy's order of operations;
    returns their sum when there are at most 128 (else -1: the caller sums them)."""
    M = v.shape[0]
    for m in range(M):
        dr = 0.0
        di = 0.0
        for c in range(3):
            dr += v[m, c].real * unit[m, c]
            di += v[m, c].imag * unit[m, c]
        sq = 0.0
        for c in range(3):
            re = v[m, c].real - unit[m, c] * dr
            im = v[m, c].imag - unit[m, c] * di
            u_hat[m, c] = complex(re, im)
            ur[m, c] = 2.0 * re
            ui[m, c] = 2.0 * im
            sq += re * re + im * im
        terms[m] = kn[m] * math.sqrt(sq)
    return _block_sum(terms, 0, M) if M <= 128 else -1.0


@jit
def _ou_update(v, decay, noise, z, out):
    """out = v decay + noise (z_r + i z_i) (`ou_step`)."""
    for m in range(v.shape[0]):
        for c in range(3):
            out[m, c] = complex(v[m, c].real * decay + noise[m] * z[m, c, 0],
                                v[m, c].imag * decay + noise[m] * z[m, c, 1])


class StepFlow:
    """A run's flow work per step, with the inputs of the kernels made once: `set` projects
    the amplitudes and bounds S over the box in one compiled call, then `velocity` and
    `shear` evaluate the flow at points and `ou_step` moves the amplitudes on. The same bits
    as `projected`, `shear_bound`, `velocity`, `shear` and `ou_step`
    (tests/particle_model/test_flow.py), without their per-call NumPy work (about 30 us a
    step)."""

    def __init__(self, modes: FlowModes, h: float):
        self.modes = modes
        k = np.asarray(modes.k, dtype=float)
        self.k = np.ascontiguousarray(modes.k, dtype=np.int64)
        self.unit = np.ascontiguousarray(k / np.sqrt((k * k).sum(-1, keepdims=True)))
        self.kn = np.sqrt((k ** 2).sum(1))
        self.w = 2.0 * np.pi / modes.L
        self.K = _kmax(modes)
        self.decay, self.noise = ou_coefficients(modes, h)
        M = self.k.shape[0]
        self.u_hat = np.zeros((M, 3), np.complex128)
        self.ur = np.zeros((M, 3))
        self.ui = np.zeros((M, 3))
        self._terms = np.zeros(M)
        self._z_shape = (M, 3, 2)

    def set(self, v_hat: np.ndarray) -> float:
        """Project v_hat into `u_hat` (kept until the next call); returns the box-wide bound
        of S for it."""
        s = _amplitudes(v_hat, self.unit, self.kn, self.u_hat, self.ur, self.ui, self._terms)
        if s < 0.0:
            s = self._terms.sum()
        return float(2.0 * (2.0 * np.pi / self.modes.L) * s) * (1.0 + 1e-12)

    def velocity(self, x: np.ndarray, out: np.ndarray, lo: int, hi: int) -> None:
        """u at x[lo:hi] into out[lo:hi], for the amplitudes of the last `set`."""
        _velocity_kernel(x, lo, hi, self.k, self.ur, self.ui, self.w, self.K, out)

    def shear(self, x: np.ndarray, rows: np.ndarray) -> np.ndarray:
        """S at x[rows], for the amplitudes of the last `set`."""
        S = np.empty(rows.shape[0])
        _gradient_kernel(x, rows, self.k, self.ur, self.ui, self.w, self.K, S,
                         np.empty((0, 3, 3)))
        return S

    def ou_step(self, v_hat: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """The exact OU update over the step (a new array)."""
        out = np.empty_like(v_hat)
        _ou_update(v_hat, self.decay, self.noise, rng.standard_normal(self._z_shape), out)
        return out
