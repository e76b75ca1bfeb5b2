"""Work the particle engine skips, each against the engine with the skip turned off
(`particle_model.Skips`) or against an independent reference. What each saves is measured
by `reports.benchmarks.particle_skips`.

1. inertialess motion where h/St > 40: the velocity set to w, no decay arithmetic
   (reference: the exact exponential update everywhere, `Skips(inertialess=False)`);
2. S only at aggregates that can break at the box-wide bound of S (`flow.shear_bound`), and
   no break-up pass at all when even the largest cannot (reference: S at every aggregate);
3. no break-up pass when fragmentation is off (reference: a scene where nothing can break);
4. no contact search when aggregation is off (reference: contacts on, radii too small to
   touch);
5. the candidate-pair list reused between builds (reference: a rebuild every step, and a
   brute-force test of every pair at every step);
6. size tallies closed at events instead of accumulated every step (reference: the per-step
   histogram);
7. realizations beyond run.target_error not run (reference: the full set of seeds).
"""

import math
import warnings

import numpy as np
import pytest

from compare.base.scene import load_scene
from particle_model import brute_force, collide, flow
from particle_model.engine import Simulation, Skips
from particle_model.output import to_dataset

L = 4.0


def _scene(**changes):
    """The `quick` scene cut down to a few thousand primaries and a few steps."""
    base = {"particles.N0": 3000, "particles.r1": 0.05, "run.dt": 0.01, "run.t_end": 2.0}
    base.update({k.replace("__", "."): v for k, v in changes.items()})
    return load_scene("quick").updated(base)


def _run(scene, seed, **skips):
    sim = Simulation(scene, seed=seed, skips=Skips(**skips))
    sim.advance()
    return sim, to_dataset(sim)


def _same_data(one, two, rtol=0.0):
    """Every variable and coordinate equal (bit for bit when rtol = 0); attributes aside."""
    assert set(one.variables) == set(two.variables)
    for name in one.variables:
        x, y = one[name].values, two[name].values
        assert x.shape == y.shape, name
        if rtol == 0.0 or x.dtype.kind != "f":
            assert np.array_equal(x, y, equal_nan=True), name
        else:
            assert np.allclose(x, y, rtol=rtol, atol=0.0, equal_nan=True), name


def _sorted_state(sim):
    s = sim.state
    order = np.lexsort((s["x"][:, 2], s["x"][:, 1], s["x"][:, 0]))
    return s["x"][order], s["v"][order], s["a"][order]


# -- 1. inertialess motion ---------------------------------------------------------------


@pytest.mark.parametrize("St1", [1e-5, 2.4e-4, 0.0])
def test_inertialess_skip_changes_nothing(St1):
    """Runs with merges and break-ups, with the skip and with the exact exponential update
    for every size, at the paper's stiffness (h/St1 = 1000: e^(-h/St) is 0), just above the
    switch (h/St1 = 42: e^(-h/St) = 6e-19) and at St1 = 0: the same run, bit for bit, but
    for velocities that differ by (V - w) e^(-h/St) (round-off). The position keeps its lag
    St (V - w) on both paths."""
    scene = _scene(particles__St1=St1, aggregates__gamma=1.5, run__t_end=1.0)
    skip, ds_skip = _run(scene, 1)
    exact, ds_exact = _run(scene, 1, inertialess=False)
    assert exact.tables.inertial.all() and not skip.tables.inertial[1]
    assert ds_skip.identical(ds_exact)
    assert int(ds_skip.collisions.sum()) > 300 and int(ds_skip.breakups.sum()) > 50
    n = skip.n
    assert np.array_equal(skip.x[:n], exact.x[:n])
    assert np.abs(skip.v[:n] - exact.v[:n]).max() <= 1e-16


# -- 2. S only where an aggregate can break ---------------------------------------------


@pytest.mark.parametrize("gamma", [1.5, 4.0, 20.0])
def test_shear_bound_skip_changes_nothing(gamma):
    """Bit for bit the same run as evaluating S at every aggregate, with fewer points."""
    scene = _scene(aggregates__gamma=gamma)
    skip_sim, skip = _run(scene, 2)
    every_sim, every = _run(scene, 2, shear_bound=False)
    assert skip.identical(every)
    skipped, all_points = (s.counters["shear_points"] for s in (skip_sim, every_sim))
    assert skipped <= all_points
    if gamma < 2.0:  # S_crit(2) below any bound: everybody is checked, many break
        assert int(skip.breakups.sum()) > 50
    if gamma > 10.0:  # small aggregates are never checked
        assert skipped < 0.5 * all_points


