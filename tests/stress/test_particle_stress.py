"""Numerical stress tests of the particle engine (issue 6): every case ends with no NaN or
infinity, every primary accounted for, and either a correct result or a clear error.

Cases: stiffness St1 from 1e-8 to 10 at steps dt from 1e-4 to 0.1, with the exact motion
update checked step by step and the inertialess switch (h/St = 40) compared just below and
just above; fractal dimension 1.2 to 2.9 and strength gamma 0.1 to 1000 with every break-up
pass checked against a brute-force evaluation of S at every aggregate; N0 from 10 to 1e6
(1e6 slow); a scene that merges into one aggregate; one where nothing can break; pure
fragmentation; pure aggregation; a run killed mid-way and resumed; corrupt and foreign
checkpoints. Scenes are small variants of the `quick` scene.
"""

import json
import math
import signal
import subprocess
import sys
import time
import warnings

import numpy as np
import pytest

import particle_model
from compare.base import names as nm
from compare.base.scene import SceneError, load_scene
from compare.physics import aggregates as laws
from particle_model import checkpoint as ckpt
from particle_model import flow, fragment
from particle_model.engine import Simulation
from particle_model.motion import GRAVITY_AXIS

L = 4.0


def _scene(**changes):
    """The `quick` scene cut down to a few thousand primaries and a few steps."""
    base = {"particles.N0": 2000, "particles.r1": 0.04, "run.dt": 0.05, "run.t_end": 1.0}
    base.update({k.replace("__", "."): v for k, v in changes.items()})
    return load_scene("quick").updated(base)


def _check_state(sim):
    """Invariants of the state at a step boundary: finite, in the box, primaries and the
    size histogram exact."""
    n = sim.n
    live = sim.a[:n] > 0
    a = sim.a[:n][live]
    x, v = sim.x[:n][live], sim.v[:n][live]
    assert a.shape[0] == sim.n_live
    assert int(a.sum()) == sim.N0
    assert np.isfinite(x).all() and np.isfinite(v).all() and np.isfinite(sim.v_hat).all()
    assert ((x >= 0.0) & (x < sim.L)).all()
    assert np.array_equal(np.bincount(a, minlength=sim.N0 + 1), sim.tallies.count)


def _check_dataset(ds, N0, t_end):
    """A finished run's Dataset: finite, and every primary in every count."""
    for name, var in ds.data_vars.items():
        if var.dtype.kind == "f":
            assert np.isfinite(var.values).all(), name
    n = ds[nm.N_AGGREGATES].values
    assert (n >= 1).all() and (n <= N0).all()
    assert np.array_equal(ds[nm.MEAN_SIZE].values, N0 / n)
    sizes = ds[nm.SIZE].values
    assert np.all(ds[nm.SIZE_SNAPSHOTS].values @ sizes == N0)
    assert math.isclose(float(ds[nm.STEADY_DISTRIBUTION].values @ sizes), N0, rel_tol=1e-9)
    assert math.isclose(float(ds[nm.EXPOSURE].values @ sizes), N0 * t_end, rel_tol=1e-9)
    frag = ds[nm.BREAKUP_FRAGMENTS]
    if frag.attrs["not_listed"] == 0:
        k = np.arange(1, frag.shape[0] + 1)
        assert np.array_equal(frag.values @ k, ds[nm.BREAKUPS].values[: k.size] * k)
    assert int(ds[nm.FRAGMENTS_PER_EVENT].sum()) == int(ds[nm.BREAKUPS].sum())
    assert ds.attrs["completed"] == 1


def _run_checked(scene, seed=0, *, every_step=True, audit=None):
    """Run to the end, checking the state after every step (and each break-up pass with
    `audit`); returns (sim, Dataset)."""
    from particle_model.output import to_dataset

    sim = Simulation(scene, seed=seed)
    sim.advance(on_step=_check_state if every_step else None, on_break_up=audit)
    _check_state(sim)
    ds = to_dataset(sim)
    _check_dataset(ds, scene.particles.N0, sim.time_grid.t_end)
    return sim, ds


