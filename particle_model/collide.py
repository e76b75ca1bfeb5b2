"""Continuous-in-time contact detection and merging within one step (MODEL.md section 5).

Over a step every aggregate moves on the straight line X(s) = x0 + s dx, s = t / h in [0, 1]
(x0 in [0, L), dx its displacement). A pair with relative position d (minimum image) and
relative displacement w touches first at the smaller root of |d + w s|^2 = R^2, R = r_i + r_j,
and only while approaching (d . w < 0 there): pairs that already overlap but separate, such as
the touching fragments of one break-up, do not merge. Contacts are merged in time order
(ties by index): the aggregate keeps the lower slot, a = a_i + a_j, its line is the centre of
mass of the two lines (so mass, periodic centre of mass and momentum are conserved), and it is
searched again against everybody for the rest of the step, so chain merges happen in the same
step.

Candidates come from the column sweep of `cells` for pairs of small aggregates, and from
searches around each big one. Slots merged during the step and the big ones are "dynamic":
found by brute force over the (short) dynamic list, everybody else through the columns.
"""

from __future__ import annotations

import heapq
import math

import numpy as np

from ._jit import jit, pjit, prange

__all__ = ["contact_fraction", "candidate_events", "resolve", "brute_force_events"]

# neighbour columns of the half stencil in (x1, x2): the column itself is swept separately
_HALF = np.array([(0, 1), (1, -1), (1, 0), (1, 1)], dtype=np.int64)


@jit(inline="always")
def _wrap_delta(d, L):
    if d > 0.5 * L:
        return d - L
    if d < -0.5 * L:
        return d + L
    return d


@jit(inline="always")
def _wrap_index(c, nc, L):
    """Column index folded into 0..nc-1 and the shift to add to its members' positions."""
    if c < 0:
        return c + nc, -L
    if c >= nc:
        return c - nc, L
    return c, 0.0


@jit(inline="always")
def contact_fraction(d0, d1, d2, w0, w1, w2, R, s_max):
    """First s in [0, s_max] with |d + w s| = R while approaching; -1 if none."""
    b = d0 * w0 + d1 * w1 + d2 * w2
    if b >= 0.0:
        return -1.0
    c = d0 * d0 + d1 * d1 + d2 * d2 - R * R
    if c <= 0.0:
        return 0.0
    a = w0 * w0 + w1 * w1 + w2 * w2
    disc = b * b - a * c
    if disc < 0.0:
        return -1.0
    s = c / (math.sqrt(disc) - b)
    if s <= s_max:
        return s
    return -1.0


@jit(inline="always")
def _pair_time(x0, dx, i, j, R, L, s0):
    """Contact fraction of the pair (i, j) searched from s0 on; -1 if none before s = 1."""
    w0 = dx[j, 0] - dx[i, 0]
    w1 = dx[j, 1] - dx[i, 1]
    w2 = dx[j, 2] - dx[i, 2]
    d0 = _wrap_delta(x0[j, 0] - x0[i, 0] + w0 * s0, L)
    d1 = _wrap_delta(x0[j, 1] - x0[i, 1] + w1 * s0, L)
    d2 = _wrap_delta(x0[j, 2] - x0[i, 2] + w2 * s0, L)
    s = contact_fraction(d0, d1, d2, w0, w1, w2, R, 1.0 - s0)
    if s < 0.0:
        return -1.0
    return s0 + s


@jit(inline="always")
def _sweep_pair(x0, dx, e, a, r, i, j, s0, s1, s2, lip):
    """Contact fraction of small aggregates i, j with j's position shifted by (s0, s1, s2);
    pairs farther apart than (e_i + e_j) lip are rejected before the quadratic."""
    d0 = x0[j, 0] + s0 - x0[i, 0]
    d1 = x0[j, 1] + s1 - x0[i, 1]
    d2 = x0[j, 2] + s2 - x0[i, 2]
    far = (e[i] + e[j]) * lip
    if d0 * d0 + d1 * d1 + d2 * d2 > far * far:
        return -1.0
    return contact_fraction(d0, d1, d2, dx[j, 0] - dx[i, 0], dx[j, 1] - dx[i, 1],
                            dx[j, 2] - dx[i, 2], r[a[i]] + r[a[j]], 1.0)


