"""The search around one slot through the columns of `cells`, and the dynamic slots'
candidate caches (docs/numerics.md#contact-detection).

A dynamic slot (`neighbours.SEARCHED`) is searched against the listed slots whose reference
positions lie within its reach, from the columns of the last build whose cross-section comes
within that reach; a slot searched often on one list keeps the candidates of a wider walk in
a cache and reads them from there until its reach outgrows it.
"""

from __future__ import annotations

import math

import numpy as np

from compare.base.jit import jit

from .contact import pair_time, wrap_delta

__all__ = ["CACHE_AFTER", "CACHE_SLACK", "cover", "may_touch", "ruled_out", "walk_columns",
           "walks_itself"]

# a pair of reference positions d_0 apart is skipped when P |d_0| exceeds need_i + need_j by
# more than this fraction (`neighbours`): room for the round-off of the bound's terms
GAP_MARGIN = 1e-9
# a dynamic slot's candidates (the listed slots near its reference position) are collected
# from the columns with their distances, for this multiple of its search distance, and kept
# until the distance outgrows them (the listed slots' build positions do not move) ...
CACHE_SLACK = 1.5
# ... from its CACHE_AFTER-th search on one list on: a slot searched once or twice (short
# lists, as in dense scenes rebuilt every step or two) walks the columns itself each time
CACHE_AFTER = 3
# a column is passed over when its cross-section lies beyond (1 + COLUMN_MARGIN) x the search
# distance (`walk_columns`): far above the round-off of the binning and GAP_MARGIN
COLUMN_MARGIN = 1e-6


@jit
def _lower_bound(z, lo, hi, value):
    """First index k in [lo, hi) with z[k] >= value (z sorted there)."""
    while lo < hi:
        mid = (lo + hi) // 2
        if z[mid] < value:
            lo = mid + 1
        else:
            hi = mid
    return lo


@jit
def walk_columns(q, s0, x0, dx, a, r, xref, dyn, alive, nc, start, zkey, L, reach, test,
                  need_q, need, skip, P, out_k, out_d, nout):
    """The live listed slots k != q whose position at the build (xref; zkey: its x3 then, the
    sort key of its column) lies within `reach` of xref[q] (minimum image), from the
    columns whose cross-section comes within reach of it (per axis in x3; within the sphere
    without `test`), appended to out_k from
    index nout with their distances in out_d; with `test`, only those that touch q from s0
    on (P |d| <= need_q + need_k when `skip`, then the contact time), with that time in
    out_d. Returns the new count (which may exceed the buffers)."""
    c0q, c1q, zq = xref[q, 0], xref[q, 1], xref[q, 2]
    scale = nc / L
    m = int(math.ceil(reach * scale + 1e-9))
    full = 2 * m + 1 >= nc
    lo = 0 if full else -m
    hi = nc - 1 if full else m
    cq0 = min(int(c0q * scale), nc - 1)
    cq1 = min(int(c1q * scale), nc - 1)
    whole = 2.0 * reach >= L
    # a column whose cross-section lies farther than reach from (c0q, c1q) holds no slot
    # within reach (COLUMN_MARGIN: room for the round-off of the binning and of the test's
    # own margin); only the columns of the square around q's are pruned this way
    w = L / nc
    far = (reach * (1.0 + COLUMN_MARGIN)) ** 2
    for o0 in range(lo, hi + 1):
        c0 = o0 if full else (cq0 + o0) % nc
        h0 = 0.0 if full else max(0.0, (cq0 + o0) * w - c0q, c0q - (cq0 + o0 + 1) * w)
        for o1 in range(lo, hi + 1):
            c1 = o1 if full else (cq1 + o1) % nc
            if not full:
                h1 = max(0.0, (cq1 + o1) * w - c1q, c1q - (cq1 + o1 + 1) * w)
                if h0 * h0 + h1 * h1 > far:
                    continue
            col = c0 * nc + c1
            k0 = start[col]
            k1 = start[col + 1]
            if k0 == k1:
                continue
            for part in range(3):
                # [a0, a1) and, from part 0 and 2's lower ends, the slots up to z_top
                z_top = math.inf
                if whole:
                    if part > 0:
                        break
                    a0, a1 = k0, k1
                elif part == 0:
                    a0 = _lower_bound(zkey, k0, k1, zq - reach)
                    a1 = k1
                    z_top = zq + reach
                elif part == 1:
                    if zq - reach >= 0.0:
                        continue
                    a0 = _lower_bound(zkey, k0, k1, zq - reach + L)
                    a1 = k1
                else:
                    if zq + reach < L:
                        continue
                    a0 = k0
                    a1 = k1
                    z_top = zq + reach - L
                for k in range(a0, a1):
                    if zkey[k] > z_top:
                        break
                    if dyn[k] or not alive[k] or k == q:
                        continue
                    g0 = wrap_delta(xref[k, 0] - c0q, L)
                    g1 = wrap_delta(xref[k, 1] - c1q, L)
                    g2 = wrap_delta(xref[k, 2] - zq, L)
                    dd = g0 * g0 + g1 * g1 + g2 * g2
                    if test:
                        if skip and ruled_out(math.sqrt(dd), P, need_q + need[k]):
                            continue
                        value = pair_time(x0, dx, q, k, r[a[q]] + r[a[k]], L, s0)
                        if value < 0.0:
                            continue
                    elif dd > reach * reach:
                        continue
                    else:
                        value = math.sqrt(dd)
                    if nout < out_k.shape[0]:
                        out_k[nout] = k
                        out_d[nout] = value
                    nout += 1
    return nout


