"""The engine as a whole: invariants every step, determinism (reruns, thread counts,
checkpoint and resume), the Dataset's contents, the process switches."""

import functools
import json
import subprocess
import sys
from pathlib import Path

import numba
import numpy as np
import pytest

import particle_model
from compare.base import names as nm
from compare.base.scene import Scene, load_scene
from compare.base.threads import one_thread_env
from particle_model import checkpoint as ckpt
from particle_model.engine import Simulation

ROOT = Path(__file__).resolve().parents[2]


def _scene(**changes):
    base = {"particles.N0": 3000, "particles.r1": 0.05, "run.dt": 0.05, "run.t_end": 2.0,
            "aggregates.gamma": 3.0}
    base.update(changes)
    return Scene(name="test").updated(base)


def test_primaries_conserved_and_tallies_consistent_every_step():
    scene = _scene()
    sim = Simulation(scene, seed=1)
    seen = []

    def check(s):
        live = s.a[: s.n] > 0  # dead slots (absorbed) wait for the next build
        a = s.a[: s.n][live]
        assert a.shape[0] == s.n_live and a.sum() == scene.particles.N0
        hist = np.bincount(a, minlength=s.tallies.count.shape[0])
        assert np.array_equal(hist, s.tallies.count)
        x = s.x[: s.n][live]
        assert np.all((x >= 0.0) & (x < scene.flow.L))
        seen.append(s.n_live)

    sim.advance(on_step=check)
    tal = sim.tallies
    assert len(seen) == sim.time_grid.n_steps
    assert tal.collisions.total > 100 and tal.breakups.sum() > 10
    # every primary is somewhere at every time: sum_a a E_a = N0 t_end
    sizes = np.arange(tal.count.shape[0])
    E = tal.closed_exposure(sim.time)
    assert np.isclose((sizes * E).sum(), scene.particles.N0 * sim.time, rtol=1e-12)
    # merges and break-ups balance the change in the number of aggregates
    fragments_made = ((np.arange(tal.fragments_per_event.shape[0]) - 1)
                      * tal.fragments_per_event).sum()
    assert sim.n_live == scene.particles.N0 - tal.collisions.total + fragments_made


def test_dataset_variables_carry_units_and_the_scene():
    scene = _scene()
    ds = particle_model.run(scene, seed=2, t_end=1.0, average_from=0.5)
    for name in list(ds.data_vars) + list(ds.coords):
        assert "units" in ds[name].attrs and "long_name" in ds[name].attrs, name
    assert Scene.from_json(ds.attrs[nm.ATTR_SCENE]) == scene
    assert ds.attrs[nm.ATTR_SCENE_HASH] == scene.content_hash()
    assert ds.attrs[nm.ATTR_SEED] == 2 and ds.attrs[nm.ATTR_MODEL] == "particle"
    assert np.allclose(ds[nm.TIME].values, np.arange(11) * 0.1)
    n = ds[nm.N_AGGREGATES].values
    assert n[0] == scene.particles.N0
    assert np.allclose(ds[nm.MEAN_SIZE].values, scene.particles.N0 / n)
    snaps = ds[nm.SIZE_SNAPSHOTS]
    assert np.all((snaps * snaps[nm.SIZE]).sum(nm.SIZE) == scene.particles.N0)
    steady = ds[nm.STEADY_DISTRIBUTION]
    assert np.isclose(float((steady * steady[nm.SIZE]).sum()), scene.particles.N0)
    coll = ds[nm.COLLISIONS].values
    assert np.all(np.tril(coll, -1) == 0)  # i <= j
    assert int(coll.sum()) + ds[nm.COLLISIONS].attrs["not_listed"] > 0
    frag = ds[nm.BREAKUP_FRAGMENTS].values
    sizes = np.arange(1, frag.shape[0] + 1)
    parents = ds[nm.BREAKUPS].values[: frag.shape[0]]
    assert np.array_equal(frag @ sizes, parents * sizes)  # fragments carry the parents' mass
    fpe = ds[nm.FRAGMENTS_PER_EVENT]
    assert int(fpe.sum()) == int(ds[nm.BREAKUPS].sum())


def test_same_seed_gives_identical_output_and_another_seed_does_not():
    scene = _scene()
    one = particle_model.run(scene, seed=3, t_end=1.0)
    two = particle_model.run(scene, seed=3, t_end=1.0)
    three = particle_model.run(scene, seed=4, t_end=1.0)
    assert one.identical(two)
    assert not np.array_equal(one[nm.N_AGGREGATES].values, three[nm.N_AGGREGATES].values)


def on_two_threads(test):
    """Run the test here where Numba has two threads or more, else in a child pytest with
    NUMBA_NUM_THREADS = 2 (its failure is this test's): never skipped."""
    @functools.wraps(test)
    def run(*args, **kwargs):
        if numba.config.NUMBA_NUM_THREADS >= 2:
            return test(*args, **kwargs)
        env = {**one_thread_env(), "NUMBA_NUM_THREADS": "2"}
        node = f"{Path(__file__).relative_to(ROOT)}::{test.__name__}"
        proc = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
                               node], cwd=ROOT, env=env, capture_output=True, text=True)
        assert proc.returncode == 0 and " passed" in proc.stdout, proc.stdout[-4000:]
    return run