@jit(inline="always")
def _record(s, i, j, cnt, cap, base, ev_s, ev_i, ev_j):
    if s >= 0.0:
        if cnt < cap:
            ev_s[base + cnt] = s
            ev_i[base + cnt] = min(i, j)
            ev_j[base + cnt] = max(i, j)
        return cnt + 1
    return cnt


@pjit
def _sweep_events(nc, start, x0, dx, e, a, r, L, lip, rho, half, cap, ev_s, ev_i, ev_j,
                  ev_n):
    """Contacts between the small aggregates of each column and of its half-stencil
    neighbours, by merge sweeps in x3 within the window rho (periodic in x3). One buffer of
    `cap` events per chunk of columns; ev_n[chunk] > cap means the caller must retry."""
    ncol = nc * nc
    nch = ev_n.shape[0]
    per = (ncol + nch - 1) // nch
    for ch in prange(nch):
        cnt = 0
        base = ch * cap
        for col in range(ch * per, min(ncol, (ch + 1) * per)):
            i0 = start[col]
            i1 = start[col + 1]
            if i0 == i1:
                continue
            cx = col // nc
            cy = col % nc
            # the column with itself
            for i in range(i0, i1):
                zi = x0[i, 2]
                j = i + 1
                while j < i1 and x0[j, 2] - zi <= rho:
                    cnt = _record(_sweep_pair(x0, dx, e, a, r, i, j, 0.0, 0.0, 0.0, lip),
                                  i, j, cnt, cap, base, ev_s, ev_i, ev_j)
                    j += 1
                if zi < rho:
                    j = i1 - 1
                    while j > i and x0[j, 2] - L >= zi - rho:
                        cnt = _record(_sweep_pair(x0, dx, e, a, r, i, j, 0.0, 0.0, -L, lip),
                                      i, j, cnt, cap, base, ev_s, ev_i, ev_j)
                        j -= 1
            # with the four neighbour columns of the half stencil
            for o in range(half.shape[0]):
                nx, sx = _wrap_index(cx + half[o, 0], nc, L)
                ny, sy = _wrap_index(cy + half[o, 1], nc, L)
                col2 = nx * nc + ny
                j0 = start[col2]
                j1 = start[col2 + 1]
                if j0 == j1:
                    continue
                lo = j0
                for i in range(i0, i1):
                    zi = x0[i, 2]
                    while lo < j1 and x0[lo, 2] < zi - rho:
                        lo += 1
                    j = lo
                    while j < j1 and x0[j, 2] <= zi + rho:
                        cnt = _record(_sweep_pair(x0, dx, e, a, r, i, j, sx, sy, 0.0, lip),
                                      i, j, cnt, cap, base, ev_s, ev_i, ev_j)
                        j += 1
                    if zi < rho:
                        j = j1 - 1
                        while j >= j0 and x0[j, 2] - L >= zi - rho:
                            cnt = _record(_sweep_pair(x0, dx, e, a, r, i, j, sx, sy, -L, lip),
                                          i, j, cnt, cap, base, ev_s, ev_i, ev_j)
                            j -= 1
                    if zi > L - rho:
                        j = j0
                        while j < j1 and x0[j, 2] + L <= zi + rho:
                            cnt = _record(_sweep_pair(x0, dx, e, a, r, i, j, sx, sy, L, lip),
                                          i, j, cnt, cap, base, ev_s, ev_i, ev_j)
                            j += 1
        ev_n[ch] = cnt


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
def _upper_bound(z, lo, hi, value):
    """First index k in [lo, hi) with z[k] > value (z sorted there)."""
    while lo < hi:
        mid = (lo + hi) // 2
        if z[mid] <= value:
            lo = mid + 1
        else:
            hi = mid
    return lo