@jit(inline="always")
def walks_itself(c_R, q, after):
    """Whether slot q's search walks the columns itself (its first after - 1 searches on
    this list: c_R[q] counts them down from 0) rather than through its cache."""
    if c_R[q] <= 0.0 and c_R[q] > 1.0 - after:
        c_R[q] -= 1.0
        return True
    return False


@jit
def cover(q, reach, x0, dx, a, r, xref, dyn, alive, nc, start, zkey, L, cache, pool):
    """Slot q's candidate cache for `reach`: the live listed slots within CACHE_SLACK x reach
    of its reference position and their distances, in the pool (grown when full), made when
    the search outgrows it (`walks_itself` says when a search uses it). Returns (first, end) of
    its candidates in the pool (the caller skips those beyond reach) and the pool."""
    c_start, c_len, c_R = cache
    pool_k, pool_d, used = pool
    if c_R[q] < reach:
        wide = reach * CACHE_SLACK
        while True:
            cnt = walk_columns(q, 0.0, x0, dx, a, r, xref, dyn, alive, nc, start, zkey, L,
                                wide, False, 0.0, c_R, False, 1.0, pool_k, pool_d, used[0])
            # (need_q, need, skip, P: unused without a test)
            if cnt <= pool_k.shape[0]:
                break
            size = max(2 * pool_k.shape[0], cnt + cnt // 2)
            grown_k = np.empty(size, dtype=np.int64)
            grown_d = np.empty(size)
            grown_k[:used[0]] = pool_k[:used[0]]
            grown_d[:used[0]] = pool_d[:used[0]]
            pool_k, pool_d = grown_k, grown_d
        c_start[q] = used[0]
        c_len[q] = cnt - used[0]
        c_R[q] = wide
        used[0] = cnt
    return c_start[q], c_start[q] + c_len[q], (pool_k, pool_d, used)


@jit(inline="always")
def may_touch(k, dk, reach, need_q, need, skip, P, dyn, alive):
    """Whether listed slot k, dk from the searched slot's reference position at the build,
    can still touch it: within reach (need_q + M) / P and, with `skip`, P dk <= need_q +
    need_k (`neighbours`)."""
    if dk > reach or dyn[k] or not alive[k]:
        return False
    return not (skip and ruled_out(dk, P, need_q + need[k]))


@jit(inline="always")
def ruled_out(d, P, needs):
    """Whether two slots d apart at the build cannot touch in this step: P d exceeds the sum
    of their A + e lip (`neighbours`), with GAP_MARGIN for the round-off."""
    return P * d > needs * (1.0 + GAP_MARGIN)

