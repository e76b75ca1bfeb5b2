"""Dense LU factorisation and solves for the implicit integrator and the Newton solver.

XLA's triangular solve with one right-hand side runs far below memory bandwidth for
large matrices on CPU (about 10 times slower than LAPACK's getrs at n = 1000). The
integrator factorises rarely and solves often, so for n >= `BLOCKED_MIN` the factors are
stored by blocks of rows: for each block the strictly lower (upper) part to its left
(right), and the inverses of the diagonal blocks' unit-lower and upper triangles, formed
once per factorisation. A solve is then one dense matrix-vector product per block (about
n^2 flops in all, at memory bandwidth), with static shapes, so XLA moves no data.

Factors may be kept in a lower precision than the matrix (`lu_factor(a, dtype=float32)`):
the integrator's simplified Newton iteration only needs an approximate inverse, and at
n ~ 1000 both the factorisation and the solves are limited by the bytes they move, so
float32 factors halve both. `lu_solve` returns the precision of its right-hand side.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax import lax

__all__ = ["LU", "lu_factor", "lu_solve", "BLOCKED_MIN"]

BLOCKED_MIN = 128


def _block_size(n: int) -> int:
    return 128 if n <= 1024 else 256


class LU(NamedTuple):
    """Factors of a: perm [n]; lu [n, n] (small n), or per block row the off-diagonal
    parts and diagonal-block inverses (tuples of arrays, empty otherwise)."""

    perm: jax.Array
    lu: jax.Array | None
    lower: tuple
    upper: tuple
    lower_inv: tuple
    upper_inv: tuple

    @property
    def dtype(self):
        """The precision the factors are kept in."""
        return (self.lu if self.lu is not None else self.lower_inv[0]).dtype


def _edges(n: int):
    b = _block_size(n)
    return list(range(0, n, b)) + [n]


def lu_factor(a, dtype=None) -> LU:
    """LU factors of the square matrix a (partial pivoting), in `dtype` (default a's)."""
    if dtype is not None:
        a = a.astype(dtype)
    n = a.shape[0]
    lu, _, perm = lax.linalg.lu(a)
    if n < BLOCKED_MIN:
        return LU(perm, lu, (), (), (), ())
    edges = _edges(n)
    lower, upper, lower_inv, upper_inv = [], [], [], []
    for s, e in zip(edges[:-1], edges[1:]):
        d = lu[s:e, s:e]
        eye = jnp.eye(e - s, dtype=a.dtype)
        lower_inv.append(jax.scipy.linalg.solve_triangular(d, eye, lower=True,
                                                           unit_diagonal=True))
        upper_inv.append(jax.scipy.linalg.solve_triangular(d, eye, lower=False))
        lower.append(lu[s:e, :s])
        upper.append(lu[s:e, e:])
    return LU(perm, None, tuple(lower), tuple(upper), tuple(lower_inv), tuple(upper_inv))


def lu_solve(f: LU, rhs):
    """Solve a x = rhs (a vector) for the factors f of a; x has rhs's precision (the
    solve itself runs in the factors')."""
    if f.dtype != rhs.dtype:
        return _solve(f, rhs.astype(f.dtype)).astype(rhs.dtype)
    return _solve(f, rhs)


def _solve(f: LU, rhs):
    x = rhs[f.perm]
    if f.lu is not None:
        y = jax.scipy.linalg.solve_triangular(f.lu, x, lower=True, unit_diagonal=True)
        return jax.scipy.linalg.solve_triangular(f.lu, y, lower=False)
    edges = _edges(rhs.shape[0])
    nb = len(edges) - 1
    y = []
    for i in range(nb):
        r = x[edges[i] : edges[i + 1]]
        if i > 0:
            r = r - f.lower[i] @ jnp.concatenate(y)
        y.append(f.lower_inv[i] @ r)
    y = jnp.concatenate(y)
    z = [None] * nb
    for i in reversed(range(nb)):
        r = y[edges[i] : edges[i + 1]]
        if i < nb - 1:
            r = r - f.upper[i] @ jnp.concatenate(z[i + 1 :])
        z[i] = f.upper_inv[i] @ r
    return jnp.concatenate(z)