@jit
def _query_columns(q, s0, x0, dx, a, r, dyn, alive, nc, start, zkey, L, reach, out_s, out_k,
                   nout):
    """Contacts of aggregate q from s0 on with every live non-dynamic aggregate whose start
    lies within `reach` of q's line start (per axis); appended to out_* from index nout.
    zkey holds the x3 of each row at sort time (the sort key of its column)."""
    scale = nc / L
    m = int(math.ceil(reach * scale + 1e-9))
    full = 2 * m + 1 >= nc
    lo = 0 if full else -m
    hi = nc - 1 if full else m
    cq0 = min(int(x0[q, 0] * scale), nc - 1)
    cq1 = min(int(x0[q, 1] * scale), nc - 1)
    zq = x0[q, 2]
    whole = 2.0 * reach >= L
    rq = r[a[q]]
    for o0 in range(lo, hi + 1):
        c0 = o0 if full else (cq0 + o0) % nc
        for o1 in range(lo, hi + 1):
            c1 = o1 if full else (cq1 + o1) % nc
            col = c0 * nc + c1
            k0 = start[col]
            k1 = start[col + 1]
            for part in range(3):
                if whole:
                    if part > 0:
                        break
                    a0, a1 = k0, k1
                elif part == 0:
                    a0 = _lower_bound(zkey, k0, k1, zq - reach)
                    a1 = _upper_bound(zkey, a0, k1, zq + reach)
                elif part == 1:
                    if zq - reach >= 0.0:
                        continue
                    a0 = _lower_bound(zkey, k0, k1, zq - reach + L)
                    a1 = k1
                else:
                    if zq + reach < L:
                        continue
                    a0 = k0
                    a1 = _upper_bound(zkey, k0, k1, zq + reach - L)
                for k in range(a0, a1):
                    if dyn[k] or not alive[k] or k == q:
                        continue
                    s = _pair_time(x0, dx, q, k, rq + r[a[k]], L, s0)
                    if s >= 0.0:
                        if nout < out_s.shape[0]:
                            out_s[nout] = s
                            out_k[nout] = k
                        nout += 1
    return nout


@jit
def _dynamic_events(first_big, n, x0, dx, a, r, dyn, alive, nc, start, zkey, L, e_cut,
                    dx_max, out_s, out_i, out_j):
    """Contacts of the big aggregates (rows first_big..n-1) at the start of the step: with
    the columns and among themselves. Returns the number of events (may exceed the buffer:
    then the caller retries)."""
    nout = 0
    size = out_s.shape[0]
    ks = np.empty(size, dtype=np.int64)
    ss = np.empty(size)
    for q in range(first_big, n):
        dq = math.sqrt(dx[q, 0] ** 2 + dx[q, 1] ** 2 + dx[q, 2] ** 2)
        nq = _query_columns(q, 0.0, x0, dx, a, r, dyn, alive, nc, start, zkey, L,
                            r[a[q]] + dq + e_cut + dx_max, ss, ks, 0)
        for k in range(min(nq, size)):
            if nout < size:
                out_s[nout] = ss[k]
                out_i[nout] = min(q, ks[k])
                out_j[nout] = max(q, ks[k])
            nout += 1
        nout += max(0, nq - size)
        for k in range(q + 1, n):
            s = _pair_time(x0, dx, q, k, r[a[q]] + r[a[k]], L, 0.0)
            if s >= 0.0:
                if nout < size:
                    out_s[nout] = s
                    out_i[nout] = q
                    out_j[nout] = k
                nout += 1
    return nout