@pytest.fixture
def checked_breakups(monkeypatch):
    """Check every break-up pass against brute force: S at every live aggregate is below
    the box-wide bound; exactly the aggregates with S > S_crit(a) break (Eq. 17); each
    event's fragments sum to the parent and none exceeds m*(S). Returns the audit to pass
    to `_run_checked`, a dict of counters."""
    seen = _Audit(passes=0, events=0, checked=0)
    original_split = fragment.break_up

    def split(law, rows, S, x, v, a, *rest, **kw):
        code, c, sigma, gamma, df, zeta = law
        parents = a[rows].copy()
        out = original_split(law, rows, S, x, v, a, *rest, **kw)
        n_new, ev_parent, ev_n, sizes = out
        assert np.array_equal(ev_parent, parents)
        assert (S > laws.critical_shear(parents.astype(float), gamma, df, zeta)).all()
        m_star = laws.max_stable_size(S, gamma, df, zeta)
        ends = np.cumsum(ev_n)
        for q, (lo, hi) in enumerate(zip(ends - ev_n, ends)):
            frags = sizes[lo:hi]
            assert ev_n[q] >= 2 and frags.sum() == parents[q]
            assert frags.max() <= m_star[q] and frags.min() >= 1
        seen["events"] += len(rows)
        return out

    monkeypatch.setattr(fragment, "break_up", split)
    return seen


class _Audit(dict):
    """Simulation.advance(on_break_up=...): brute force around each break-up pass."""

    def __call__(self, sim, u_hat, bound, run):
        live = np.flatnonzero(sim.a[:sim.n] > 0)
        S = flow.shear(sim.modes, u_hat, sim.x, live)
        assert S.max(initial=0.0) <= bound
        sizes = sim.a[live]
        expected = np.sort(sizes[S > sim.tables.s_crit[sizes]])
        before = sim.tallies.breakups.copy()
        run()
        new = sim.tallies.breakups - before
        assert np.array_equal(np.repeat(np.arange(new.size), new), expected)
        self["passes"] += 1
        self["checked"] += live.size


# -- stiffness: St1 from 1e-8 to 10, dt from 1e-4 to 0.1 --------------------------------

STIFFNESS = [0.0, 1e-8, 1e-5, 1e-3, 0.1, 10.0]
STEPS = [1e-4, 1e-2, 0.1]


@pytest.mark.parametrize("dt", STEPS)
@pytest.mark.parametrize("St1", STIFFNESS)
def test_motion_is_the_exact_update_at_every_stiffness(St1, dt):
    """Transport only (no merges, no break-ups), 8 steps, each step checked against the
    exact exponential update written out here from the aggregate laws, on both sides of the
    inertialess switch (above it the velocity is set to w, and the position keeps its lag
    St (V - w)(1 - e^(-h/St)))."""
    scene = _scene(particles__N0=400, particles__St1=St1, particles__a0=1, run__dt=dt,
                   run__t_end=8 * dt, run__aggregation=False, run__fragmentation=False)
    p, g = scene.particles, scene.aggregates
    St = laws.stokes_number(1.0, p.St1, g.df, p.density_ratio)
    W = laws.settling_velocity(1.0, p.W1, g.df)
    ratio = dt / St if St > 0 else math.inf
    decay = math.exp(-ratio)
    lag = St * -math.expm1(-ratio) if St > 0 else 0.0
    sim = Simulation(scene, seed=1)
    n = sim.n
    while sim.step < sim.time_grid.n_steps:
        x0, v0 = sim.x[:n].copy(), sim.v[:n].copy()
        sim.advance(sim.step + 1)
        w = sim.u[:n].copy()
        w[:, GRAVITY_AXIS] -= W
        v_ref = w + (v0 - w) * decay
        x_ref = x0 + w * dt + lag * (v0 - w)
        scale = np.abs(w).max() + np.abs(v0).max()
        assert np.abs(sim.v[:n] - v_ref).max() <= 1e-12 * scale
        miss = (sim.x[:n] - x_ref + L / 2) % L - L / 2
        assert np.abs(miss).max() <= 1e-12 * (L + scale * dt)
        _check_state(sim)


@pytest.mark.parametrize("dt", STEPS)
@pytest.mark.parametrize("St1", STIFFNESS)
def test_full_engine_is_stable_at_every_stiffness(St1, dt):
    scene = _scene(particles__N0=600, particles__r1=0.06, particles__St1=St1, run__dt=dt,
                   run__t_end=10 * dt, run__output_interval=dt)
    _run_checked(scene, seed=2)


