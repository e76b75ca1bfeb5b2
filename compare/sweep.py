"""Parameter sweeps over gamma, N0 and d_f, for the three rules, with both models, on dask.

Every point (scene, model, seed) is stored as its own netCDF file named by the scene's
content hash, written atomically; a repeated or interrupted sweep skips the points whose file
exists. By default a `LocalCluster` with one single-threaded worker per core runs the points;
`scheduler=ADDRESS` sends the same work to an existing cluster.

    compare sweep gamma --scale reduced --workers 2
    compare sweep df --scheduler tcp://scheduler-host:8786
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import xarray as xr

from compare.errors import UsageError
from compare.io import OUT_ROOT, read_dataset, write_dataset
from compare.scene import RULES, Scene, load_scene
from compare.threads import ONE_THREAD

DEFAULT_ROOT = OUT_ROOT / "cache"   # one cache of points for sweeps and reports


@dataclass(frozen=True)
class SweepSpec:
    """A one-parameter sweep: `parameter` over `values`, for each rule and realization."""

    name: str
    base: Scene
    parameter: str
    values: tuple
    rules: tuple = RULES
    models: tuple = ("particle", "smoluchowski")
    realizations: int | None = None        # None: the base scene's run.realizations

    def scenes(self) -> list[tuple[str, object, Scene]]:
        """(rule, value, scene) for every point of the sweep."""
        out = []
        for rule in self.rules:
            for value in self.values:
                scene = self.base.updated({"aggregates.rule": rule, self.parameter: value,
                                           "name": f"{self.base.name}_{self.name}_{rule}_"
                                                   f"{value:g}"})
                out.append((rule, value, scene))
        return out


@dataclass(frozen=True)
class Scale:
    """The scenes behind the paper's sweeps at one scale.

    - `full`: the paper's own parameters (scene `paper`, 5 realizations; hours on 2 cores,
      meant for a cluster through `--scheduler`);
    - `reduced`: the `quick` scene's denser, weaker system (about a minute per point) with
      fewer values per sweep;
    - `tiny`: a few hundred primaries for a few tau_f, for the test suite: it exercises every
      code path, and its numbers mean nothing.
    """

    name: str
    base: str
    overrides: dict = field(default_factory=dict)
    gamma_factors: tuple = (0.5, 0.75, 1.0, 1.25, 1.5)
    N0_factors: tuple = (0.25, 0.5, 1.0, 2.0)
    df_values: tuple = (1.5, 1.7, 1.9, 2.1, 2.3)
    fig2_gamma: float | None = None      # the paper's Fig. 2 uses gamma = 9

    def base_scene(self) -> Scene:
        scene = load_scene(self.base)
        return scene.updated(self.overrides) if self.overrides else scene


SCALES = {
    "full": Scale("full", "paper", fig2_gamma=9.0),
    "reduced": Scale("reduced", "quick", {"particles.N0": 10_000, "run.t_end": 200.0,
                                          "meanfield.grid": "sectional"},
                     gamma_factors=(0.75, 1.0, 1.5), N0_factors=(0.5, 1.0, 2.0),
                     df_values=(1.8, 2.0, 2.2)),
    "tiny": Scale("tiny", "quick", {"particles.N0": 400, "particles.r1": 0.06,
                                    "run.t_end": 4.0, "run.dt": 0.1, "run.realizations": 2,
                                    "run.window": 1.0, "flow.kmax2": 2,
                                    "meanfield.max_size": 200},
                  gamma_factors=(1.0, 1.5), N0_factors=(0.5, 1.0), df_values=(1.9, 2.1)),
}
SWEEP_PARAMETERS = {"gamma": "aggregates.gamma", "N0": "particles.N0", "df": "aggregates.df"}


def get_scale(name: str) -> Scale:
    if name not in SCALES:
        raise UsageError(f"scale {name!r} is unknown: must be one of " + ", ".join(SCALES))
    return SCALES[name]


def get_sweep(name: str, scale: str | Scale = "full") -> SweepSpec:
    """The gamma, N0 or df sweep (paper Figs. 4-9) at a scale."""
    scale = get_scale(scale) if isinstance(scale, str) else scale
    if name not in SWEEP_PARAMETERS:
        raise UsageError(f"sweep {name!r} is unknown: must be one of "
                         + ", ".join(SWEEP_PARAMETERS))
    base = scale.base_scene()
    if name == "gamma":
        values = tuple(base.aggregates.gamma * f for f in scale.gamma_factors)
    elif name == "N0":
        values = tuple(int(round(base.particles.N0 * f)) for f in scale.N0_factors)
    else:
        values = tuple(scale.df_values)
    return SweepSpec(name, base, SWEEP_PARAMETERS[name], values)


def rule_scenes(scale: str | Scale, *, gamma: float | None = None) -> dict[str, Scene]:
    """The base scene of a scale for each fragmentation rule (paper Figs. 2 and 3)."""
    scale = get_scale(scale) if isinstance(scale, str) else scale
    base = scale.base_scene()
    changes = {} if gamma is None else {"aggregates.gamma": gamma}
    return {rule: base.updated({**changes, "aggregates.rule": rule,
                                "name": f"{base.name}_{rule}"}) for rule in RULES}


def point_path(root: Path, model: str, scene: Scene, seed: int | None) -> Path:
    # a particle run does not depend on the mean-field options: one file serves every closure
    without = ("meanfield",) if model == "particle" else ()
    tag = f"{model}_{scene.content_hash(without=without)}"
    if seed is not None:
        tag += f"_seed{seed}"
    return Path(root) / "points" / f"{tag}.nc"


def run_point(scene_json: str, model: str, seed: int | None, path: str) -> str:
    """Run one point and write it atomically (executed on a dask worker)."""
    scene = Scene.from_json(scene_json)
    if model == "particle":
        import particle_model

        ds = particle_model.run(scene, seed=seed, progress=False)
    elif model == "smoluchowski":
        import smoluchowski_model

        ds = smoluchowski_model.solve(scene)
    else:
        raise ValueError(f"model {model!r} is unknown: must be particle or smoluchowski")
    write_dataset(ds, path)
    return path


@dataclass(frozen=True)
class Task:
    """One stored result: a model run on a scene (particle runs: one per seed)."""

    model: str
    scene: Scene
    seed: int | None
    path: Path
    labels: tuple = ()


def tasks_for(scene: Scene, root: Path, *, models=("particle", "smoluchowski"),
              realizations: int | None = None, labels: tuple = ()) -> list[Task]:
    n_real = realizations or scene.run.realizations
    out = []
    for model in models:
        seeds = [scene.run.seed + i for i in range(n_real)] if model == "particle" else [None]
        out += [Task(model, scene, seed, point_path(root, model, scene, seed), labels)
                for seed in seeds]
    return out


def plan(spec: SweepSpec, root: Path) -> list[Task]:
    """Every task of the sweep, labelled (rule, value)."""
    tasks = []
    for rule, value, scene in spec.scenes():
        tasks += tasks_for(scene, root, models=spec.models, realizations=spec.realizations,
                           labels=(rule, value))
    return tasks


# Two of dask's defaults cost a local cluster's workers time the points need. Its
# MALLOC_TRIM_THRESHOLD_ = 65536 (memory handed back to the OS) also fixes glibc's mmap
# threshold at 128 KiB, so the engine's large temporary arrays are mapped, faulted in and
# unmapped afresh at every step: 38 000 page faults a second in a paper run, which took
# 1.16x the CPU time of the same run without it (reports/benchmarks/README.md). Its statistical
# profiler wakes every 10 ms and takes the GIL from the run: about 5 % of a core per worker.
# Neither serves runs of minutes each. Nor do the event loops' fast timers (a tick every
# 20 ms, system and memory monitors every 0.5 and 0.1 s, work stealing every 0.1 s): with
# them the local cluster's own process took 4-5.4 % of a core while two workers ran, 0.8 %
# with the slower ones below (a worker's memory limit is still checked every second).
# A cluster at `--scheduler` keeps its own settings.
LOCAL_CLUSTER_CONFIG = {"distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None,
                        "distributed.worker.profile.enabled": False,
                        "distributed.admin.tick.interval": "1s",
                        "distributed.admin.system-monitor.interval": "5s",
                        "distributed.worker.memory.monitor-interval": "1s",
                        "distributed.scheduler.work-stealing": False}


def _client(scheduler: str | None, workers: int | None):
    import dask
    from dask.distributed import Client, LocalCluster

    if scheduler:
        return Client(scheduler), None
    n = workers or len(os.sched_getaffinity(0))
    # one thread per worker and per numba/jax: the points themselves are the parallelism
    with dask.config.set(LOCAL_CLUSTER_CONFIG):
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                               dashboard_address=None, env=dict(ONE_THREAD))
    return Client(cluster), cluster


CAUGHT = (RuntimeError, ValueError, FloatingPointError)  # a point's own failure, reported


def configure_worker() -> None:
    """What an entry point sets, made on each dask worker before its first task: the mean
    field's compilation cache (the workers' threads are pinned by their environment)."""
    from smoluchowski_model.cache import enable_compilation_cache

    enable_compilation_cache()


def compute(fn, calls: list[tuple], *, keys: list[str] | None = None,
            scheduler: str | None = None, workers: int | None = None, local: bool = False,
            caught: tuple = CAUGHT):
    """fn(*args) for every args in `calls`, yielding (index, result, exception) as each
    finishes: in this process (`local`; an exception other than `caught` propagates), on a
    local cluster, or on the cluster at `scheduler`. The calls start in the order given
    (earlier ones have the higher dask priority). No cluster is started for no calls."""
    if not calls:
        return
    if local:
        for i, args in enumerate(calls):
            try:
                yield i, fn(*args), None
            except caught as exc:
                yield i, None, exc
        return
    from dask.distributed import as_completed

    client, cluster = _client(scheduler, workers)
    try:
        client.run(configure_worker)
        futures = {client.submit(fn, *args, pure=False, priority=len(calls) - i,
                                 **({"key": keys[i]} if keys else {})): i
                   for i, args in enumerate(calls)}
        for fut in as_completed(list(futures)):
            exc = fut.exception()
            result = None if exc is not None else fut.result()
            fut.release()  # the result is here now: the cluster need not hold it
            yield futures[fut], result, exc
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def run_tasks(tasks: list[Task], *, scheduler: str | None = None, workers: int | None = None,
              progress: bool = True, local: bool = False, desc: str = "points",
              point_fn=run_point) -> list[tuple[Task, str]]:
    """Run the tasks whose result file is missing: in this process (`local`), on a local
    cluster, or on the cluster at `scheduler` (`compute`). A point that fails (a run that
    leaves the model's range, say) is reported and skipped; the others go on. Returns the
    failures."""
    import warnings

    from tqdm.auto import tqdm

    todo = [t for t in tasks if not t.path.exists()]
    failed: list[tuple[Task, str]] = []
    bar = tqdm(total=len(tasks), initial=len(tasks) - len(todo), disable=not progress,
               desc=desc, unit="point")
    calls = [(t.scene.to_json(), t.model, t.seed, str(t.path)) for t in todo]
    for i, _, exc in compute(point_fn, calls, keys=[t.path.stem for t in todo],
                             scheduler=scheduler, workers=workers, local=local):
        if exc is not None:
            failed.append((todo[i], f"{type(exc).__name__}: {exc}"))
        bar.update(1)
    bar.close()
    for t, why in failed:
        warnings.warn(f"point {t.path.stem} ({t.scene.name}, {t.model}, seed {t.seed}) "
                      f"failed and is left out: {why}", RuntimeWarning, stacklevel=2)
    return failed


def load_results(tasks: list[Task]) -> dict:
    """{scene hash: {"scene": Scene, "particle": [Dataset per seed], "smoluchowski": ds}}"""
    out: dict = {}
    for t in tasks:
        entry = out.setdefault(t.scene.content_hash(), {"scene": t.scene, "particle": []})
        if not t.path.exists():  # a failed point
            continue
        ds = read_dataset(t.path)
        if t.model == "particle":
            entry["particle"].append(ds)
        else:
            entry[t.model] = ds
    return out


def run_sweep(spec: SweepSpec | str, *, scheduler: str | None = None,
              workers: int | None = None, out_dir: Path | None = None,
              progress: bool = True, scale: str = "full", local: bool = False,
              point_fn=run_point) -> Path:
    """Run every missing point of a sweep and write the summary; returns its path."""
    spec = get_sweep(spec, scale) if isinstance(spec, str) else spec
    root = Path(out_dir) if out_dir else DEFAULT_ROOT
    tasks = plan(spec, root)
    run_tasks(tasks, scheduler=scheduler, workers=workers, progress=progress, local=local,
              desc=f"sweep {spec.name}", point_fn=point_fn)
    index_points(tasks)
    return write_dataset(summarise(spec, tasks),
                         root / f"sweep_{spec.name}_{spec.base.content_hash()}.nc")


def index_points(tasks: list[Task]) -> None:
    """The index of each points folder (`compare.folder`): a row per point file there, with
    its realization's (or solve's) alpha_inf, tau_inf and steady flag."""
    import warnings

    from compare import folder
    from compare.answers import realization_answer

    by_folder: dict[Path, list[dict]] = {}
    for t in tasks:
        if not t.path.exists():
            continue
        ds = read_dataset(t.path)
        if t.model == "particle" and "alpha_inf" not in ds.attrs:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                ds.attrs.update(realization_answer(ds, t.scene))
        without = ("meanfield",) if t.model == "particle" else ()
        by_folder.setdefault(t.path.parent, []).append(folder.index_entry(
            t.path, ds, scene_name=t.scene.name, key=t.scene.content_hash(without=without),
            model=t.model, seed=t.seed))
    for where, entries in by_folder.items():
        folder.update_index(where, entries)


def summarise(spec: SweepSpec, tasks: list[Task]) -> xr.Dataset:
    """alpha_inf and tau_inf of both models at every (rule, value)."""
    from compare import observables as ob

    rules = list(dict.fromkeys(t.labels[0] for t in tasks))
    values = list(dict.fromkeys(t.labels[1] for t in tasks))
    shape = (len(rules), len(values))
    data = {f"{q}_{m}{s}": np.full(shape, np.nan) for q in ("alpha", "tau")
            for m in spec.models for s in ("", "_se")}
    results = load_results(tasks)
    for t in tasks:
        entry = results[t.scene.content_hash()]
        i, j = rules.index(t.labels[0]), values.index(t.labels[1])
        if not t.path.exists():
            continue
        if t.model == "particle":
            ds = ob.stack_realizations(entry["particle"])
            a, tau = ob.alpha_inf(ds), ob.tau_inf(ds)
            vals = (a.value, a.stderr, tau.value, tau.stderr)
        else:
            r = entry[t.model]
            vals = (float(r.attrs["alpha_inf"]), 0.0, float(r.attrs["tau_inf"]), 0.0)
        for key, v in zip(("alpha_{}", "alpha_{}_se", "tau_{}", "tau_{}_se"), vals):
            data[key.format(t.model)][i, j] = v
    coords = {"rule": rules, "value": np.asarray(values, float)}
    out = xr.Dataset({k: (("rule", "value"), v) for k, v in data.items()}, coords=coords)
    for k in out.data_vars:
        q = "alpha_inf (Eq. 25)" if k.startswith("alpha") else "tau_inf (Eq. 24)"
        unit = "primaries" if k.startswith("alpha") else "tau_f"
        out[k].attrs = {"units": unit, "long_name": f"{q}, {k.split('_', 1)[1]}"}
    out["value"].attrs = {"units": "1", "long_name": spec.parameter}
    out.attrs = {"sweep": spec.name, "parameter": spec.parameter, "base": spec.base.name,
                 "base_scene": spec.base.to_json()}
    return out
