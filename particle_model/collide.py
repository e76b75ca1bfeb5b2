"""The step's contact search: every first contact between the live aggregates as they stand
at the step's start, before any merge (docs/numerics.md#contact-detection).

Candidates are the listed pairs of `cells` (small aggregates close at the last build) and the
searches around each dynamic aggregate (big at the build, or merged, broken or created
since): through the columns for listed aggregates (`columns`), by brute force among the
dynamic ones. Each kind of search runs in chunks on all threads where the work outweighs
starting them; the contact times come from `contact`, the merging from `merge`.
"""

from __future__ import annotations

import math

import numpy as np

from compare.base.jit import get_num_threads, jit, pjit, prange

from . import columns
from .columns import CACHE_SLACK, cover, may_touch, ruled_out, walk_columns, walks_itself
from .contact import pair_time

__all__ = ["candidate_events", "step_events"]

# the step's contact search runs in this many chunks of each kind of work (`step_events`)
# when there is at least PARALLEL_WORK of it, counted in listed pairs, a dynamic slot's
# search as DYNAMIC_WEIGHT of them (measured: 2.7 us against 11 ns); less runs in one chunk
EVENT_CHUNKS = 64
# candidates each chunk's buffer holds when the caches are renewed on all threads
CACHE_CHUNK_ROOM = 512
PARALLEL_WORK = 20_000
DYNAMIC_WEIGHT = 200


@jit(inline="always")
def _push(s, i, j, nout, out_s, out_i, out_j):
    if nout < out_s.shape[0]:
        out_s[nout] = s
        out_i[nout] = min(i, j)
        out_j[nout] = max(i, j)
    return nout + 1


@jit(inline="always")
def _dynamic_pair(p, p2, px, reach, live, x0, dx, a, r, L, inv_L, nout, out_s, out_i, out_j):
    """Contact of the dynamic slots live[p], live[p2], after a distance prefilter."""
    d0 = px[p2, 0] - px[p, 0]
    d1 = px[p2, 1] - px[p, 1]
    d2 = px[p2, 2] - px[p, 2]
    d0 -= L * math.floor(d0 * inv_L + 0.5)  # branch-free minimum image
    d1 -= L * math.floor(d1 * inv_L + 0.5)
    d2 -= L * math.floor(d2 * inv_L + 0.5)
    far = reach[p] + reach[p2]
    if d0 * d0 + d1 * d1 + d2 * d2 > far * far:
        return nout
    q = live[p]
    k = live[p2]
    s = pair_time(x0, dx, q, k, r[a[q]] + r[a[k]], L, 0.0)
    if s >= 0.0:
        return _push(s, q, k, nout, out_s, out_i, out_j)
    return nout


@jit(inline="always")
def _leads(reach, p, p2, o, o2):
    """Whether the dynamic pair (p, p2) is tested from p."""
    return reach[p] > reach[p2] or (reach[p] == reach[p2] and o < o2)


@jit(inline="always")
def _listed_chunk(ch, nch, pi, pj, gap, need, skip, dyn, alive, x0, dx, a, r, L, P, out_s,
                  out_i, out_j):
    """Chunk ch of the listed pairs (every nch-th): its events and the pairs it tested."""
    c = 0
    tested = 0
    for p in range(ch, pi.shape[0], nch):
        i = pi[p]
        j = pj[p]
        if skip and ruled_out(gap[p], P, need[i] + need[j]):
            continue
        if dyn[i] or dyn[j] or not alive[i] or not alive[j]:
            continue
        tested += 1
        s = pair_time(x0, dx, i, j, r[a[i]] + r[a[j]], L, 0.0)
        if s >= 0.0:
            c = _push(s, i, j, c, out_s, out_i, out_j)
    return c, tested


@jit(inline="always")
def _searched_chunk(ch, nch, m, live, walks, first, end, need_of, reach_of, pool_k, pool_d,
                    x0, dx, a, r, xref, dyn, alive, nc, start, zkey, L, need, skip, P, ks, ss,
                    out_s, out_i, out_j):
    """Chunk ch of the dynamic slots (every nch-th) against the listed ones: its events."""
    cap = ks.shape[0]
    c = 0
    for p in range(ch, m, nch):
        q = live[p]
        if walks[p]:
            nq = walk_columns(q, 0.0, x0, dx, a, r, xref, dyn, alive, nc, start, zkey, L,
                               reach_of[p], True, need_of[p], need, skip, P, ks, ss, 0)
            for k in range(min(nq, cap)):
                c = _push(ss[k], q, ks[k], c, out_s, out_i, out_j)
            c += max(0, nq - cap)
            continue
        rq = r[a[q]]
        for cc in range(first[p], end[p]):
            k = pool_k[cc]
            if may_touch(k, pool_d[cc], reach_of[p], need_of[p], need, skip, P, dyn, alive):
                s = pair_time(x0, dx, q, k, rq + r[a[k]], L, 0.0)
                if s >= 0.0:
                    c = _push(s, q, k, c, out_s, out_i, out_j)
    return c