def _switch_pair(changes, below=39.9, above=40.1, h=0.01):
    """Two scenes whose primaries sit just below and just above the inertialess switch."""
    p = load_scene("quick").particles
    rho = laws.density(1.0, 2.0, p.density_ratio)
    return [_scene(particles__St1=h / r / rho, run__dt=h, **changes) for r in (below, above)]


def test_inertialess_switch_is_seamless_in_transport():
    """Primaries just below (integrated velocity) and just above (inertialess) the switch,
    100 steps of transport. Both keep the position lag St (V - w)(1 - e^(-h/St)), so the two
    runs differ only through their 0.5 % different St: by a small fraction of the
    accumulated lag St |V_0 - w_end|, not by the lag itself."""
    scenes = _switch_pair(dict(particles__N0=2000, run__t_end=1.0,
                               run__aggregation=False, run__fragmentation=False))
    ends, starts, lags = [], [], []
    for scene in scenes:
        sim = Simulation(scene, seed=3)
        starts.append(sim.x[:sim.n].copy())
        v0 = sim.v[:sim.n].copy()
        sim.advance()
        ends.append(sim.x[:sim.n].copy())
        lags.append(scene.particles.St1 * np.sqrt(((v0 - sim.v[:sim.n]) ** 2).sum(1)))
    assert np.array_equal(starts[0], starts[1])
    gap = np.sqrt((((ends[0] - ends[1] + L / 2) % L - L / 2) ** 2).sum(1))
    # St differs by 0.5 % across the pair: the positions by about that fraction of the lag
    assert gap.max() <= 0.02 * lags[0].max()
    # mean settling displacement: the two differ by a small fraction of the settling lag
    # St W1, far below the sampling error of the mean
    rise = [((e - starts[0] + L / 2) % L - L / 2)[:, GRAVITY_AXIS] for e in ends]
    stderr = rise[0].std() / math.sqrt(rise[0].size)
    lag = scenes[0].particles.St1 * scenes[0].particles.W1
    assert abs(rise[0].mean() - rise[1].mean()) <= min(2.0 * lag, 0.01 * stderr)


def _counts(scene, seed):
    _, ds = _run_checked(scene, seed=seed, every_step=False)
    return int(ds[nm.COLLISIONS].sum()), int(ds[nm.BREAKUPS].sum())


def test_inertialess_switch_is_seamless_in_full_runs():
    """Full runs on the two sides of the switch. Without break-ups the runs stay close
    (their 0.5 % different St flips at most a few borderline contacts); with many break-ups the
    runs decorrelate within a few steps (each pass draws its random numbers in slot order),
    so the collision and break-up counts are compared over seeds, paired, against the
    spread of their differences."""
    stiff = dict(particles__N0=3000, particles__r1=0.05, run__t_end=2.0)
    for seed in range(2):
        (c0, _), (c1, _) = [_counts(s, seed) for s in
                            _switch_pair(dict(stiff, aggregates__gamma=1e6))]
        assert c0 > 300 and abs(c0 - c1) <= 0.02 * c0
    diffs = []
    for seed in range(6):
        below, above = [_counts(s, seed) for s in
                        _switch_pair(dict(stiff, aggregates__gamma=1.5, run__t_end=1.0))]
        assert below[0] > 300 and below[1] > 200
        diffs.append(np.subtract(below, above))
    diffs = np.array(diffs, float)
    stderr = diffs.std(0, ddof=1) / math.sqrt(len(diffs))
    assert (np.abs(diffs.mean(0)) <= 3.0 * stderr + 1.0).all(), (diffs.mean(0), stderr)


def test_one_step_is_continuous_across_the_inertialess_switch_to_round_off():
    from particle_model import motion

    for scene in _switch_pair({}):
        tables = motion.SizeTables.build(scene, scene.run.dt, 2)
        v, u = np.zeros((1, 3)), np.zeros((1, 3))
        dx, e = np.zeros((1, 3)), np.zeros(1)
        motion.move(tables, np.array([1], np.int64), v, u, scene.run.dt, dx, e)
        # the exact update from rest, w = -W n: dx = -W h + St (1 - e^(-h/St)) W, on both
        # sides of the switch (below it the velocity decays, above it is set to w)
        p, g = scene.particles, scene.aggregates
        St = laws.stokes_number(1.0, p.St1, g.df, p.density_ratio)
        W = laws.settling_velocity(1.0, p.W1, g.df)
        h = scene.run.dt
        exact = -W * h + St * -math.expm1(-h / St) * W
        assert dx[0, GRAVITY_AXIS] == pytest.approx(exact, rel=1e-12, abs=0)
        assert v[0, GRAVITY_AXIS] == pytest.approx(-W * -math.expm1(-h / St), rel=1e-12)


