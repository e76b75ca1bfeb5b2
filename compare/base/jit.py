"""The one place where the project's Numba compilation flags live (the particle engine's
kernels and samplers, and the few compiled loops of the shared fragment laws).

`jit` compiles a serial kernel, `pjit` a kernel whose `prange` loops run in parallel; both
take extra Numba options when called with keywords (`@jit(inline="always")`). Kernels cache
to disk, so a second process does not recompile. Parallel kernels only split work whose
result does not depend on how it is split (per-aggregate updates, per-chunk buffers that are
ordered afterwards), so the engine gives the same bits for any number of threads. Import
this module only where something is compiled: it loads Numba.
fastmath stays off: results must be reproducible and IEEE special values must survive.
How idle OpenMP threads wait is the entry points' choice (`compare.base.threads.set_wait_policy`):
importing this module changes no setting.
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
get_num_threads = numba.get_num_threads

__all__ = ["get_num_threads", "jit", "pjit", "prange"]
