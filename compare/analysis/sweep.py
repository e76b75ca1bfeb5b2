"""Parameter sweeps: any scene field over a list of values, or the paper's gamma, N0 and d_f
sweeps for the three rules; either model or both; in this process's workers on dask.

    compare sweep aggregates.gamma 4 6 8 --scene quick --model both
    compare sweep dt 0.02 0.01 0.005 --scene my.toml --model smoluchowski
    compare sweep gamma --scale reduced --workers 2          (the paper's Figs. 4-5)
    compare sweep df --scheduler tcp://scheduler-host:8786

Every point is the runner's (`compare.analysis.runner`): a particle realization is the file
`particle_<key>_seed<S>.nc` and a mean-field solve `smoluchowski_<hash>.nc`, named by the
same key as `compare run` and the paper study name them (`compare.base.keys`), checkpointed,
locked and indexed as there, so a realization that one command computed is read by the
other from the same folder. A repeated or interrupted sweep computes only what is missing.
By default a `LocalCluster` with one single-threaded worker per core runs the points;
`scheduler=ADDRESS` sends the same work to an existing cluster. A worker's warnings come
back with its point and are said once each, with the number of points that gave them.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import re
import warnings
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import xarray as xr

from compare.analysis.cluster import compute
from compare.analysis.observables import NotSteadyWarning
from compare.analysis.places import OUT_ROOT
from compare.base import keys
from compare.base.errors import UsageError
from compare.base.io import read_dataset, write_dataset
from compare.base.scene import RULES, SECTIONS, Scene, SceneError, load_scene

DEFAULT_ROOT = OUT_ROOT / "cache"   # one cache of points for the paper's sweeps and reports
MODEL_CHOICES = {"particle": ("particle",), "smoluchowski": ("smoluchowski",),
                 "both": ("particle", "smoluchowski")}


def value_tag(value) -> str:
    """A value as a piece of a scene name (a file-name-safe word)."""
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    if isinstance(value, (float, np.floating)):
        return f"{float(value):g}"
    return re.sub(r"[^A-Za-z0-9_+-]+", "-", str(value)).strip("-") or "value"


@dataclass(frozen=True)
class SweepSpec:
    """A one-parameter sweep: `parameter` (a dotted scene field) over `values`, for each
    rule of `rules` (None: the base scene's own rule, left as it is) and realization."""

    name: str
    base: Scene
    parameter: str
    values: tuple
    rules: tuple | None = RULES
    models: tuple = ("particle", "smoluchowski")
    realizations: int | None = None        # None: the base scene's run.realizations

    def scenes(self) -> list[tuple[str, object, Scene]]:
        """(rule, value, scene) for every point of the sweep."""
        out = []
        field_tag = self.parameter.rsplit(".", 1)[-1]
        for rule in (self.rules or (None,)):
            for value in self.values:
                changes = {} if rule is None else {"aggregates.rule": rule}
                changes[self.parameter] = value
                tag = "_".join([self.base.name, field_tag] + ([rule] if rule else [])
                               + [value_tag(value)])
                scene = self.base.updated({**changes, "name": tag[:100]})
                out.append((scene.aggregates.rule, value, scene))
        return out

    def key(self) -> str:
        """The sweep's own hash: its base scene, field, values, rules and models."""
        text = json.dumps([self.base.content_hash(), self.parameter, list(map(str, self.values)),
                           list(self.rules or ()), list(self.models), self.realizations])
        return hashlib.sha256(text.encode()).hexdigest()[:12]


def scene_fields() -> list[str]:
    """Every dotted field of a scene, section by section."""
    return [f"{key}.{f.name}" for key, cls in SECTIONS.items() for f in dataclasses.fields(cls)]


def resolve_field(name: str) -> str:
    """The dotted scene field a sweep's FIELD names: a dotted path, one of the paper sweeps'
    short names (gamma, N0, df), or a bare field name that one section alone has (dt: run.dt).
    An unknown or ambiguous name is a `UsageError` that lists the candidates."""
    if name in SWEEP_PARAMETERS:
        return SWEEP_PARAMETERS[name]
    every = scene_fields()
    if "." in name:
        if name in every:
            return name
        section = name.partition(".")[0]
        if section in SECTIONS:
            allowed = ", ".join(f.partition(".")[2] for f in every
                                if f.startswith(section + "."))
            raise UsageError(f"sweep field {name!r} is unknown: [{section}] has {allowed}")
        raise UsageError(f"sweep field {name!r} is unknown: write section.field with a "
                         f"section among " + ", ".join(SECTIONS))
    matches = [f for f in every if f.partition(".")[2] == name]
    if len(matches) == 1:
        return matches[0]
    if matches:
        raise UsageError(f"sweep field {name!r} is ambiguous: write one of "
                         + ", ".join(matches))
    raise UsageError(f"sweep field {name!r} is unknown: write section.field (e.g. "
                     f"aggregates.gamma; `compare show SCENE` lists them) or one of "
                     + ", ".join(SWEEP_PARAMETERS))


def field_sweep(base: Scene, field_name: str, values, *, models: tuple | str = "both",
                realizations: int | None = None) -> SweepSpec:
    """A sweep of one scene field over `values` on `base` (its rule kept), with `models`
    ("particle", "smoluchowski", "both" or a tuple of those). Every value is checked before
    anything runs: a value the schema refuses is a `SceneError` that names the field and its
    allowed range."""
    parameter = resolve_field(field_name)
    if parameter == "name":
        raise UsageError("the scene's name is not a sweep field")
    models = MODEL_CHOICES[models] if isinstance(models, str) else tuple(models)
    unknown = [m for m in models if m not in MODEL_CHOICES["both"]]
    if unknown or not models:
        raise UsageError(f"--model {', '.join(unknown) or '(none)'} is unknown: must be one "
                         f"of " + ", ".join(MODEL_CHOICES))
    values = tuple(values)
    if not values:
        raise UsageError(f"a sweep of {parameter} needs at least one value")
    if len(set(map(str, values))) < len(values):
        raise UsageError(f"the values of {parameter} repeat: "
                         + " ".join(map(str, values)))
    for value in values:
        try:
            base.updated({parameter: value})
        except SceneError as exc:
            raise SceneError(f"sweep value {value!r}: {exc}") from None
    return SweepSpec(parameter, base, parameter, values, rules=None, models=models,
                     realizations=realizations)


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
    """Where a point's result lives: its file name (`compare.base.keys`, the runner's and the
    study's) in `root`."""
    if model == "particle":
        return keys.particle_path(root, scene, seed)
    return keys.smoluchowski_path(root, scene)


def run_point(scene_json: str, model: str, seed: int | None, path: str) -> tuple[str, list]:
    """Run one point through the runner into the folder of `path` (executed on a dask
    worker): its realization (checkpointed, locked, indexed) or its mean-field solve.
    Returns (path, warnings), the warnings as (category name, message) pairs, so that the
    caller says them once instead of each worker printing its own with source lines."""
    from compare.analysis import runner

    scene = Scene.from_json(scene_json)
    where = Path(path).parent
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        if model == "particle":
            one = scene.updated({"run.seed": int(seed), "run.realizations": 1,
                                 "run.target_error": 0.0})
            runner.run_particle(one, realizations=1, out_dir=where, progress=False)
            runner.drop_empty_checkpoints(where)
        elif model == "smoluchowski":
            runner.meanfield_into(scene, where)
        else:
            raise UsageError(f"model {model!r} is unknown: must be particle or smoluchowski")
    said = list(dict.fromkeys((w.category.__name__, " ".join(str(w.message).split()))
                              for w in caught))
    return path, said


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


CAUGHT_WARNINGS = {"RuntimeWarning": RuntimeWarning, "UserWarning": UserWarning,
                   "NotSteadyWarning": NotSteadyWarning}


def _shape(message: str) -> str:
    """A warning's text with its numbers taken out: what makes two warnings the same."""
    return re.sub(r"[-+]?\d+(\.\d*)?([eE][-+]?\d+)?", "#", message)


def say_warnings(said: Counter, n_points: int) -> None:
    """Each kind of warning of the points once (warnings that differ only in their numbers
    are one kind; the first is said), with how many points gave it."""
    kinds: dict = {}
    for (category, message), count in said.items():
        first, total = kinds.get((category, _shape(message)), (message, 0))
        kinds[(category, _shape(message))] = (first, total + count)
    for (category, _), (message, count) in kinds.items():
        kind = CAUGHT_WARNINGS.get(category, RuntimeWarning)
        if category not in CAUGHT_WARNINGS:
            message = f"{category}: {message}"
        warnings.warn(f"{message} ({count} of {n_points} point{'s' * (n_points != 1)})",
                      kind, stacklevel=3)


def run_tasks(tasks: list[Task], *, scheduler: str | None = None, workers: int | None = None,
              progress: bool = True, local: bool = False, desc: str = "points",
              point_fn=run_point) -> list[tuple[Task, str]]:
    """Run the tasks whose result file is missing: in this process (`local`), on a local
    cluster, or on the cluster at `scheduler` (`compute`). A point that fails (a run that
    leaves the model's range, say) is reported and skipped; the others go on. The points'
    warnings are said once each, counted (`say_warnings`). Returns the failures."""
    from compare.base.progress import bar as progress_bar

    todo = [t for t in tasks if not t.path.exists()]
    failed: list[tuple[Task, str]] = []
    said: Counter = Counter()
    bar = progress_bar(len(tasks), initial=len(tasks) - len(todo), disable=not progress,
                       desc=desc, unit="point")
    calls = [(t.scene.to_json(), t.model, t.seed, str(t.path)) for t in todo]
    for i, result, exc in compute(point_fn, calls, keys=[t.path.stem for t in todo],
                                  scheduler=scheduler, workers=workers, local=local):
        if exc is not None:
            failed.append((todo[i], " ".join(f"{type(exc).__name__}: {exc}".split())))
        elif isinstance(result, tuple):
            said.update(result[1])
        bar.update(1)
    bar.close()
    say_warnings(said, len(todo))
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
    """Run every missing point of a sweep and write the summary; returns its path.

    A paper sweep (`spec` a name: gamma, N0, df) keeps its points in out_dir/points
    (default DEFAULT_ROOT); a field sweep (`field_sweep`) in out_dir itself (default
    reports/out/<base scene name>, where `compare run` of that scene writes). The summary
    is sweep_<name>_<key>.nc in out_dir."""
    spec = get_sweep(spec, scale) if isinstance(spec, str) else spec
    paper = spec.rules is not None
    root = Path(out_dir) if out_dir else (DEFAULT_ROOT if paper else OUT_ROOT / spec.base.name)
    tasks = plan(spec, root / "points" if paper else root)
    run_tasks(tasks, scheduler=scheduler, workers=workers, progress=progress, local=local,
              desc=f"sweep {spec.name}", point_fn=point_fn)
    name = spec.name.replace(".", "-")
    return write_dataset(summarise(spec, tasks), root / f"sweep_{name}_{spec.key()}.nc")


def _value_coordinate(values) -> np.ndarray:
    """The swept values as a coordinate: integers, floats, or (other values) strings."""
    if all(isinstance(v, (int, np.integer)) and not isinstance(v, bool) for v in values):
        return np.asarray(values, np.int64)
    if all(isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool)
           for v in values):
        return np.asarray(values, float)
    return np.asarray([str(v) for v in values])


