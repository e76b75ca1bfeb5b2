"""The reference of the contact search: every pair of live slots tested, O(N^2)."""

from __future__ import annotations

import numpy as np

from compare.base.jit import jit

from .contact import pair_time

__all__ = ["brute_force_events"]


@jit
def _brute_force_kernel(x0, dx, a, r, L, cap, out_s, out_i, out_j):
    n = a.shape[0]
    cnt = 0
    for i in range(n):
        if a[i] == 0:
            continue
        for j in range(i + 1, n):
            if a[j] == 0:
                continue
            s = pair_time(x0, dx, i, j, r[a[i]] + r[a[j]], L, 0.0)
            if s >= 0.0:
                if cnt < cap:
                    out_s[cnt] = s
                    out_i[cnt] = i
                    out_j[cnt] = j
                cnt += 1
    return cnt


def brute_force_events(x0, dx, a, r, L):
    """All first contacts of live slots by testing every pair: the reference for
    `candidate_events`."""
    cap = 1024
    while True:
        s = np.empty(cap)
        i = np.empty(cap, dtype=np.int64)
        j = np.empty(cap, dtype=np.int64)
        k = _brute_force_kernel(x0, dx, a, r, L, cap, s, i, j)
        if k <= cap:
            return s[:k], i[:k], j[:k]
        cap = 2 * k
