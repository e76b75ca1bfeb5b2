"""Contact detection and merging: the column search finds exactly the pairs and times of a
brute-force test of all pairs; merging in time order matches a brute-force event-driven
reference, conserving mass, momentum and the periodic centre of mass."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from compare.base.scene import Scene
from particle_model import (
    brute_force,
    cells,
    collide,
    columns,
    contact,
    flow,
    merge,
    motion,
    neighbours,
)
from particle_model.engine import Simulation

L = 4.0
R_TABLE = 0.02 * np.arange(20001.0) ** 0.5  # r_a = a^(1/2) r1, r1 = 0.02


def _scene(changes):
    base = {"particles.N0": 20000, "particles.r1": 0.02}
    base.update(changes)
    return Scene(name="test").updated(base)


def _build(x0, dx, a, e, lip, grid=None, v=None):
    """The engine's build: sort into columns, list close pairs, mark the dynamic slots."""
    n = a.shape[0]
    v = np.zeros((n, 3)) if v is None else v
    state = (x0.copy(), dx.copy(), v.copy(), a.copy(), e.copy())
    spare = tuple(np.empty_like(s) for s in state)
    nb, (xs, dxs, vs, as_, es), n = neighbours.build(L, n, n, state, spare, R_TABLE, lip,
                                                     grid=grid)
    first = 0 if nb.grid.all_pairs else nb.first_big
    dyn = np.zeros(n, np.uint8)
    dyn[first:] = 2 if nb.grid.all_pairs else 1
    dyn_list = np.zeros(n, dtype=np.int64)
    dyn_list[:n - first] = np.arange(first, n)
    M, n_dyn, failed = neighbours.drift_bounds(nb, n, as_, dyn, es, np.zeros(n), dyn_list,
                                               n - first, lip)
    assert failed == 0  # a fresh list holds every listed slot
    drift = (es, np.zeros(n), xs.copy(), lip, M)
    return nb, xs, dxs, vs, as_, es, dyn, dyn_list[:n_dyn], M, drift


def _candidates_vs_brute_force(x0, dx, a, e, lip, grid=None):
    nb, xs, dxs, vs, as_, es, dyn, dyn_list, M, drift = _build(x0, dx, a, e, lip, grid)
    s, i, j = collide.candidate_events(nb, xs, dxs, as_, R_TABLE, dyn, dyn_list,
                                       dyn_list.shape[0], drift)
    bs, bi, bj = brute_force.brute_force_events(xs, dxs, as_, R_TABLE, L)
    found = dict(zip(zip(i.tolist(), j.tolist()), s))
    brute = dict(zip(zip(bi.tolist(), bj.tolist()), bs))
    assert len(found) == len(s)  # every pair once
    assert found.keys() == brute.keys()
    for key, t in brute.items():
        assert abs(found[key] - t) <= 1e-9
    return len(brute), int(dyn_list.shape[0])


def _configuration(kind, rng, n=3000):
    x0 = rng.uniform(0.0, L, (n, 3))
    dx = rng.normal(0.0, 0.02, (n, 3))
    a = rng.choice([1] * 40 + [2, 3, 5, 8, 40], n)
    a[:6] = [200, 300, 5000, 700, 40, 1500]  # a few big ones, one larger than the columns
    if kind == "corner":  # crowd the periodic corner so that pairs straddle every face
        x0[:600] = rng.uniform(-0.15, 0.15, (600, 3)) % L
    if kind == "top":
        x0[:400, 2] = rng.uniform(L - 0.1, L, 400)
        x0[400:800, 2] = rng.uniform(0.0, 0.1, 400)
    return x0, dx, a


@pytest.mark.parametrize("kind", ["uniform", "corner", "top", "three_columns", "all_pairs"])
def test_column_search_finds_the_brute_force_contacts(kind):
    rng = np.random.default_rng(sum(map(ord, kind)))
    x0, dx, a = _configuration(kind, rng)
    e = R_TABLE[a] + np.sqrt((dx ** 2).sum(1))  # plain bound: |w| <= |dx_i| + |dx_j|
    grid = None
    if kind == "three_columns":
        R = np.empty(a.shape[0])
        life, _ = cells.list_radii(L, a.shape[0], a.shape[0], a, e, R_TABLE, 1.0, R)
        auto = cells.plan_grid(L, a.shape[0], a.shape[0], R, a, life)
        grid = cells.ColumnGrid(nc=3, R_cut=auto.R_cut, L=L, life=life)
    if kind == "all_pairs":
        grid = cells.ColumnGrid(nc=1, R_cut=-1.0, L=L)
    contacts, dynamic = _candidates_vs_brute_force(x0, dx, a, e, 1.0, grid)
    assert contacts > 300
    assert dynamic >= 6