def summarise(spec: SweepSpec, tasks: list[Task]) -> xr.Dataset:
    """alpha_inf and tau_inf of each model at every (rule, value), with the particles'
    standard errors over realizations, how many realizations there are and how many of them
    found a steady window; the mean field's error is 0 (it is deterministic) and its
    `steady_smoluchowski` 0 or 1."""
    from compare.analysis import observables as ob

    rules = list(dict.fromkeys(t.labels[0] for t in tasks))
    values = list(dict.fromkeys(t.labels[1] for t in tasks))
    shape = (len(rules), len(values))
    data = {f"{q}_{m}{s}": np.full(shape, np.nan) for q in ("alpha", "tau")
            for m in spec.models for s in ("", "_se")}
    for m in spec.models:
        data[f"steady_{m}"] = np.zeros(shape)
    if "particle" in spec.models:
        data["realizations_particle"] = np.zeros(shape)
    results = load_results(tasks)
    done = set()
    for t in tasks:
        entry = results[t.scene.content_hash()]
        i, j = rules.index(t.labels[0]), values.index(t.labels[1])
        if not t.path.exists() or (t.model, i, j) in done:
            continue
        done.add((t.model, i, j))
        if t.model == "particle":
            runs = entry["particle"]
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", ob.NotSteadyWarning)
                ds = ob.stack_realizations(runs)
                a = ob.alpha_inf(ds, window=t.scene.run.window)
                tau = ob.tau_inf(ds, window=t.scene.run.window)
            vals = (a.value, a.stderr, tau.value, tau.stderr)
            data["realizations_particle"][i, j] = len(runs)
            data["steady_particle"][i, j] = sum(int(r.attrs.get("steady", 1)) for r in runs)
        else:
            r = entry[t.model]
            vals = (float(r.attrs["alpha_inf"]), 0.0, float(r.attrs["tau_inf"]), 0.0)
            data[f"steady_{t.model}"][i, j] = int(r.attrs.get("steady", 1))
        for key, v in zip(("alpha_{}", "alpha_{}_se", "tau_{}", "tau_{}_se"), vals):
            data[key.format(t.model)][i, j] = v
    coords = {"rule": rules, "value": _value_coordinate(values)}
    out = xr.Dataset({k: (("rule", "value"), v) for k, v in data.items()}, coords=coords)
    for k in out.data_vars:
        if k.startswith(("alpha", "tau")):
            q = "alpha_inf (Eq. 25)" if k.startswith("alpha") else "tau_inf (Eq. 24)"
            unit = "primaries" if k.startswith("alpha") else "tau_f"
            out[k].attrs = {"units": unit, "long_name": f"{q}, {k.split('_', 1)[1]}"}
        else:
            out[k].attrs = {"units": "1", "long_name": k.replace("_", " ")}
    out["value"].attrs = {"units": "1", "long_name": spec.parameter}
    out.attrs = {"sweep": spec.name, "parameter": spec.parameter, "base": spec.base.name,
                 "models": " ".join(spec.models), "base_scene": spec.base.to_json()}
    return out
