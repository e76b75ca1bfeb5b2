"""Merging the step's contacts in time order, chaining (docs/numerics.md#contact-detection).

Contacts are merged in time order (ties by index): the aggregate keeps the lower slot,
a = a_i + a_j, its line is the centre of mass of the two lines (so mass, periodic centre of
mass and momentum are conserved), and it is searched again against everybody for the rest of
the step, so chain merges happen in the same step: from the step's BRUTE_MERGES-th merge on,
the dynamic slots not merged in the step through their x3 order, within reach
(`_meet_dynamic`). The first contacts come from the search of `collide`.
"""

from __future__ import annotations

import heapq
import math

import numpy as np

from compare.base.jit import jit

from . import collide, columns
from .columns import cover, may_touch, walk_columns, walks_itself
from .contact import pair_time, wrap_delta
from .neighbours import LISTED, SEARCHED
from .tallies import retally

__all__ = ["resolve"]


@jit(inline="always")
def _push_contact(heap, x0, dx, i, k, R, L, s, ver):
    """Queue the first contact of (i, k) from s on, if there is one before the step's end."""
    sk = pair_time(x0, dx, i, k, R, L, s)
    if sk >= 0.0:
        lo = min(i, k)
        hi = max(i, k)
        heapq.heappush(heap, (sk, lo, hi, ver[lo], ver[hi]))


# the x3 window of `_meet_dynamic` is widened by this fraction (and of L): far above the
# round-off of the contact test, so that it passes over no pair that can touch
WINDOW_MARGIN = 1e-9
# a merged aggregate is tested against every dynamic slot until this many merges of the
# step, and through the dynamic slots' x3 order (sorted then) from there on: a step with few
# merges does not pay for the sort
BRUTE_MERGES = 8


@jit(inline="always")
def _folded(z, L):
    """z folded into [0, L)."""
    z -= L * math.floor(z / L)
    return z - L if z >= L else z


@jit
def _dynamic_index(dyn_list, n_dyn, alive, ver, x0, dx, a, r, L):
    """The live dynamic slots not merged in this step (ver 0) by x3 (folded into [0, L)): (x3
    sorted, the slots in that order, the largest reach r + |dx| among them)."""
    slots = np.empty(n_dyn, dtype=np.int64)
    m = 0
    for p in range(n_dyn):
        k = dyn_list[p]
        if alive[k] and ver[k] == 0:
            slots[m] = k
            m += 1
    z = np.empty(m)
    reach_max = 0.0
    for p in range(m):
        k = slots[p]
        z[p] = _folded(x0[k, 2], L)
        reach_max = max(reach_max, r[a[k]] + math.sqrt(dx[k, 0] ** 2 + dx[k, 1] ** 2
                                                         + dx[k, 2] ** 2))
    order = np.argsort(z)
    return z[order], slots[:m][order], reach_max


@jit(inline="always")
def _meet_one(heap, x0, dx, a, r, i, k, L, s, ver, alive):
    """Queue the contact of the merged slot i with slot k, unless k merged in this step (as i
    did: ver[i] > 0)."""
    if ver[k] == 0 and alive[k]:
        _push_contact(heap, x0, dx, i, k, r[a[i]] + r[a[k]], L, s, ver)


@jit(inline="always")
def _meet_dynamic(heap, x0, dx, a, r, i, L, s, ver, alive, index, extra, n_extra):
    """Queue the contacts of the merged slot i with every dynamic slot: those not merged in
    this step (ver 0; `index`, `_dynamic_index`) from their x3 order, only within reach in x3
    (periodic: contact needs |z_k - z_i| <= r_i + r_k + |dx_i| + |dx_k| at the step's start),
    and those merged since (extra[:n_extra]) one by one."""
    zs, ks, reach_max = index
    m = zs.shape[0]
    reach_i = r[a[i]] + math.sqrt(dx[i, 0] ** 2 + dx[i, 1] ** 2 + dx[i, 2] ** 2)
    window = (reach_i + reach_max) * (1.0 + WINDOW_MARGIN) + WINDOW_MARGIN * L
    if 2.0 * window >= L:
        for o in range(m):
            _meet_one(heap, x0, dx, a, r, i, ks[o], L, s, ver, alive)
    elif m > 0:
        zi = _folded(x0[i, 2], L)
        o0 = np.searchsorted(zs, zi)
        # (entries below o0 lie below zi, the others at or above it)
        for step in range(m):           # upwards in x3, past L to the bottom
            o = (o0 + step) % m
            dz = zs[o] - zi
            if o < o0:
                dz += L
            if dz > window:
                break
            _meet_one(heap, x0, dx, a, r, i, ks[o], L, s, ver, alive)
        # downwards, past 0 to the top, as far as o0 itself: an entry the upward scan stopped
        # at may lie within reach below (no entry is within reach both ways, 2 window < L)
        for step in range(1, m + 1):
            o = (o0 - step) % m
            dz = zi - zs[o]
            if o >= o0:
                dz += L
            if dz > window:
                break
            _meet_one(heap, x0, dx, a, r, i, ks[o], L, s, ver, alive)
    for p in range(n_extra):
        k = extra[p]
        if k != i and alive[k]:
            _push_contact(heap, x0, dx, i, k, r[a[i]] + r[a[k]], L, s, ver)


