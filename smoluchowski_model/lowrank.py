"""Low-rank compression of a kernel matrix: K_ij ~ sum_r a_r(i) b_r(j) to a tolerance.

A kernel given as an array or a function of sizes (a measured kernel, `np.ones((K, K))`)
has no separable factors of its own; compressed, it takes the solver's separable path (the
discrete gain as convolutions, O(r K log K) by FFT, and K n in O(r K)) instead of the
O(K^2) anti-diagonal sums.

The compression is a symmetric cross approximation with complete pivoting (Gaussian
elimination of the residual, stopped early; Bebendorf 2000, Bunch & Kaufman 1977 for the
symmetric pivots): each step removes the residual's largest entry by a 1 x 1 pivot on the
diagonal or, where the diagonal is small against it, a 2 x 2 pivot on its row and column,
so the factors stay symmetric (sum_r a_r b_r^T = C M^-1 C^T) and the kernel keeps
K_ij = K_ji, on which the conservation of mass rests. A step costs O(K^2); a rank-r
kernel costs r of them.

The error is elementwise and relative, max_ij |K~_ij - K_ij| / K_ij: a positive kernel
with that error gives every formation and loss rate to the same relative error, whatever
the kernel's span (a spectral-norm error would let the small entries, which set the rates
of the small sizes, be wrong by orders of magnitude). An entry that is zero must come out
zero. Where no rank up to `max_rank` meets the tolerance (noise, a kernel spanning more
orders of magnitude than float64 round-off of its largest entries allows), `compress`
returns None and the kernel stays dense.
"""

from __future__ import annotations

import numpy as np

__all__ = ["compress", "relative_error", "max_rank", "kernel_tolerance", "KERNEL_TOL"]

# kernel tolerance as a fraction of the integrator's rtol: the kernel's error moves every
# rate by at most that fraction of the error the integrator is asked to keep
KERNEL_TOL = 1e-2
_SYMMETRIC_PIVOT = 0.5   # 1 x 1 pivot on the diagonal when it is this large against the max


def kernel_tolerance(rtol: float) -> float:
    """The elementwise relative error allowed a compressed kernel under integrator rtol."""
    return KERNEL_TOL * float(rtol)


def max_rank(K: int) -> int:
    """The largest rank worth compressing to on K sizes: about where the separable
    right-hand side (r convolutions) costs what the dense one (anti-diagonal sums) does.
    Measured, one thread (reports/benchmarks/README.md#array-kernels-on-the-fast-path):
    below 192 sizes the convolutions are direct, O(r K^2), and rank 4 already costs as much
    (K = 64, 128); by FFT, rank 32 at K = 256 and beyond 64 at K = 1000. Capped at 32,
    so a kernel that does not compress costs at most 32 elimination steps."""
    from .operators import FFT_MIN_K

    return 3 if K < FFT_MIN_K else int(min(32, K // 8))


def relative_error(matrix, factors) -> float:
    """max_ij |sum_r a_r(i) b_r(j) - K_ij| / K_ij (0 where both are 0, inf where only the
    approximation is not)."""
    m = np.asarray(matrix, dtype=float)
    approx = np.zeros_like(m)
    for a, b in factors:
        approx += np.outer(a, b)
    return _relative(m - approx, np.abs(m))


def _relative(residual, scale):
    r = np.abs(residual)
    with np.errstate(divide="ignore", invalid="ignore"):
        rel = np.where(scale > 0, r / np.where(scale > 0, scale, 1.0), np.where(r > 0, np.inf, 0.0))
    return float(rel.max()) if rel.size else 0.0


def compress(matrix, tol: float, rank_limit: int | None = None):
    """Symmetric factors ((a_1, b_1), ..., (a_r, b_r)) of the symmetric matrix [K, K] with
    elementwise relative error at most `tol`, of the least rank the pivoting finds, or None
    where the rank would exceed `rank_limit` (default `max_rank(K)`)."""
    m = np.asarray(matrix, dtype=float)
    K = m.shape[0]
    if m.shape != (K, K):
        raise ValueError(f"kernel matrix has shape {m.shape}: must be square")
    limit = max_rank(K) if rank_limit is None else int(rank_limit)
    scale = np.abs(m)
    zero = scale == 0
    with np.errstate(divide="ignore"):
        inv = np.where(zero, 0.0, 1.0 / np.where(zero, 1.0, scale))
    R = m.copy()
    factors = []
    while True:
        absR = np.abs(R)
        if np.max(absR * inv) <= tol and not np.any(absR[zero] > 0):
            return tuple(factors)
        if len(factors) >= limit:
            return None
        i, j = np.unravel_index(np.argmax(absR), absR.shape)
        big = absR[i, j]
        if big == 0 or not np.isfinite(big):
            return None
        d = int(np.argmax(np.abs(np.diagonal(R))))
        if i == j or abs(R[d, d]) >= _SYMMETRIC_PIVOT * big:
            c = R[:, d].copy()
            a = c / c[d]
            R -= np.outer(a, c)
            factors.append((a, c))
            continue
        if len(factors) + 2 > limit:
            return None
        idx = [int(i), int(j)]
        C = R[:, idx].copy()
        A = np.linalg.solve(C[idx].T, C.T).T       # C M^-1 (M = C[idx], symmetric)
        R -= A @ C.T
        factors += [(A[:, 0], C[:, 0]), (A[:, 1], C[:, 1])]