def candidate_events(grid, start, x0, dx, e, a, r, dyn):
    """Every first contact in the step between the n aggregates as they stand at its start
    (before any merge), from arrays in the order of `cells.sort_by_column`: arrays
    (s, i, j) with i < j, in no particular order."""
    n = a.shape[0]
    ncol = grid.nc ** 2
    zkey = np.ascontiguousarray(x0[:, 2])
    parts_s, parts_i, parts_j = [], [], []
    if not grid.all_pairs:
        nch = int(min(256, ncol))
        cap = 64
        while True:
            ev_s = np.empty(nch * cap)
            ev_i = np.empty(nch * cap, dtype=np.int64)
            ev_j = np.empty(nch * cap, dtype=np.int64)
            ev_n = np.zeros(nch, dtype=np.int64)
            _sweep_events(grid.nc, start, x0, dx, e, a, r, grid.L, grid.lip, grid.rho, _HALF,
                          cap, ev_s, ev_i, ev_j, ev_n)
            if ev_n.max(initial=0) <= cap:
                break
            cap = int(2 * ev_n.max())
        keep = (np.arange(cap)[None, :] < ev_n[:, None]).ravel()
        parts_s, parts_i, parts_j = [ev_s[keep]], [ev_i[keep]], [ev_j[keep]]
    first_big = int(start[ncol])
    if first_big < n:
        alive = np.ones(n, dtype=np.uint8)
        size = 256
        while True:
            o_s = np.empty(size)
            o_i = np.empty(size, dtype=np.int64)
            o_j = np.empty(size, dtype=np.int64)
            k = _dynamic_events(first_big, n, x0, dx, a, r, dyn, alive, grid.nc, start, zkey,
                                grid.L, grid.e_cut, grid.dx_max, o_s, o_i, o_j)
            if k <= size:
                break
            size = 2 * k
        parts_s.append(o_s[:k])
        parts_i.append(o_i[:k])
        parts_j.append(o_j[:k])
    if not parts_s:
        return np.zeros(0), np.zeros(0, np.int64), np.zeros(0, np.int64)
    return np.concatenate(parts_s), np.concatenate(parts_i), np.concatenate(parts_j)


@jit
def _retally(count, exposure, last, size, delta, t):
    """Change the number of aggregates of `size` by delta at time t, closing its exposure
    (time-integrated count) up to t first."""
    exposure[size] += count[size] * (t - last[size])
    last[size] = t
    count[size] += delta


@jit
def _resolve_kernel(ev_s, ev_i, ev_j, x0, dx, v, a, r, dyn, dyn_list, n_dyn, nc, start, zkey,
                    L, e_cut, dx_max, t0, h, count, exposure, last, coll_a, coll_b):
    """Merge the contacts in time order, chaining; returns the number of merges."""
    n = a.shape[0]
    alive = np.ones(n, dtype=np.uint8)
    ver = np.zeros(n, dtype=np.int64)
    heap = [(0.0, 0, 0, 0, 0)]
    heap.pop()
    for k in range(ev_s.shape[0]):
        heap.append((ev_s[k], ev_i[k], ev_j[k], 0, 0))
    heapq.heapify(heap)
    buf_s = np.empty(64)
    buf_k = np.empty(64, dtype=np.int64)
    merges = 0
    while len(heap) > 0:
        s, i, j, vi, vj = heapq.heappop(heap)
        if not alive[i] or not alive[j] or ver[i] != vi or ver[j] != vj:
            continue
        ai = a[i]
        aj = a[j]
        anew = ai + aj
        f = aj / anew
        for d in range(3):
            rel = _wrap_delta(x0[j, d] - x0[i, d] + (dx[j, d] - dx[i, d]) * s, L)
            dnew = dx[i, d] + f * (dx[j, d] - dx[i, d])
            xv = x0[i, d] + dx[i, d] * s + f * rel - dnew * s
            xv -= L * math.floor(xv / L)
            x0[i, d] = xv - L if xv >= L else xv
            dx[i, d] = dnew
            v[i, d] = (ai * v[i, d] + aj * v[j, d]) / anew
        a[i] = anew
        alive[j] = 0
        ver[i] += 1
        t = t0 + s * h
        _retally(count, exposure, last, ai, -1, t)
        _retally(count, exposure, last, aj, -1, t)
        _retally(count, exposure, last, anew, 1, t)
        coll_a[merges] = ai
        coll_b[merges] = aj
        merges += 1
        if not dyn[i]:
            dyn[i] = 1
            dyn_list[n_dyn] = i
            n_dyn += 1
        # search the merged aggregate again for the rest of the step
        dq = math.sqrt(dx[i, 0] ** 2 + dx[i, 1] ** 2 + dx[i, 2] ** 2)
        while True:
            nq = _query_columns(i, s, x0, dx, a, r, dyn, alive, nc, start, zkey, L,
                                r[anew] + dq + e_cut + dx_max, buf_s, buf_k, 0)
            if nq <= buf_s.shape[0]:
                break
            buf_s = np.empty(2 * nq)
            buf_k = np.empty(2 * nq, dtype=np.int64)
        for k in range(nq):
            lo = min(i, buf_k[k])
            hi = max(i, buf_k[k])
            heapq.heappush(heap, (buf_s[k], lo, hi, ver[lo], ver[hi]))
        for p in range(n_dyn):
            k = dyn_list[p]
            if k == i or not alive[k]:
                continue
            sk = _pair_time(x0, dx, i, k, r[anew] + r[a[k]], L, s)
            if sk >= 0.0:
                lo = min(i, k)
                hi = max(i, k)
                heapq.heappush(heap, (sk, lo, hi, ver[lo], ver[hi]))
    for k in range(n):
        if not alive[k]:
            a[k] = 0
    return merges