@on_two_threads
def test_result_does_not_depend_on_the_number_of_threads():
    scene = _scene()
    before = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        one = particle_model.run(scene, seed=5, t_end=1.0)
        numba.set_num_threads(2)
        two = particle_model.run(scene, seed=5, t_end=1.0)
    finally:
        numba.set_num_threads(before)
    assert one.identical(two)


@on_two_threads
def test_the_contact_search_in_chunks_on_two_threads_finds_what_one_chunk_finds(monkeypatch):
    """`collide.step_events` in EVENT_CHUNKS chunks on two threads (forced on every step by
    PARALLEL_WORK = 0, with its per-chunk buffers overflowing and retried in this dense
    scene) and in one chunk: the same run, bit for bit."""
    from particle_model import collide

    scene = _scene()
    before = numba.get_num_threads()
    try:
        numba.set_num_threads(2)
        monkeypatch.setattr(collide, "PARALLEL_WORK", 0)
        chunks = particle_model.run(scene, seed=5, t_end=1.0)
        monkeypatch.setattr(collide, "CACHE_CHUNK_ROOM", 1)   # every cache renewed alone
        alone = particle_model.run(scene, seed=5, t_end=1.0)
        monkeypatch.setattr(collide, "PARALLEL_WORK", 10 ** 12)
        one = particle_model.run(scene, seed=5, t_end=1.0)
    finally:
        numba.set_num_threads(before)
    assert chunks.identical(one) and alone.identical(one)
    assert int(one[nm.N_AGGREGATES].values[-1]) < scene.particles.N0 - 100  # many contacts


def test_the_chunked_contact_search_asks_for_room_until_every_event_fits(monkeypatch):
    """A step's search replayed with room for one event per chunk: it asks for more (a count
    above the buffers) until all fit, then gives the events of the one-chunk search."""
    import copy

    from particle_model import collide

    sim = Simulation(_scene(**{"particles.N0": 8000}), seed=2)
    caught = []
    real = collide.step_events

    def keep(*args):
        if not caught:
            caught.append(copy.deepcopy(args))
        return real(*args)

    monkeypatch.setattr(collide, "step_events", keep)
    sim.advance(3)
    args = list(caught[0])

    def search(size, parallel):
        b = copy.deepcopy(args)
        b[23:26] = [np.empty(size), np.empty(size, np.int64), np.empty(size, np.int64)]
        b[-2] = parallel
        k, tested, _ = real(*b)
        return k, tested, sorted(zip(b[23][:k], b[24][:k], b[25][:k])) if k <= size else None

    k_one, tested_one, events = search(100_000, False)
    assert k_one > 2 * collide.EVENT_CHUNKS      # more events than one per chunk
    size, asked = collide.EVENT_CHUNKS, 0
    while True:
        k, tested, got = search(size, True)
        if k <= size:
            break
        asked += 1
        size = 2 * k
    assert asked >= 1 and k == k_one and tested == tested_one and got == events


def test_resumed_run_is_identical_to_an_uninterrupted_one(tmp_path):
    scene = _scene()
    whole = particle_model.run(scene, seed=6)
    path = tmp_path / "run.ckpt"
    sim = Simulation(scene, seed=6)
    sim.advance(17)
    ckpt.save(sim, path)
    resumed = particle_model.run(scene, seed=6, checkpoint=path)
    assert resumed.identical(whole)
    # the finished checkpoint gives the same result again without running
    assert particle_model.run(scene, seed=6, checkpoint=path).identical(whole)
    # checkpoints written during the run (here every step) do not change it
    path2 = tmp_path / "every.ckpt"
    assert particle_model.run(scene, seed=6, checkpoint=path2,
                              checkpoint_every=0.0).identical(whole)


def test_a_version_4_checkpoint_resumes_bit_for_bit(tmp_path):
    """Version 4 files lack the listed pairs' build distances (nb_gap): the run resumed from
    one tests every listed pair until its next build, and finds the same contacts."""
    scene = _scene()
    whole = particle_model.run(scene, seed=6)
    sim = Simulation(scene, seed=6)
    sim.advance(17)
    assert sim.nb.steps > 0 and sim.nb.pairs_i.shape[0] > 0   # resumed inside a list's life
    path = ckpt.save(sim, tmp_path / "run.ckpt")
    with np.load(path) as f:
        arrays = {k: f[k] for k in f.files}
    meta = json.loads(str(arrays.pop("meta")))
    del arrays["nb_gap"]
    meta.update(version=4, digest=ckpt.content_digest(arrays))
    old = tmp_path / "v4.ckpt"
    with open(old, "wb") as fh:
        np.savez(fh, meta=np.array(json.dumps(meta)), **arrays)
    assert particle_model.run(scene, seed=6, checkpoint=old).identical(whole)
    # a version 5 file without the distances is incomplete, not an old one
    meta.update(version=ckpt.FORMAT_VERSION)
    with open(old, "wb") as fh:
        np.savez(fh, meta=np.array(json.dumps(meta)), **arrays)
    with pytest.raises(particle_model.CheckpointError, match="nb_gap"):
        particle_model.run(scene, seed=6, checkpoint=old)