def test_column_search_with_the_flow_lipschitz_bound():
    """Displacements from the synthetic flow: the search uses extents r + |dx - u h - W1 n h|
    and the factor 1 / (1 - G h), G the box-wide bound of |grad u|."""
    scene = _scene({"particles.St1": 0.005})
    modes = flow.modes_from_scene(scene)
    rng = np.random.default_rng(7)
    u_hat = flow.projected(modes, flow.stationary_amplitudes(modes, rng))
    n = 4000
    x0 = rng.uniform(0.0, L, (n, 3))
    a = rng.choice([1] * 30 + [2, 4, 9], n)
    a[:20] = 30
    a[20:40] = 100
    h = 0.05
    G = flow.shear_bound(modes, u_hat)
    assert G * h < 0.5
    tables = motion.SizeTables.build(scene, h, int(a.max()))
    u = flow.velocity(modes, u_hat, x0)
    v = u + rng.normal(0.0, 0.1, (n, 3))  # inertial lags
    dx = np.zeros((n, 3))
    e = np.zeros(n)
    motion.move(tables, a, v, u, h, dx, e)
    lip = 1.0 / (1.0 - G * h)
    plain = R_TABLE[a] + np.sqrt((dx ** 2).sum(1))
    assert e.mean() < plain.mean()  # tighter than the plain bound on average
    contacts, _ = _candidates_vs_brute_force(x0, dx, a, e, lip)
    assert contacts > 50


@pytest.mark.parametrize("changes", [
    {},  # primaries at the paper's stiffness: inertialess
    {"particles.St1": 0.003, "particles.W1": 0.2, "aggregates.gamma": 3.0,
     "run.dt": 0.02},  # inertial, settling
], ids=["inertialess", "inertial"])
@pytest.mark.parametrize("after", [columns.CACHE_AFTER, 1], ids=["cache-later", "cache-now"])
def test_every_step_of_a_run_finds_the_brute_force_contacts(monkeypatch, changes, after):
    """The candidate list is reused between builds: at every step of real runs (merges,
    break-ups, dynamic slots, rebuilds) it gives exactly the brute-force contacts; so do the
    dynamic slots' candidate caches when every search goes through them (after = 1)."""
    monkeypatch.setattr(columns, "CACHE_AFTER", after)
    scene = _scene({"particles.N0": 2500, "particles.r1": 0.04, "run.dt": 0.05,
                    "run.t_end": 2.0, **changes})
    original = collide.candidate_events
    seen = {"steps": 0, "contacts": 0, "reused": 0}

    def checked(nb, x0, dx, a, r, dyn, dyn_list, n_dyn, drift):
        out = original(nb, x0, dx, a, r, dyn, dyn_list, n_dyn, drift)
        bs, bi, bj = brute_force.brute_force_events(x0, dx, a, r, L)
        assert set(zip(out[1].tolist(), out[2].tolist())) == set(zip(bi.tolist(),
                                                                      bj.tolist()))
        seen["steps"] += 1
        seen["contacts"] += len(bs)
        seen["reused"] += nb.steps > 0
        return out

    monkeypatch.setattr(collide, "candidate_events", checked)
    sim = Simulation(scene, seed=3)
    sim.advance()
    assert seen["steps"] == sim.time_grid.n_steps
    assert seen["contacts"] > 100
    assert seen["reused"] >= 10  # steps served by a list built at an earlier step
    # ... and most listed pairs were skipped by the drift bound, not tested
    c = sim.counters
    assert 0 < c["listed_pairs_tested"] < 0.5 * c["listed_pair_steps"], c
    assert sim.tallies.breakups.sum() > 0 or not changes


@settings(max_examples=300, deadline=None)
@given(st.lists(st.floats(-0.3, 0.3), min_size=6, max_size=6), st.floats(0.01, 0.2))
def test_contact_fraction_is_the_first_approaching_contact(dw, R):
    d, w = np.array(dw[:3]), np.array(dw[3:])
    s = contact.contact_fraction(*d, *w, R, 1.0)
    grid = np.linspace(0.0, 1.0, 20001)
    dist = np.sqrt(((d[None] + grid[:, None] * w[None]) ** 2).sum(1))
    approaching = (d[None] + grid[:, None] * w[None]) @ w < 0.0
    touching = (dist <= R) & approaching
    if s < 0.0:
        assert not touching[:-1].any()
    else:
        at = d + s * w
        assert np.dot(at, w) < 0.0 or np.dot(d, w) < 0.0
        if np.dot(d, d) > R * R:
            assert math.isclose(np.sqrt(np.dot(at, at)), R, rel_tol=1e-9)
            assert not touching[grid < s - 1e-4].any()
        else:
            assert s == 0.0