@jit(inline="always")
def _dynamic_chunk(ch, nch, m, order, zs, px, reach, live, x0, dx, a, r, L, inv_L, out_s,
                   out_i, out_j):
    """Chunk ch of the dynamic slots in x3 order (every nch-th) against the other dynamic
    ones: each pair from its member of larger reach (ties: lower position in the order),
    within twice that reach in x3 on both sides (periodic)."""
    c = 0
    for o in range(ch, m, nch):
        p = order[o]
        window = 2.0 * reach[p]
        if 2.0 * window >= L:  # reaches half the box: every other one
            for o2 in range(m):
                p2 = order[o2]
                if o2 != o and _leads(reach, p, p2, o, o2):
                    c = _dynamic_pair(p, p2, px, reach, live, x0, dx, a, r, L, inv_L, c, out_s,
                                      out_i, out_j)
            continue
        zp = zs[o]
        for sign in (1, -1):  # upwards in x3 past L to the bottom, downwards past 0
            for step in range(1, m):
                o2 = (o + sign * step) % m
                dz = sign * (zs[o2] - zp)
                if dz < 0.0:
                    dz += L
                if dz > window:
                    break
                p2 = order[o2]
                if _leads(reach, p, p2, o, o2):
                    c = _dynamic_pair(p, p2, px, reach, live, x0, dx, a, r, L, inv_L, c, out_s,
                                      out_i, out_j)
    return c