def test_shear_bound_holds_at_every_point():
    """S <= 2 (2 pi / L) sum_k |k| |u_k| at random points of random flows, several mode
    sets: the bound the skip relies on."""
    rng = np.random.default_rng(3)
    for kmax2 in (1, 3, 6):
        modes = flow.modes_from_scene(_scene(flow__kmax2=kmax2))
        for _ in range(20):
            u_hat = flow.projected(modes, flow.stationary_amplitudes(modes, rng))
            S = flow.shear(modes, u_hat, rng.uniform(0.0, L, (2000, 3)))
            assert S.max() <= flow.shear_bound(modes, u_hat)


# -- 3. no break-up pass when fragmentation is off --------------------------------------


def test_fragmentation_off_equals_a_scene_where_nothing_can_break():
    _, off = _run(_scene(run__fragmentation=False), 4)
    _, strong = _run(_scene(aggregates__gamma=1e12), 4)
    _same_data(off, strong)
    assert int(off.collisions.sum()) > 300


# -- 4. no contact search when aggregation is off ---------------------------------------


def test_aggregation_off_equals_contacts_that_cannot_happen():
    """Primaries with aggregation off, against aggregation on with radii of 1e-9 (the search
    runs, sorts the slots into columns and finds nothing): the same aggregates, bit for bit,
    up to the order of the slots."""
    off, ds_off = _run(_scene(run__aggregation=False, particles__r1=1e-9), 5)
    on, ds_on = _run(_scene(particles__r1=1e-9), 5)
    assert int(ds_on.collisions.sum()) == 0
    for one, two in zip(_sorted_state(off), _sorted_state(on)):
        assert np.array_equal(one, two)
    _same_data(ds_off, ds_on)


# -- 5. candidate-pair list reused between builds ---------------------------------------


def test_list_reuse_equals_a_rebuild_every_step():
    """Without break-ups (whose random draws follow the slot order, which builds change),
    reuse and a rebuild every step give the same merges at the same times: the same
    counts and tallies, and exposures and positions equal to round-off."""
    scene = _scene(run__fragmentation=False)
    reuse, ds_reuse = _run(scene, 6)
    fresh, ds_fresh = _run(scene, 6, list_reuse=False)
    n_reuse, n_fresh = reuse.counters["builds"], fresh.counters["builds"]
    assert n_reuse < 0.5 * n_fresh and n_fresh == fresh.time_grid.n_steps
    for name in ("n_aggregates", "collisions", "size_snapshots"):
        assert np.array_equal(ds_reuse[name].values, ds_fresh[name].values), name
    _same_data(ds_reuse, ds_fresh, rtol=1e-12)
    (x1, v1, a1), (x2, v2, a2) = _sorted_state(reuse), _sorted_state(fresh)
    assert np.array_equal(a1, a2)
    assert np.abs((x1 - x2 + L / 2) % L - L / 2).max() < 1e-12
    assert np.abs(v1 - v2).max() < 1e-12


@pytest.mark.parametrize("changes", [
    {},  # the quick scene's stiffness, merges and break-ups
    {"particles.St1": 0.01, "particles.W1": 0.3, "run.dt": 0.02},  # inertial, settling
    {"particles.N0": 1200, "particles.r1": 0.09, "aggregates.gamma": 20.0},  # big ones
], ids=["quick", "inertial", "big"])
def test_reused_list_finds_the_brute_force_contacts_every_step(monkeypatch, changes):
    scene = _scene(particles__N0=2000, particles__r1=0.06, run__t_end=0.6).updated(changes)
    original = collide.candidate_events
    seen = dict(steps=0, reused=0, contacts=0)

    def checked(nb, x0, dx, a, r, *rest):
        out = original(nb, x0, dx, a, r, *rest)
        _, bi, bj = brute_force.brute_force_events(x0, dx, a, r, L)
        assert set(zip(out[1].tolist(), out[2].tolist())) == set(zip(bi.tolist(),
                                                                      bj.tolist()))
        seen["steps"] += 1
        seen["reused"] += nb.steps > 0
        seen["contacts"] += len(bi)
        return out

    monkeypatch.setattr(collide, "candidate_events", checked)
    sim, _ = _run(scene, 7)
    assert seen["steps"] == sim.time_grid.n_steps and seen["contacts"] > 100
    assert seen["reused"] > 0.3 * seen["steps"]