def test_touching_fragments_merge_only_while_approaching():
    r = R_TABLE[1]
    d = np.array([2 * r, 0.0, 0.0])
    assert contact.contact_fraction(*d, 0.01, 0.0, 0.0, 2 * r, 1.0) == -1.0  # separating
    assert contact.contact_fraction(*d, -0.01, 0.0, 0.0, 2 * r, 1.0) == 0.0  # approaching
    assert contact.contact_fraction(*d, 0.0, 0.01, 0.0, 2 * r, 1.0) == -1.0  # grazing


def _reference_resolve(x0, dx, v, a, L):
    """Brute-force event-driven merging: repeatedly the earliest approaching contact among
    all live pairs, from the current time on; ties by (i, j); lower slot keeps."""
    x0, dx, v, a = x0.copy(), dx.copy(), v.copy(), a.copy()
    alive = np.ones(a.shape[0], bool)
    s_now = 0.0
    merges = []
    while True:
        best = None
        idx = np.flatnonzero(alive)
        for p, i in enumerate(idx):
            for j in idx[p + 1:]:
                w = dx[j] - dx[i]
                d = x0[j] - x0[i] + w * s_now
                d -= L * np.round(d / L)
                R = R_TABLE[a[i]] + R_TABLE[a[j]]
                b = d @ w
                if b >= 0:
                    continue
                c = d @ d - R * R
                if c <= 0:
                    s = s_now
                else:
                    disc = b * b - (w @ w) * c
                    if disc < 0:
                        continue
                    s = s_now + (-b - math.sqrt(disc)) / (w @ w)
                    if s > 1.0:
                        continue
                key = (s, i, j)
                if best is None or key < best:
                    best = key
        if best is None:
            return x0, dx, v, a, alive, merges
        s, i, j = best
        s_now = s
        f = a[j] / (a[i] + a[j])
        rel = x0[j] - x0[i] + (dx[j] - dx[i]) * s
        rel -= L * np.round(rel / L)
        dnew = dx[i] + f * (dx[j] - dx[i])
        xv = x0[i] + dx[i] * s + f * rel - dnew * s
        x0[i] = xv % L
        dx[i] = dnew
        v[i] = (a[i] * v[i] + a[j] * v[j]) / (a[i] + a[j])
        merges.append((int(a[i]), int(a[j])))
        a[i] += a[j]
        alive[j] = False


@pytest.mark.parametrize("sizes, seed", [([1, 1, 1, 2, 3, 7], 8),
                                         ([1, 2, 3, 7, 30, 60, 90], 8),
                                         ([1, 2, 3, 7, 30, 60, 90], 10)],
                         ids=["small", "large", "large-merged-pairs"])
@pytest.mark.parametrize("brute", [merge.BRUTE_MERGES, 0], ids=["default", "x3-order-only"])
def test_merging_matches_brute_force_event_driven_reference_with_chains(monkeypatch, sizes,
                                                                         seed, brute):
    """Chains among listed slots; with large sizes, among dynamic ones too (most merged
    slots become dynamic): those not merged in the step meet a merged aggregate through
    their x3 order (from the first merge on with `brute` 0), and two merged ones meet
    directly (seed 10 has such a pair)."""
    monkeypatch.setattr(merge, "BRUTE_MERGES", brute)
    rng = np.random.default_rng(seed)
    n = 150
    x0 = rng.uniform(0.0, 1.0, (n, 3))  # crowded in one corner of the box, across faces
    x0 = (x0 - 0.5) % L
    dx = rng.normal(0.0, 0.08, (n, 3))
    v = rng.normal(size=(n, 3))
    a = rng.choice(sizes, n)
    e = R_TABLE[a] + np.sqrt((dx ** 2).sum(1))
    nb, xs, dxs, vs, as_, es, dyn, dyn_list, M, drift = _build(x0, dx, a, e, 1.0, v=v)
    assert not nb.grid.all_pairs
    ref = _reference_resolve(xs, dxs, vs, as_, L)
    M0, P0 = as_.sum(), (as_[:, None] * vs).sum(0)
    K = 2 * as_.max() * n
    count = np.zeros(K, np.int64)
    np.add.at(count, as_, 1)
    exposure, last = np.zeros(K), np.zeros(K)
    dyn_room = np.zeros(n, np.int64)
    dyn_room[:dyn_list.shape[0]] = dyn_list
    ai, aj, _ = merge.resolve(nb, xs, dxs, vs, as_, R_TABLE, dyn, dyn_room,
                                dyn_list.shape[0], drift, 0.0, 1.0, count, exposure, last)
    rx, rdx, rv, ra, ralive, rmerges = ref
    assert len(rmerges) >= 20
    assert sorted(zip(ai.tolist(), aj.tolist())) == sorted(rmerges)
    assert np.array_equal(as_ > 0, ralive)
    live = ralive
    assert np.array_equal(as_[live], ra[live])
    assert np.allclose(dxs[live], rdx[live], rtol=0, atol=1e-12)
    assert np.allclose(vs[live], rv[live], rtol=0, atol=1e-12)
    wrapped = (xs[live] - rx[live] + L / 2) % L - L / 2
    assert np.abs(wrapped).max() < 1e-12
    # chains: some aggregate merged more than once in the step
    assert (as_[live] > 7).any()
    # mass and momentum conserved; the size histogram follows the merges
    assert as_.sum() == M0
    assert np.allclose((as_[:, None] * vs).sum(0), P0, rtol=0, atol=1e-12 * np.abs(P0).max())
    assert np.array_equal(count, np.bincount(as_[live], minlength=K))


