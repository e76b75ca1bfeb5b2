"""The one place where the engine's Numba compilation flags live.

`jit` compiles a serial kernel, `pjit` a kernel whose `prange` loops run in parallel; both
take extra Numba options when called with keywords (`@jit(inline="always")`). Kernels cache
to disk, so a second process does not recompile. Parallel kernels only split work whose
result does not depend on how it is split (per-aggregate updates, per-chunk buffers that are
ordered afterwards), so the engine gives the same bits for any number of threads.
fastmath stays off: results must be reproducible and IEEE special values must survive.
"""

from __future__ import annotations

import numba

_FLAGS = dict(cache=True, nogil=True, fastmath=False, error_model="numpy")


def jit(fn=None, **extra):
    """Serial njit with the engine's flags."""
    deco = numba.njit(**_FLAGS, **extra)
    return deco if fn is None else deco(fn)


def pjit(fn=None, **extra):
    """Parallel njit with the engine's flags."""
    deco = numba.njit(parallel=True, **_FLAGS, **extra)
    return deco if fn is None else deco(fn)


prange = numba.prange

__all__ = ["jit", "pjit", "prange"]