@jit
def _resolve_kernel(ev_s, ev_i, ev_j, x0, dx, v, a, r, e, acc_e, xref, dyn, dyn_list, n_dyn,
                    nc, start, zkey, R, adj_start, adj, L, lip, M, P, t0, h, count, exposure,
                    last, coll_a, coll_b, coll_i, coll_j, need, skip, cache, pool, after,
                    brute_merges):
    """Merge the contacts in time order, chaining; returns (merges, dynamic count, candidate
    pool). Merge m joined sizes coll_a[m], coll_b[m] in slots coll_i[m] (kept), coll_j[m]
    (absorbed).

    The merged aggregate keeps slot i and its reference position; it leaves i's line by at
    most f (r_i + r_j + |dx_j - dx_i|) over the step, f = a_j / (a_i + a_j), which is added
    to its extent e[i] (so to its drift A at the end of the step). A listed slot whose check
    P R > A + e lip still holds with that extent stays listed (its listed partners are
    tested again); otherwise it becomes dynamic and is searched through the columns."""
    n_build = R.shape[0]
    n = a.shape[0]
    alive = np.empty(n, dtype=np.uint8)
    for k in range(n):
        alive[k] = 1 if a[k] > 0 else 0
    ver = np.zeros(n, dtype=np.int64)
    heap = [(0.0, 0, 0, 0, 0)]
    heap.pop()
    for k in range(ev_s.shape[0]):
        heap.append((ev_s[k], ev_i[k], ev_j[k], 0, 0))
    heapq.heapify(heap)
    buf_s = np.empty(64)
    buf_k = np.empty(64, dtype=np.int64)
    # the dynamic slots not merged in this step by x3 (from the brute_merges-th merge on),
    # and the merged ones that are dynamic, in extra
    index = (np.empty(0), np.empty(0, dtype=np.int64), 0.0)
    indexed = False
    extra = np.empty(64, dtype=np.int64)
    n_extra = 0
    merges = 0
    while len(heap) > 0:
        s, i, j, vi, vj = heapq.heappop(heap)
        if not alive[i] or not alive[j] or ver[i] != vi or ver[j] != vj:
            continue
        ai = a[i]
        aj = a[j]
        anew = ai + aj
        f = aj / anew
        wij = 0.0
        for d in range(3):
            wij += (dx[j, d] - dx[i, d]) ** 2
        e[i] = r[anew] + (e[i] - r[ai]) + f * (r[ai] + r[aj] + math.sqrt(wij))
        for d in range(3):
            rel = wrap_delta(x0[j, d] - x0[i, d] + (dx[j, d] - dx[i, d]) * s, L)
            dnew = dx[i, d] + f * (dx[j, d] - dx[i, d])
            xv = x0[i, d] + dx[i, d] * s + f * rel - dnew * s
            xv -= L * math.floor(xv / L)
            x0[i, d] = xv - L if xv >= L else xv
            dx[i, d] = dnew
            v[i, d] = (ai * v[i, d] + aj * v[j, d]) / anew
        a[i] = anew
        a[j] = 0
        alive[j] = 0
        in_extra = ver[i] > 0 and dyn[i] != LISTED    # merged before in this step, dynamic
        ver[i] += 1
        t = t0 + s * h
        retally(count, exposure, last, ai, -1, t)
        retally(count, exposure, last, aj, -1, t)
        retally(count, exposure, last, anew, 1, t)
        coll_a[merges] = ai
        coll_b[merges] = aj
        coll_i[merges] = i
        coll_j[merges] = j
        merges += 1
        listed = dyn[i] == LISTED and i < n_build and acc_e[i] + e[i] * lip < P * R[i]
        if listed:
            # its wider extent from now on in the bounds of the later searches
            need[i] = acc_e[i] + e[i] * lip
            M = max(M, need[i])
            # search the merged aggregate again for the rest of the step: its listed
            # partners (a pair not listed cannot touch while both pass their check)
            for p in range(adj_start[i], adj_start[i + 1]):
                k = adj[p]
                if alive[k] and not dyn[k]:
                    _push_contact(heap, x0, dx, i, k, r[anew] + r[a[k]], L, s, ver)
        elif dyn[i] == LISTED:
            dyn_list[n_dyn] = i
            n_dyn += 1
            dyn[i] = SEARCHED
        # a dynamic one through the columns
        if nc > 0 and not listed:
            need_i = e[i] * lip + acc_e[i]
            reach_i = (need_i + M) / P
            if walks_itself(cache[2], i, after):
                while True:
                    nq = walk_columns(i, s, x0, dx, a, r, xref, dyn, alive, nc, start, zkey,
                                       L, reach_i, True, need_i, need, skip, P, buf_k, buf_s, 0)
                    if nq <= buf_s.shape[0]:
                        break
                    buf_s = np.empty(2 * nq)
                    buf_k = np.empty(2 * nq, dtype=np.int64)
                for k in range(nq):
                    lo = min(i, buf_k[k])
                    hi = max(i, buf_k[k])
                    heapq.heappush(heap, (buf_s[k], lo, hi, ver[lo], ver[hi]))
            else:
                first, end, pool = cover(i, reach_i, x0, dx, a, r, xref, dyn, alive, nc,
                                          start, zkey, L, cache, pool)
                pool_k, pool_d = pool[0], pool[1]
                for c in range(first, end):
                    k = pool_k[c]
                    if may_touch(k, pool_d[c], reach_i, need_i, need, skip, P, dyn, alive):
                        _push_contact(heap, x0, dx, i, k, r[anew] + r[a[k]], L, s, ver)
        if dyn[i] != LISTED and not in_extra:
            if n_extra == extra.shape[0]:
                grown = np.empty(2 * n_extra, dtype=np.int64)
                grown[:n_extra] = extra
                extra = grown
            extra[n_extra] = i
            n_extra += 1
        if merges < brute_merges:
            for p in range(n_dyn):
                k = dyn_list[p]
                if k != i and alive[k]:
                    _push_contact(heap, x0, dx, i, k, r[anew] + r[a[k]], L, s, ver)
            continue
        if not indexed:
            index = _dynamic_index(dyn_list, n_dyn, alive, ver, x0, dx, a, r, L)
            indexed = True
        _meet_dynamic(heap, x0, dx, a, r, i, L, s, ver, alive, index, extra, n_extra)
    return merges, n_dyn, pool