def test_too_large_a_step_is_a_clear_error():
    """Aggregates that settle more than L/8 in one step: the contact search refuses."""
    scene = _scene(particles__W1=10.0, run__dt=0.1, run__t_end=1.0)
    with pytest.raises(RuntimeError, match="reduce run.dt"):
        particle_model.run(scene, seed=0)
    with pytest.raises(SceneError, match="run.dt"):
        _scene(run__dt=2.0, run__t_end=1.0)


# -- fractal dimension and strength ----------------------------------------------------


@pytest.mark.parametrize("df", [1.2, 1.5, 2.0, 2.5, 2.9])
def test_fractal_dimension_range(df, checked_breakups):
    scene = _scene(aggregates__df=df, aggregates__gamma=1.5, run__t_end=4.0)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", RuntimeWarning)
        sim, ds = _run_checked(scene, seed=5, audit=checked_breakups)
    for w in caught:  # a huge open aggregate (df = 1.2) is announced, not silent
        assert "exceeds L/4" in str(w.message)
    assert int(ds[nm.COLLISIONS].sum()) + ds[nm.COLLISIONS].attrs["not_listed"] > 100
    assert checked_breakups["passes"] == sim.time_grid.n_steps  # every step after the first + final
    assert checked_breakups["events"] > 10


@pytest.mark.parametrize("gamma", [0.1, 1.0, 10.0, 100.0, 1000.0])
def test_strength_range(gamma, checked_breakups):
    scene = _scene(aggregates__gamma=gamma, run__t_end=4.0)
    sim, ds = _run_checked(scene, seed=6, audit=checked_breakups)
    events = int(ds[nm.BREAKUPS].sum())
    assert events == checked_breakups["events"]
    if gamma <= 1.0:
        assert events > 100
    if gamma >= 100.0:  # S_crit(N0) = gamma N0^(-1/3) > 7.9: beyond any S of this flow
        assert events == 0


# -- number of primaries ---------------------------------------------------------------


def _n0_scene(N0, steps=20):
    """N0 primaries at the `quick` scene's volume fraction (about 1 %)."""
    r1 = 0.02 * (20000 / N0) ** (1 / 3)
    return _scene(particles__N0=N0, particles__r1=r1, run__t_end=steps * 0.05)


@pytest.mark.parametrize("N0", [10, 100, 1000, 10_000, 100_000])
def test_number_of_primaries_range(N0):
    scene = _n0_scene(N0)
    sim, ds = _run_checked(scene, seed=7, every_step=N0 <= 10_000)
    if N0 >= 1000:
        assert int(ds[nm.COLLISIONS].sum()) + ds[nm.COLLISIONS].attrs["not_listed"] > 0


@pytest.mark.slow
def test_a_million_primaries():
    scene = _n0_scene(1_000_000, steps=10)
    start = time.perf_counter()
    sim, ds = _run_checked(scene, seed=8, every_step=False)
    print(f"N0 = 1e6, 10 steps: {time.perf_counter() - start:.1f} s, "
          f"{int(ds[nm.COLLISIONS].sum())} merges")
    assert int(ds[nm.COLLISIONS].sum()) > 1000


# -- limiting scenes -------------------------------------------------------------------


def test_everything_merges_into_one_aggregate():
    """Dense and unbreakable: one aggregate of all N0 primaries, which then moves alone
    (no partners left); its size beyond L/4 is announced."""
    scene = _scene(particles__N0=200, particles__r1=0.15, aggregates__gamma=1e6,
                   run__t_end=25.0)
    with pytest.warns(RuntimeWarning, match="exceeds L/4"):
        sim, ds = _run_checked(scene, seed=0, every_step=False)
    assert sim.n_live == 1 and int(sim.state["a"][0]) == 200
    n = ds[nm.N_AGGREGATES].values
    assert n[-1] == 1 and (np.diff(n) <= 0).all()
    assert int(ds[nm.COLLISIONS].sum()) + ds[nm.COLLISIONS].attrs["not_listed"] == 199
    assert int(ds[nm.BREAKUPS].sum()) == 0