def resolve(grid, start, x0, dx, e, v, a, r, t0, h, count, exposure, last):
    """Merge every contact of the step in time order, chaining, in place.

    x0, dx, e, v, a are the n live aggregates in column order (`cells.sort_by_column`);
    merged slots get their centre-of-mass line, absorbed slots are left with a = 0 (the caller
    compacts). count, exposure, last are the size tallies (`_retally`), closed at each merge
    time t0 + s h. Returns the sizes (a_i, a_j) of each merge, in merge order.
    """
    n = a.shape[0]
    first_big = int(start[grid.nc ** 2])
    dyn = np.zeros(n, dtype=np.uint8)
    dyn[first_big:] = 1
    ev_s, ev_i, ev_j = candidate_events(grid, start, x0, dx, e, a, r, dyn)
    if ev_s.shape[0] == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    dyn_list = np.empty(n, dtype=np.int64)
    dyn_list[:n - first_big] = np.arange(first_big, n)
    zkey = np.ascontiguousarray(x0[:, 2])
    coll_a = np.empty(n, dtype=np.int64)
    coll_b = np.empty(n, dtype=np.int64)
    merges = _resolve_kernel(ev_s, ev_i, ev_j, x0, dx, v, a, r, dyn, dyn_list, n - first_big,
                             grid.nc, start, zkey, grid.L, grid.e_cut, grid.dx_max, t0, h,
                             count, exposure, last, coll_a, coll_b)
    return coll_a[:merges], coll_b[:merges]


@jit
def _brute_force_kernel(x0, dx, a, r, L, cap, out_s, out_i, out_j):
    n = a.shape[0]
    cnt = 0
    for i in range(n):
        for j in range(i + 1, n):
            s = _pair_time(x0, dx, i, j, r[a[i]] + r[a[j]], L, 0.0)
            if s >= 0.0:
                if cnt < cap:
                    out_s[cnt] = s
                    out_i[cnt] = i
                    out_j[cnt] = j
                cnt += 1
    return cnt


def brute_force_events(x0, dx, a, r, L):
    """All first contacts by testing every pair: the reference for `candidate_events`."""
    cap = 1024
    while True:
        s = np.empty(cap)
        i = np.empty(cap, dtype=np.int64)
        j = np.empty(cap, dtype=np.int64)
        k = _brute_force_kernel(x0, dx, a, r, L, cap, s, i, j)
        if k <= cap:
            return s[:k], i[:k], j[:k]
        cap = 2 * k