def resolve(nb, x0, dx, v, a, r, dyn, dyn_list, n_dyn, drift, t0, h, count, exposure,
            last, slots=None):
    """Merge every contact of the step in time order, chaining, in place.

    x0, dx, v, a are the slots (a = 0: dead) at the start of the step and their
    displacements; merged slots get their centre-of-mass line (and a wider extent in
    drift's e) and stay listed while their check holds, else become dynamic; absorbed slots
    get a = 0. count, exposure, last are the
    size tallies (`retally`), closed at each merge time t0 + s h. drift: see
    `collide.candidate_events`. Returns (sizes a_i, sizes a_j of each merge in merge order, new
    dynamic count); `slots` [2, n] int64, when given, receives each merge's slots (kept in
    row 0, absorbed in row 1) in the same order.
    """
    ev_s, ev_i, ev_j = collide.candidate_events(nb, x0, dx, a, r, dyn, dyn_list, n_dyn, drift)
    if ev_s.shape[0] == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64), n_dyn
    e, acc_e, xref, lip, M = drift
    n = a.shape[0]
    coll_a = np.empty(n, dtype=np.int64)
    coll_b = np.empty(n, dtype=np.int64)
    coll_i = np.empty(n, dtype=np.int64) if slots is None else slots[0]
    coll_j = np.empty(n, dtype=np.int64) if slots is None else slots[1]
    nc = nb.grid.nc if not nb.grid.all_pairs else 0
    merges, n_dyn, nb.pool = _resolve_kernel(
        ev_s, ev_i, ev_j, x0, dx, v, a, r, e, acc_e, xref, dyn, dyn_list, n_dyn, nc, nb.start,
        nb.zkey, nb.R, nb.adj_start, nb.adj, nb.grid.L, lip, M, max(nb.P, 1e-300), t0, h, count,
        exposure, last, coll_a, coll_b, coll_i, coll_j, nb.need, nb.need_step == nb.steps,
        nb.cache, nb.pool, columns.CACHE_AFTER, BRUTE_MERGES)
    return coll_a[:merges], coll_b[:merges], n_dyn