@pjit
def _renew_caches(m, live, walks, reach_of, x0, dx, a, r, xref, dyn, alive, nc, start, zkey, L,
                  cache, pool, room):
    """The caches of the dynamic slots live[p] whose reach outgrew them (`cover`), walked on
    all threads (the slots dealt to EVENT_CHUNKS chunks in turn, each chunk into its own
    buffer of `room` candidates) and then put into the pool in the order of p, as
    `cover` one by one would. A slot whose walk overflows its chunk's buffer keeps its old
    cache (`cover` renews it after). Returns the pool (grown where full)."""
    nch = EVENT_CHUNKS
    c_start, c_len, c_R = cache
    bk = np.empty((nch, room), dtype=np.int64)
    bd = np.empty((nch, room))
    at = np.empty(m, dtype=np.int64)
    got = np.empty(m, dtype=np.int64)
    for ch in prange(nch):
        filled = 0
        for p in range(ch, m, nch):
            got[p] = -1
            q = live[p]
            if walks[p] or c_R[q] >= reach_of[p]:
                continue
            cnt = walk_columns(q, 0.0, x0, dx, a, r, xref, dyn, alive, nc, start, zkey, L,
                                reach_of[p] * CACHE_SLACK, False, 0.0, c_R, False, 1.0, bk[ch],
                                bd[ch], filled)
            if cnt <= room:
                at[p] = filled
                got[p] = cnt - filled
                filled = cnt
    pool_k, pool_d, used = pool
    for p in range(m):
        k = got[p]
        if k < 0:
            continue
        q = live[p]
        if used[0] + k > pool_k.shape[0]:
            size = max(2 * pool_k.shape[0], used[0] + k + (used[0] + k) // 2)
            grown_k = np.empty(size, dtype=np.int64)
            grown_d = np.empty(size)
            for j in range(used[0]):
                grown_k[j] = pool_k[j]
                grown_d[j] = pool_d[j]
            pool_k, pool_d = grown_k, grown_d
        ch = p % nch
        for j in range(k):
            pool_k[used[0] + j] = bk[ch, at[p] + j]
            pool_d[used[0] + j] = bd[ch, at[p] + j]
        c_start[q] = used[0]
        c_len[q] = k
        c_R[q] = reach_of[p] * CACHE_SLACK
        used[0] += k
    return (pool_k, pool_d, used)


@pjit
def step_events(pi, pj, gap, need, skip, dyn_list, n_dyn, x0, dx, a, r, e, acc_e, xref, dyn,
                 alive, nc, start, zkey, L, lip, M, P, out_s, out_i, out_j, cache, pool, after,
                 parallel, room):
    """Every first contact of the step among live aggregates: listed pairs of listed
    aggregates, each dynamic one against the columns and the later dynamic ones. Returns the
    number of events (more than the buffers hold: then the caller retries with twice that
    room), of listed pairs tested, and the candidate pool (`cover`). The events come in no
    particular order (the merge orders them).

    With `skip`, a listed pair with P gap > need_i + need_j (its distance at the build, the
    slots' A + e lip of this step) is not tested: it cannot touch (`neighbours`).

    A SEARCHED slot is searched around its reference position xref within
    (e lip + A + M) / P (the drift bound of `cells`); an ALL_PAIRS one (all-pairs grids)
    meets only the other dynamic ones (`neighbours`: any state but LISTED is dynamic).

    With `parallel`, each kind of search (listed pairs, dynamic slots against the listed
    ones, dynamic pairs) runs in EVENT_CHUNKS chunks on all threads, each chunk into its own
    buffer, the items dealt to the chunks in turn (the big dynamic slots come first in
    dyn_list), the caches renewed there too (each chunk's walks into `room` candidates);
    otherwise in one chunk. What the searches change (each slot's countdown to its
    cache, the caches and their pool) is done first, in one thread and in dyn_list order, so
    the result depends neither on the threads nor on `parallel`."""
    size = out_s.shape[0]
    nch = EVENT_CHUNKS if parallel else 1
    cap = max(1, size // nch)
    ev_s = np.empty((3, nch, cap))
    ev_i = np.empty((3, nch, cap), dtype=np.int64)
    ev_j = np.empty((3, nch, cap), dtype=np.int64)
    # (filled by loops: in this parallel kernel an array expression would start threads)
    cnt = np.empty((3, nch), dtype=np.int64)
    tested_by = np.empty(nch, dtype=np.int64)
    for ch in range(nch):
        tested_by[ch] = 0
        for kind in range(3):
            cnt[kind, ch] = 0
    if parallel:
        for ch in prange(nch):
            cnt[0, ch], tested_by[ch] = _listed_chunk(ch, nch, pi, pj, gap, need, skip, dyn,
                                                      alive, x0, dx, a, r, L, P, ev_s[0, ch],
                                                      ev_i[0, ch], ev_j[0, ch])
    else:
        cnt[0, 0], tested_by[0] = _listed_chunk(0, 1, pi, pj, gap, need, skip, dyn, alive, x0,
                                                dx, a, r, L, P, ev_s[0, 0], ev_i[0, 0],
                                                ev_j[0, 0])
    # the live dynamic slots gathered into contiguous arrays, with their plain reach
    inv_L = 1.0 / L
    m = 0
    live = np.empty(n_dyn, dtype=np.int64)
    for p in range(n_dyn):
        if alive[dyn_list[p]]:
            live[m] = dyn_list[p]
            m += 1
    px = np.empty((m, 3))
    reach = np.empty(m)
    for p in range(m):
        q = live[p]
        for d in range(3):
            px[p, d] = x0[q, d]
        reach[p] = r[a[q]] + math.sqrt(dx[q, 0] ** 2 + dx[q, 1] ** 2 + dx[q, 2] ** 2)
    order = np.argsort(px[:, 2])
    if nc > 0 and m > 0:
        # each one's search: a walk of the columns (its first searches on this list) or its
        # cache, made or widened here where the reach outgrew it
        walks = np.empty(m, dtype=np.uint8)
        first = np.empty(m, dtype=np.int64)
        end = np.empty(m, dtype=np.int64)
        need_of = np.empty(m)
        reach_of = np.empty(m)
        renew = 0
        for p in range(m):
            q = live[p]
            need_of[p] = e[q] * lip + acc_e[q]
            reach_of[p] = (need_of[p] + M) / P
            walks[p] = 1 if walks_itself(cache[2], q, after) else 0
            first[p] = 0
            end[p] = 0
            if not walks[p] and cache[2][q] < reach_of[p]:
                renew += 1
        if parallel and renew > 1:
            pool = _renew_caches(m, live, walks, reach_of, x0, dx, a, r, xref, dyn, alive, nc,
                                 start, zkey, L, cache, pool, room)
        for p in range(m):
            if not walks[p]:
                first[p], end[p], pool = cover(live[p], reach_of[p], x0, dx, a, r, xref, dyn,
                                                alive, nc, start, zkey, L, cache, pool)
        pool_k, pool_d = pool[0], pool[1]
        ks = np.empty((nch, cap), dtype=np.int64)
        ss = np.empty((nch, cap))
        if parallel:
            for ch in prange(nch):
                cnt[1, ch] = _searched_chunk(ch, nch, m, live, walks, first, end, need_of,
                                             reach_of, pool_k, pool_d, x0, dx, a, r, xref, dyn,
                                             alive, nc, start, zkey, L, need, skip, P, ks[ch],
                                             ss[ch], ev_s[1, ch], ev_i[1, ch], ev_j[1, ch])
        else:
            cnt[1, 0] = _searched_chunk(0, 1, m, live, walks, first, end, need_of, reach_of,
                                        pool_k, pool_d, x0, dx, a, r, xref, dyn, alive, nc,
                                        start, zkey, L, need, skip, P, ks[0], ss[0], ev_s[1, 0],
                                        ev_i[1, 0], ev_j[1, 0])
    zs = np.empty(m)
    for o in range(m):
        zs[o] = px[order[o], 2]
    if parallel:
        for ch in prange(nch):
            cnt[2, ch] = _dynamic_chunk(ch, nch, m, order, zs, px, reach, live, x0, dx, a, r,
                                        L, inv_L, ev_s[2, ch], ev_i[2, ch], ev_j[2, ch])
    else:
        cnt[2, 0] = _dynamic_chunk(0, 1, m, order, zs, px, reach, live, x0, dx, a, r, L,
                                   inv_L, ev_s[2, 0], ev_i[2, 0], ev_j[2, 0])
    # the chunks' events into the caller's buffers; one chunk over its room asks for a
    # retry with room for it
    nout = 0
    most = 0
    total = 0
    tested = 0
    for kind in range(3):
        for ch in range(nch):
            c = cnt[kind, ch]
            total += c
            tested += tested_by[ch] if kind == 0 else 0
            most = max(most, c)
            for k in range(min(c, cap)):
                if nout < size:
                    out_s[nout] = ev_s[kind, ch, k]
                    out_i[nout] = ev_i[kind, ch, k]
                    out_j[nout] = ev_j[kind, ch, k]
                nout += 1
    if most > cap:
        total = max(total, nch * most)
    return total, tested, pool


def candidate_events(nb, x0, dx, a, r, dyn, dyn_list, n_dyn, drift):
    """Every first contact in the step between the live aggregates (a > 0) as they stand at
    its start, before any merge: arrays (s, i, j) with i < j, in no particular order.

    nb: the candidate list of the last build (`neighbours.NeighbourList`); dyn, dyn_list,
    n_dyn: the dynamic slots (`neighbours.SEARCHED`, `neighbours.ALL_PAIRS`);
    drift = (e, acc_e, xref, lip, M): extents, accumulated |eps| since the build, reference
    positions, the step's lip and the largest A + e lip over the listed slots. The listed
    pairs that cannot touch are skipped when `neighbours.drift_bounds` ran for this step
    (nb.need); nb.tested receives the number of listed pairs tested."""
    e, acc_e, xref, lip, M = drift
    alive = (a > 0).astype(np.uint8)
    # room for the events: at least 8 per chunk and kind, and what the list's last step used
    size = max(8 * EVENT_CHUNKS, 2 * nb.pairs_i.shape[0] // 64 + 64, nb.event_room)
    nc = nb.grid.nc if not nb.grid.all_pairs else 0
    skip = nb.need_step == nb.steps
    # on several threads where the work outweighs starting them (a dynamic slot's search
    # costs about DYNAMIC_WEIGHT listed pairs' checks)
    work = nb.pairs_i.shape[0] + DYNAMIC_WEIGHT * n_dyn
    parallel = work >= PARALLEL_WORK and get_num_threads() > 1
    while True:
        out_s = np.empty(size)
        out_i = np.empty(size, dtype=np.int64)
        out_j = np.empty(size, dtype=np.int64)
        k, nb.tested, nb.pool = step_events(
            nb.pairs_i, nb.pairs_j, nb.gap, nb.need, skip, dyn_list, n_dyn, x0, dx, a, r, e,
            acc_e, xref, dyn, alive, nc, nb.start, nb.zkey, nb.grid.L, lip, M,
            max(nb.P, 1e-300), out_s, out_i, out_j, nb.cache, nb.pool, columns.CACHE_AFTER,
            parallel, CACHE_CHUNK_ROOM)
        if k <= size:
            nb.event_room = size
            return out_s[:k], out_i[:k], out_j[:k]
        size = 2 * k
