"""Dense LU factorisation and solves for the implicit integrator and the Newton solver.

Two paths, chosen when a function is traced:

- XLA (`jax.lax.linalg.lu` and `solve_triangular`): any backend, and small systems on CPU;
- LAPACK through a host callback (CPU, n >= `LAPACK_MIN`): XLA's CPU triangular solve with
  one right-hand side runs far below memory bandwidth for large matrices (about 10 times
  slower than LAPACK's getrs at n = 1000), and passing an n x n factor through a callback
  costs a copy per call. So the factors stay on the host: `lu_factor` runs getrf and
  returns an integer key to them, `lu_solve` runs getrs on the stored factors. The store
  keeps the `_KEEP` most recent factorisations (an integrator needs one at a time); a
  solve with an evicted key raises.
"""

from __future__ import annotations

import collections
import itertools
import threading
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax
from scipy.linalg import lapack

__all__ = ["LU", "lu_factor", "lu_solve", "LAPACK_MIN"]

LAPACK_MIN = 256
_KEEP = 16


class LU(NamedTuple):
    """Factors: `lu` [n, n] and `perm` [n] (XLA path), or a host key [] and an empty perm."""

    lu: jax.Array
    perm: jax.Array


class _HostFactors:
    """Bounded store of LAPACK LU factors, keyed by increasing integers."""

    def __init__(self, keep: int):
        self._keep = keep
        self._store: collections.OrderedDict = collections.OrderedDict()
        self._ids = itertools.count(1)
        self._lock = threading.Lock()

    def factor(self, a_transposed):
        a = np.asarray(a_transposed).T           # Fortran-ordered view: no copy for getrf
        lu, piv, info = lapack.dgetrf(a)
        with self._lock:
            key = next(self._ids)
            self._store[key] = (lu, piv)
            while len(self._store) > self._keep:
                self._store.popitem(last=False)
        return np.int64(key)

    def solve(self, key, b):
        with self._lock:
            entry = self._store.get(int(key))
        if entry is None:
            raise RuntimeError(f"LU factors {int(key)} are no longer stored")
        x, info = lapack.dgetrs(entry[0], entry[1], np.asarray(b, dtype=float))
        return x


_HOST = _HostFactors(_KEEP)


def _use_lapack(n: int) -> bool:
    return n >= LAPACK_MIN and jax.default_backend() == "cpu"


def lu_factor(a) -> LU:
    """LU factors of the square float64 matrix a (partial pivoting)."""
    n = a.shape[0]
    if _use_lapack(n):
        key = jax.pure_callback(_HOST.factor, jax.ShapeDtypeStruct((), jnp.int64), a.T)
        return LU(key, jnp.zeros(0, jnp.int32))
    lu, _, perm = lax.linalg.lu(a)
    return LU(lu, perm)


def lu_solve(f: LU, rhs):
    """Solve a x = rhs (a vector) for the factors f of a."""
    if f.lu.ndim == 0:
        return jax.pure_callback(_HOST.solve, jax.ShapeDtypeStruct(rhs.shape, rhs.dtype),
                                 f.lu, rhs)
    x = rhs[f.perm]
    y = jax.scipy.linalg.solve_triangular(f.lu, x, lower=True, unit_diagonal=True)
    return jax.scipy.linalg.solve_triangular(f.lu, y, lower=False)