def test_nothing_can_break():
    """gamma so large that S_crit(N0) exceeds the box-wide bound of S at every step: no
    break-up, and S is never evaluated."""
    scene = _scene(particles__N0=3000, particles__r1=0.05, aggregates__gamma=1e6,
                   run__t_end=3.0)
    sim, ds = _run_checked(scene, seed=9)
    assert int(ds[nm.BREAKUPS].sum()) == 0 and sim.counters["shear_points"] == 0
    assert sim.counters["breakup_passes_skipped"] == sim.time_grid.n_steps  # steps 1.. and t_end
    assert int(ds[nm.COLLISIONS].sum()) > 300
    assert (np.diff(ds[nm.N_AGGREGATES].values) <= 0).all()


def test_pure_fragmentation(checked_breakups):
    """Aggregation off, aggregates of 50 primaries: they only break, each pass exactly as
    Eq. 17 says; the number of aggregates never falls; sizes never grow."""
    scene = _scene(particles__N0=5000, particles__a0=50, run__aggregation=False,
                   run__t_end=4.0)
    sim, ds = _run_checked(scene, seed=10, audit=checked_breakups)
    n = ds[nm.N_AGGREGATES].values
    assert n[0] == 100 and (np.diff(n) >= 0).all() and n[-1] > 100
    assert int(ds[nm.COLLISIONS].sum()) == 0
    assert checked_breakups["events"] == int(ds[nm.BREAKUPS].sum()) > 50
    assert sim.state["a"].max() <= 50


def test_pure_aggregation():
    """Fragmentation off: only merges; the number of aggregates falls by one per merge."""
    scene = _scene(particles__N0=3000, particles__r1=0.05, run__fragmentation=False,
                   run__t_end=3.0)
    sim, ds = _run_checked(scene, seed=11)
    n = ds[nm.N_AGGREGATES].values
    merges = int(ds[nm.COLLISIONS].sum()) + ds[nm.COLLISIONS].attrs["not_listed"]
    assert (np.diff(n) <= 0).all() and merges == 3000 - n[-1] > 300
    assert int(ds[nm.BREAKUPS].sum()) == 0


# -- interrupted runs and checkpoints --------------------------------------------------

_CHILD = ("import sys, particle_model; from compare.base.scene import load_scene; "
          "particle_model.run(load_scene(sys.argv[1]), seed=12, checkpoint=sys.argv[2], "
          "checkpoint_every=0.0)")


def _checkpoint_step(path):
    try:
        with np.load(path) as f:
            return int(json.loads(str(f["meta"]))["step"])
    except Exception:  # replaced while being read
        return -1


def test_run_killed_mid_way_resumes_bit_for_bit(tmp_path):
    """A process checkpointing every step is killed (SIGKILL, possibly mid-write); the run
    resumed from what it left equals the uninterrupted run bit for bit."""
    scene = _scene(particles__N0=600, particles__r1=0.06, run__dt=0.01, run__t_end=20.0,
                   run__output_interval=0.05)
    scene_file = scene.save(tmp_path / "scene.toml")
    path = tmp_path / "run.ckpt"
    child = subprocess.Popen([sys.executable, "-c", _CHILD, str(scene_file), str(path)])
    try:
        deadline = time.monotonic() + 300.0
        while _checkpoint_step(path) < 30 and child.poll() is None:
            if time.monotonic() > deadline:
                break
            time.sleep(0.02)
    finally:
        child.send_signal(signal.SIGKILL)
        child.wait()
    step = _checkpoint_step(path)
    n_steps = int(round(scene.run.t_end / scene.run.dt))
    assert child.returncode == -signal.SIGKILL
    assert 30 <= step < n_steps
    resumed = particle_model.run(scene, seed=12, checkpoint=path)
    whole = particle_model.run(scene, seed=12)
    assert resumed.identical(whole)
    _check_dataset(whole, 600, scene.run.t_end)


@pytest.mark.parametrize("where", ["start", "first", "output", "average_from", "last",
                                   "done"])