def test_a_merged_aggregate_meets_a_dynamic_slot_below_all_others_in_x3(monkeypatch):
    """A listed slot merges with a dynamic one at the step's start and then meets a second
    dynamic one lying below it in x3, the merged aggregate above both: the x3 order's
    downward scan must reach past its last entry (a chain the engine once missed)."""
    monkeypatch.setattr(merge, "BRUTE_MERGES", 0)     # the x3 order from the first merge
    rng = np.random.default_rng(3)
    far = rng.uniform(0.0, L, (300, 3))
    far[:, 0] = rng.uniform(2.0, 4.0, 300)            # primaries at rest, away from the three
    x0 = np.vstack([[[1.0, 1.0, 0.50], [1.0, 1.0, 0.45], [1.0, 1.0, 0.15]], far])
    dx = np.zeros_like(x0)
    dx[0] = [0.0, 0.0, -0.01]                         # the listed one sinks into the first
    dx[2] = [0.0, 0.0, 0.05]                          # the second one rises into the merged one
    a = np.ones(x0.shape[0], dtype=np.int64)
    a[1:3] = 50
    e = R_TABLE[a] + np.sqrt((dx ** 2).sum(1))
    nb, xs, dxs, vs, as_, es, dyn, dyn_list, M, drift = _build(x0, dx, a, e, 1.0)
    assert not nb.grid.all_pairs and dyn_list.shape[0] == 2   # the two large ones are dynamic
    ref = _reference_resolve(xs, dxs, vs, as_, L)
    K = 4 * as_.sum()
    count = np.zeros(K, np.int64)
    np.add.at(count, as_, 1)
    dyn_room = np.zeros(as_.shape[0], np.int64)
    dyn_room[:2] = dyn_list
    ai, aj, _ = merge.resolve(nb, xs, dxs, vs, as_, R_TABLE, dyn, dyn_room, 2, drift, 0.0, 1.0,
                              count, np.zeros(K), np.zeros(K))
    assert sorted(ref[5]) == [(1, 50), (51, 50)]                   # the chain of two
    assert sorted(zip(ai.tolist(), aj.tolist())) == sorted(ref[5])


def test_merge_keeps_the_periodic_centre_of_mass():
    x0 = np.array([[L - 0.01, 1.0, 1.0], [0.02, 1.0, 1.0]])  # neighbours across the face
    dx = np.array([[0.05, 0.0, 0.0], [-0.05, 0.0, 0.0]])
    v = np.array([[1.0, 0.0, 0.0], [-2.0, 0.5, 0.0]])
    a = np.array([3, 1], np.int64)
    e = R_TABLE[a] + 0.05
    grid = cells.ColumnGrid(nc=1, R_cut=-1.0, L=L)
    nb, xs, dxs, vs, as_, es, dyn, dyn_list, M, drift = _build(x0, dx, a, e, 1.0, grid, v)
    count = np.zeros(8, np.int64)
    count[[1, 3]] = 1
    ai, aj, _ = merge.resolve(nb, xs, dxs, vs, as_, R_TABLE, dyn, dyn_list.copy(), 2,
                                drift, 0.0, 1.0, count, np.zeros(8), np.zeros(8))
    assert sorted(as_.tolist()) == [0, 4]
    k = int(np.flatnonzero(as_)[0])
    # centre of mass of the two lines at any time: start (3 (L - 0.01) + (L + 0.02)) / 4
    assert math.isclose((xs[k, 0] - L) % L, (3 * -0.01 + 0.02) / 4 % L, abs_tol=1e-12)
    assert np.allclose(dxs[k], (3 * dx[0] + dx[1]) / 4)
    assert np.allclose(vs[k], (3 * v[0] + v[1]) / 4)
    assert count[4] == 1 and count[1] == 0 and count[3] == 0