# -- 6. tallies closed at events ----------------------------------------------------------


def _count_changes(tal):
    """How many single-size count changes the merges and break-ups so far made."""
    nf = np.arange(tal.fragments_per_event.shape[0])
    return 3 * tal.collisions.total + int(((1 + nf) * tal.fragments_per_event).sum())


def test_event_closed_exposure_equals_the_per_step_histogram():
    """The time-averaged distribution from exposures closed at each merge and break-up,
    against the left Riemann sum of the histogram at every step boundary of the averaging
    window: they differ only by the part of a step between an event and the next step
    boundary, at most h per count change."""
    scene = _scene(aggregates__gamma=2.0)
    sim = Simulation(scene, seed=8)
    tg, tal = sim.time_grid, sim.tallies
    sim.advance(tg.average_from)
    changes = _count_changes(tal)
    riemann = tg.h * tal.count.astype(float)

    def add(s):
        if s.step < tg.n_steps:
            riemann[:] += tg.h * s.tallies.count

    sim.advance(on_step=add)
    ds = to_dataset(sim)
    changes = _count_changes(sim.tallies) - changes
    window = tg.t_end - tg.average_from * tg.h
    exact = ds.steady_distribution.values * window
    K = exact.size
    assert changes > 1000
    gap = np.abs(exact - riemann[1:K + 1]).sum() + riemann[K + 1:].sum()
    assert gap <= changes * tg.h
    assert gap > 0.0  # events do fall inside steps
    assert math.isclose(exact @ np.arange(1, K + 1), sim.N0 * window, rel_tol=1e-12)


# -- the benchmark's savings lines ---------------------------------------------------------


def test_benchmark_measures_every_skip():
    """`reports.benchmarks.particle_skips` times each skip on and off (tiny run here):
    one line per skip, and the skip-off runs do the work the skip avoids."""
    from reports.benchmarks import particle_skips as ps
    from reports.benchmarks.particle_plan import accuracy_scene

    scene = accuracy_scene().updated({"particles.N0": 1000, "run.t_end": 1.0})
    runs = {f"skip:{v}": [ps.skip_run(v, scene.to_json(), 0)] for v in ps.SKIP_VARIANTS}
    text = "\n".join(ps.skip_lines(runs))
    for skip in ("inertialess", "S_crit(a) <", "list reused", "aggregation is off",
                 "fragmentation is off", "tallies closed"):
        assert skip in text
    by = {r[0]["variant"]: r[0] for r in runs.values()}
    base = by["base"]
    assert by["list_reuse_off"]["builds"] == base["steps"] > base["builds"]
    assert by["shear_bound_off"]["shear_points"] >= base["shear_points"]
    assert by["fragmentation_off"]["shear_points"] == 0
    assert by["inertialess_off"]["inertialess_up_to"] == 0 < base["inertialess_up_to"]


# -- 7. realizations beyond run.target_error ----------------------------------------------


def test_target_error_stops_at_the_first_sufficient_realization(monkeypatch):
    """With run.target_error the runs stop at the first R >= 3 whose standard error of
    alpha_inf is within the target (checked by brute force on the full set); the runs made
    are the first R of the full set, bit for bit; a target no R meets runs them all."""
    from compare.analysis import observables as ob
    from compare.analysis import runner

    scene = _scene(particles__N0=1500, run__t_end=3.0, run__dt=0.05, run__realizations=6)
    full = runner.run_particle(scene, progress=False)
    assert len(full) == 6
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ob.NotSteadyWarning)
        alphas = [ob.alpha_inf(ds, window=scene.run.window).value for ds in full]
    rel = [np.std(alphas[:R], ddof=1) / np.sqrt(R) / np.mean(alphas[:R]) for R in range(2, 7)]
    # the least error over R = 3..5 as the target: the scan stops at its first R
    target = min(rel[1:4])
    expected = next(R for R in range(3, 7) if rel[R - 2] <= target)
    calls = []
    real = runner.run_realization
    monkeypatch.setattr(runner, "run_realization",
                        lambda scene, seed, **k: calls.append(seed) or real(scene, seed, **k))
    got = runner.run_particle(scene.updated({"run.target_error": target}), progress=False)
    assert len(got) == expected < 6 and calls == list(range(expected))
    for one, two in zip(got, full):
        _same_data(one, two)
    calls.clear()
    assert len(runner.run_particle(scene.updated({"run.target_error": 1e-9}),
                                   progress=False)) == 6 and len(calls) == 6