def test_corrupt_or_foreign_checkpoints_are_refused(tmp_path):
    scene = _scene()
    sim = Simulation(scene, seed=7)
    sim.advance(3)
    good = ckpt.save(sim, tmp_path / "good.ckpt")
    data = good.read_bytes()
    truncated = tmp_path / "truncated.ckpt"
    truncated.write_bytes(data[: len(data) // 2])
    garbage = tmp_path / "garbage.ckpt"
    garbage.write_bytes(b"not a checkpoint at all")
    for bad in (truncated, garbage):
        with pytest.raises(particle_model.CheckpointError, match="corrupt"):
            particle_model.run(scene, seed=7, checkpoint=bad)
    with pytest.raises(particle_model.CheckpointError, match="another scene"):
        particle_model.run(_scene(**{"aggregates.gamma": 5.0}), seed=7, checkpoint=good)
    with pytest.raises(particle_model.CheckpointError, match="seed"):
        particle_model.run(scene, seed=8, checkpoint=good)
    with pytest.raises(particle_model.CheckpointError, match="another time grid"):
        particle_model.run(scene, seed=7, t_end=1.0, checkpoint=good)
    # a tampered array is caught by the digest
    with np.load(good) as f:
        arrays = {k: f[k] for k in f.files}
    arrays["a"] = arrays["a"].copy()
    arrays["a"][0] += 1
    tampered = tmp_path / "tampered.ckpt"
    with open(tampered, "wb") as fh:
        np.savez(fh, **arrays)
    with pytest.raises(particle_model.CheckpointError, match="digest"):
        particle_model.run(scene, seed=7, checkpoint=tampered)
    meta = json.loads(str(arrays["meta"]))
    assert meta["format"] == ckpt.FORMAT and meta["version"] == ckpt.FORMAT_VERSION


def test_process_switches():
    no_agg = particle_model.run(_scene(**{"run.aggregation": False}), seed=9, t_end=1.0)
    assert int(no_agg[nm.COLLISIONS].sum()) == 0
    assert np.all(no_agg[nm.N_AGGREGATES].values == 3000)  # primaries never break
    no_frag = particle_model.run(_scene(**{"run.fragmentation": False}), seed=9, t_end=1.0)
    assert int(no_frag[nm.BREAKUPS].sum()) == 0
    assert np.all(np.diff(no_frag[nm.N_AGGREGATES].values) <= 0)
    # pure fragmentation of aggregates of size a0: only break-ups, never merges
    pure = particle_model.run(_scene(**{"run.aggregation": False, "particles.a0": 30}),
                              seed=9, t_end=1.0)
    assert pure[nm.N_AGGREGATES].values[0] == 100
    assert int(pure[nm.BREAKUPS].sum()) > 0 and int(pure[nm.COLLISIONS].sum()) == 0
    assert np.all(np.diff(pure[nm.N_AGGREGATES].values) >= 0)


def test_bad_time_grid_is_rejected():
    with pytest.raises(ValueError, match="whole number of steps"):
        Simulation(_scene(), seed=0, t_end=1.01)
    with pytest.raises(ValueError, match="average_from"):
        Simulation(_scene(), seed=0, average_from=5.0)


def test_importing_the_package_compiles_nothing():
    code = ("import sys, particle_model; "
            "print(any(m.startswith('particle_model.') for m in sys.modules), "
            "'numba' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.split()
    assert out == ["False", "False"]


def test_run_benchmark_phases_add_up():
    """`reports.benchmarks.particle_run` on a few steps: each phase counts its own steps, and
    the stage shares add up to the phase's CPU time."""
    from reports.benchmarks import particle_run as pr

    dense, steady = pr.paper_run(t_end=0.2)
    assert dense["steps"] == 19 and steady["steps"] == 0  # step 0 ran before the timing
    assert abs(sum(dense["stages"].values()) - dense["cpu"]) <= 1e-9 * max(dense["cpu"], 1)
    assert dense["pairs_per_aggregate"] > 0  # the list built at step 0 is in use
    # ... and the drift bound spares most of its pairs the test
    assert 0 < dense["tested_per_aggregate"] < 0.5 * dense["pairs_per_aggregate"]
    assert pr.fixed_cost(steps=10) > 0
    # the flow work counts every aggregate of every step: N0 primaries less the merges so far
    assert dense["aggregate_steps"] == pytest.approx(19 * 100_000, rel=0.01)
    floor, (cu, cs) = pr.flow_floor(load_scene("paper"), 1_000_000, 10, n=2000, repeats=9)
    assert floor == pytest.approx(1_000_000 * cu + 10 * cs) and 0 < cu < cs