def test_resume_from_any_step_is_bit_for_bit(tmp_path, where):
    scene = _scene(particles__N0=1500, particles__r1=0.05, run__t_end=2.0)
    whole = particle_model.run(scene, seed=13)
    sim = Simulation(scene, seed=13)
    tg = sim.time_grid
    to = dict(start=0, first=1, output=tg.output_stride, average_from=tg.average_from,
              last=tg.n_steps, done=None)[where]
    sim.advance(to)
    path = ckpt.save(sim, tmp_path / "run.ckpt")
    assert particle_model.run(scene, seed=13, checkpoint=path).identical(whole)


def _foreign_files(tmp_path, good):
    """Files that are not a checkpoint of this run, each with the words of the error."""
    with np.load(good) as f:
        arrays = {k: f[k] for k in f.files}
    meta = json.loads(str(arrays["meta"]))
    out = []

    def npz(name, **content):
        path = tmp_path / name
        with open(path, "wb") as fh:
            np.savez(fh, **content)
        return path

    empty = tmp_path / "empty.ckpt"
    empty.write_bytes(b"")
    out.append((empty, "corrupt"))
    folder = tmp_path / "folder.ckpt"
    folder.mkdir()
    out.append((folder, "corrupt"))
    data = good.read_bytes()
    flipped = bytearray(data)
    flipped[len(data) // 3] ^= 0xFF
    (tmp_path / "flipped.ckpt").write_bytes(bytes(flipped))
    out.append((tmp_path / "flipped.ckpt", "corrupt"))
    for cut in (10, len(data) // 2, len(data) - 10):
        path = tmp_path / f"cut{cut}.ckpt"
        path.write_bytes(data[:cut])
        out.append((path, "corrupt"))
    out.append((npz("other.npz", x=np.arange(3)), "corrupt"))          # no meta
    out.append((npz("text.npz", meta=np.array("not json")), "corrupt"))
    out.append((npz("list.npz", meta=np.array("[1, 2]")), "not a particle_model"))
    out.append((npz("format.npz", **{**arrays, "meta": np.array(json.dumps(
        {**meta, "format": "other.format"}))}), "not a particle_model"))
    out.append((npz("version.npz", **{**arrays, "meta": np.array(json.dumps(
        {**meta, "version": ckpt.FORMAT_VERSION + 1}))}), "version"))
    return out


def test_corrupt_or_foreign_checkpoints_are_refused_and_nothing_is_written(tmp_path):
    scene = _scene(particles__N0=800, run__t_end=0.5)
    sim = Simulation(scene, seed=14)
    sim.advance(3)
    good = ckpt.save(sim, tmp_path / "good.ckpt")
    cases = _foreign_files(tmp_path, good)
    cases.append((good, "another scene"))
    before = {p: (p.stat().st_mtime_ns, p.read_bytes() if p.is_file() else None)
              for p in tmp_path.iterdir()}
    for path, words in cases:
        other = _scene(particles__N0=800, run__t_end=0.5, aggregates__gamma=5.0)
        target = other if words == "another scene" else scene
        with pytest.raises(particle_model.CheckpointError, match=words):
            particle_model.run(target, seed=14, checkpoint=path)
    after = {p: (p.stat().st_mtime_ns, p.read_bytes() if p.is_file() else None)
             for p in tmp_path.iterdir()}
    assert after == before  # refused files untouched, nothing new written


def test_a_single_array_file_is_refused_as_a_checkpoint(tmp_path):
    path = tmp_path / "array.ckpt"
    with open(path, "wb") as fh:
        np.save(fh, np.arange(5))
    with pytest.raises(particle_model.CheckpointError):
        particle_model.run(_scene(particles__N0=200, run__t_end=0.1), seed=0,
                           checkpoint=path)


def test_a_checkpoint_of_an_earlier_layout_is_refused(tmp_path):
    scene = _scene(particles__N0=800, run__t_end=0.5)
    sim = Simulation(scene, seed=15)
    sim.advance(3)
    good = ckpt.save(sim, tmp_path / "good.ckpt")
    with np.load(good) as f:
        arrays = {k: f[k] for k in f.files if k not in ("meta", "nb_xbig")}
    with np.load(good) as f:
        meta = json.loads(str(f["meta"]))
    meta["version"] = 1  # the number that layout was written with
    meta["digest"] = ckpt.content_digest(arrays)
    old = tmp_path / "old.ckpt"
    with open(old, "wb") as fh:
        np.savez(fh, meta=np.array(json.dumps(meta)), **arrays)
    with pytest.raises(particle_model.CheckpointError):
        particle_model.run(scene, seed=15, checkpoint=old)
