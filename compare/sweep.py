"""Parameter sweeps over gamma, N0 and d_f, for the three rules, with both models, on dask.

Every point (scene, model, seed) is stored as its own netCDF file named by the scene's
content hash, written atomically; a repeated or interrupted sweep skips the points whose file
exists. By default a `LocalCluster` with one single-threaded worker per core runs the points;
`scheduler=ADDRESS` sends the same work to an existing cluster.

    compare sweep gamma --workers 2
    compare sweep df --scheduler tcp://10.0.0.5:8786
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import xarray as xr

from compare.io import read_dataset, write_dataset
from compare.scene import RULES, Scene, SceneError, load_scene

DEFAULT_ROOT = Path("reports") / "out" / "sweeps"


@dataclass(frozen=True)
class SweepSpec:
    """A one-parameter sweep: `parameter` over `values`, for each rule and realization."""

    name: str
    base: str
    parameter: str
    values: tuple
    rules: tuple = RULES
    models: tuple = ("particle", "smoluchowski")
    realizations: int | None = None        # None: the base scene's run.realizations
    overrides: dict = field(default_factory=dict)

    def scenes(self, base: Scene | None = None) -> list[tuple[str, object, Scene]]:
        """(rule, value, scene) for every point of the sweep."""
        base = base or load_scene(self.base)
        if self.overrides:
            base = base.updated(self.overrides)
        out = []
        for rule in self.rules:
            for value in self.values:
                scene = base.updated({"aggregates.rule": rule, self.parameter: value,
                                      "name": f"{self.name}_{rule}_{value}"})
                out.append((rule, value, scene))
        return out


SWEEPS = {
    "gamma": SweepSpec("gamma", "paper", "aggregates.gamma", (4.0, 6.0, 8.0, 10.0, 12.0)),
    "N0": SweepSpec("N0", "paper", "particles.N0", (25_000, 50_000, 100_000, 200_000)),
    "df": SweepSpec("df", "paper", "aggregates.df", (1.5, 1.7, 1.9, 2.1, 2.3)),
}


def get_sweep(name: str) -> SweepSpec:
    if name not in SWEEPS:
        raise SceneError(f"sweep {name!r} is unknown: must be one of " + ", ".join(SWEEPS))
    return SWEEPS[name]


def point_path(root: Path, model: str, scene: Scene, seed: int | None) -> Path:
    tag = f"{model}_{scene.content_hash()}"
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


def plan(spec: SweepSpec, root: Path, base: Scene | None = None):
    """Every task of the sweep: (rule, value, model, seed, scene, path)."""
    tasks = []
    for rule, value, scene in spec.scenes(base):
        n_real = spec.realizations or scene.run.realizations
        for model in spec.models:
            seeds = [scene.run.seed + i for i in range(n_real)] if model == "particle" \
                else [None]
            for seed in seeds:
                tasks.append((rule, value, model, seed, scene,
                              point_path(root, model, scene, seed)))
    return tasks


def _client(scheduler: str | None, workers: int | None):
    from dask.distributed import Client, LocalCluster

    if scheduler:
        return Client(scheduler), None
    n = workers or len(os.sched_getaffinity(0))
    # one thread per worker and per numba/jax: the points themselves are the parallelism
    env = {"NUMBA_NUM_THREADS": "1", "OMP_NUM_THREADS": "1",
           "XLA_FLAGS": "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1"}
    cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                           dashboard_address=None, env=env)
    return Client(cluster), cluster


def run_sweep(spec: SweepSpec | str, *, scheduler: str | None = None,
              workers: int | None = None, out_dir: Path | None = None,
              progress: bool = True, base: Scene | None = None,
              point_fn=run_point) -> Path:
    """Run every missing point of a sweep and write the summary; returns its path."""
    from dask.distributed import as_completed
    from tqdm.auto import tqdm

    spec = get_sweep(spec) if isinstance(spec, str) else spec
    root = Path(out_dir) if out_dir else DEFAULT_ROOT / spec.name
    tasks = plan(spec, root, base)
    todo = [t for t in tasks if not t[5].exists()]
    if todo:
        client, cluster = _client(scheduler, workers)
        try:
            futures = [client.submit(point_fn, t[4].to_json(), t[2], t[3], str(t[5]),
                                     pure=False, key=f"{t[5].stem}") for t in todo]
            bar = tqdm(total=len(tasks), initial=len(tasks) - len(todo), disable=not progress,
                       desc=f"sweep {spec.name}", unit="point")
            for fut in as_completed(futures):
                fut.result()  # re-raises a failed point here
                bar.update(1)
            bar.close()
        finally:
            client.close()
            if cluster is not None:
                cluster.close()
    return write_dataset(summarise(spec, tasks), root / f"sweep_{spec.name}.nc")


def summarise(spec: SweepSpec, tasks) -> xr.Dataset:
    """alpha_inf and tau_inf of both models at every (rule, value)."""
    from compare import observables as ob
    from compare.physics import names

    rules = list(dict.fromkeys(t[0] for t in tasks))
    values = list(dict.fromkeys(t[1] for t in tasks))
    shape = (len(rules), len(values))
    data = {f"{q}_{m}{s}": np.full(shape, np.nan) for q in ("alpha", "tau")
            for m in spec.models for s in ("", "_se")}
    for i, rule in enumerate(rules):
        for j, value in enumerate(values):
            for model in spec.models:
                paths = [t[5] for t in tasks if (t[0], t[1], t[2]) == (rule, value, model)]
                runs = [read_dataset(p) for p in paths]
                if model == "particle":
                    ds = xr.concat([r[[names.MEAN_SIZE]].assign_attrs(r.attrs) for r in runs],
                                   dim=names.REALIZATION)
                    a, t = ob.alpha_inf(ds), ob.tau_inf(ds)
                    vals = (a.value, a.stderr, t.value, t.stderr)
                else:
                    r = runs[0]
                    vals = (float(r.attrs["alpha_inf"]), 0.0, float(r.attrs["tau_inf"]), 0.0)
                for key, v in zip(("alpha_{}", "alpha_{}_se", "tau_{}", "tau_{}_se"), vals):
                    data[key.format(model)][i, j] = v
    coords = {"rule": rules, "value": np.asarray(values, float)}
    out = xr.Dataset({k: (("rule", "value"), v) for k, v in data.items()}, coords=coords)
    for k in out.data_vars:
        q = "alpha_inf (Eq. 25)" if k.startswith("alpha") else "tau_inf (Eq. 24)"
        unit = "primaries" if k.startswith("alpha") else "tau_f"
        out[k].attrs = {"units": unit, "long_name": f"{q}, {k.split('_', 1)[1]}"}
    out["value"].attrs = {"units": "1", "long_name": spec.parameter}
    out.attrs = {"sweep": spec.name, "parameter": spec.parameter, "base": spec.base}
    return out
