"""Particle engine: error against run time over its accuracy knobs, the dt dependence of
alpha_inf and of the break-up rate, and what each skip saves (issue 6).

    python -m reports.benchmarks.particle_accuracy [--fast] [--workers N] [--out DIR]

Scene: `quick` with a quarter of its primaries at the same volume fraction (N0 = 5000,
r1 = 0.02 * 4^(1/3)) and t_end = 100 tau_f (steady from about 50 tau_f): `accuracy_scene`.
Reference: the same scene at dt = 0.00125 over 12 flow realizations (seeds 1000...), the
settings at seeds 0, 1, ... Knobs, one at a time from dt = 0.01, kmax2 = 3, N0 = 5000:
dt from 0.1 to 0.0025; kmax2 = 1, 2, 6; N0 = 2500 and 10 000 (r1 scaled to keep the volume
fraction; N0 sets the concentration, so this is another scene, not a discretisation); and
the number of realizations R = 1, 2, 4, ... (the first R seeds of each setting).

Errors against the reference: |alpha - alpha_ref| / alpha_ref and the same for tau_inf
(`compare.observables.relaxation` per run, mean over runs), and the total variation distance
of the time-averaged steady distribution (the Dataset's, averaged from t_end / 2) on shared
radius bins (`compare.observables.distribution_by_radius`). The standard error of a mean of R
runs is s / sqrt(R), s the spread over all runs of that setting. A setting is "within X %"
when its error plus twice the combined standard error of setting and reference is below X %
(for the distance: when the distance itself, which noise only inflates, is below X / 100).

Cost: CPU seconds of one-thread runs (each worker runs one Numba thread), summed over the R
runs: the wall time the estimate would take on one idle core. On this shared machine the
wall times (also recorded) move with the neighbours' load, which is printed.
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import math
import os
import time
import warnings
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from multiprocessing import get_context
from pathlib import Path

import numpy as np

from compare import observables as ob
from compare.physics import names as nm
from compare.scene import Scene, load_scene

OUT = Path("reports/out/benchmarks")
BASE_DT = 0.01


def accuracy_scene() -> Scene:
    """The `quick` scene at a quarter of its primaries and the same volume fraction."""
    return load_scene("quick").updated({
        "name": "quick_accuracy", "particles.N0": 5000, "particles.r1": 0.02 * 4 ** (1 / 3),
        "run.t_end": 100.0, "run.dt": BASE_DT})


def _volume_fraction_r1(N0: int) -> float:
    return 0.02 * (20000 / N0) ** (1 / 3)


@dataclass(frozen=True)
class Setting:
    name: str
    knob: str
    changes: dict
    runs: int
    first_seed: int = 0

    def scene(self, base: Scene) -> Scene:
        return base.updated(self.changes)


@dataclass(frozen=True)
class Plan:
    reference: Setting
    settings: tuple
    skip_t_end: float
    skip_seed: int = 0
    skip_repeats: int = 3
    t_end: float = 100.0
    extra: dict = field(default_factory=dict)


def _dt(dt, runs):
    return Setting(f"dt={dt:g}", "dt", {"run.dt": dt}, runs)


def _knob(knob, value, runs, **changes):
    return Setting(f"{knob}={value:g}", knob, {"run.dt": BASE_DT, **changes}, runs)


FULL = Plan(
    reference=Setting("reference", "reference", {"run.dt": 0.00125}, 12, first_seed=1000),
    settings=(_dt(0.1, 6), _dt(0.05, 6), _dt(0.02, 6), _dt(0.01, 8), _dt(0.005, 6),
              _dt(0.0025, 6),
              _knob("kmax2", 1, 4, **{"flow.kmax2": 1}),
              _knob("kmax2", 2, 4, **{"flow.kmax2": 2}),
              _knob("kmax2", 6, 4, **{"flow.kmax2": 6}),
              _knob("N0", 2500, 4, **{"particles.N0": 2500,
                                      "particles.r1": _volume_fraction_r1(2500)}),
              _knob("N0", 10000, 4, **{"particles.N0": 10000,
                                       "particles.r1": _volume_fraction_r1(10000)})),
    skip_t_end=30.0)

FAST = Plan(
    reference=Setting("reference", "reference", {"run.dt": 0.005}, 4, first_seed=1000),
    settings=(_dt(0.05, 3), _dt(0.02, 3), _dt(0.01, 3),
              _knob("kmax2", 2, 2, **{"flow.kmax2": 2}),
              _knob("N0", 2500, 2, **{"particles.N0": 2500,
                                      "particles.r1": _volume_fraction_r1(2500)})),
    skip_t_end=10.0)


# ------------------------------------------------------------------------ one run, in a worker
def _init_worker():
    """One Numba thread per worker; compile (or load from cache) before anything is timed."""
    import numba

    numba.set_num_threads(1)
    from particle_model.engine import Simulation

    tiny = accuracy_scene().updated({"particles.N0": 300, "run.t_end": 0.2})
    Simulation(tiny, seed=0).advance()


def _run_one(scene_json: str, seed: int) -> dict:
    """One realization: the series, the steady distribution, events in the averaging
    window, and its cost."""
    from particle_model.engine import Simulation
    from particle_model.output import to_dataset

    scene = Scene.from_json(scene_json)
    wall, cpu = time.perf_counter(), time.process_time()
    sim = Simulation(scene, seed=seed)
    sim.advance(sim.plan.average_from)
    tal = sim.tallies
    c0, b0 = tal.collisions.total, int(tal.breakups.sum())
    sim.advance()
    ds = to_dataset(sim)
    cpu, wall = time.process_time() - cpu, time.perf_counter() - wall
    t = ds[nm.TIME].values
    n = ds[nm.N_AGGREGATES].values
    t0 = sim.plan.average_from * sim.plan.h
    return dict(seed=seed, cpu=cpu, wall=wall, load=os.getloadavg()[0], t=t,
                mean_size=ds[nm.MEAN_SIZE].values, steady=ds[nm.STEADY_DISTRIBUTION].values,
                n_window=float(n[t >= t0].mean()), window=float(sim.plan.t_end - t0),
                collisions=tal.collisions.total - c0, breakups=int(tal.breakups.sum()) - b0,
                timers=dict(sim.timers))


# ------------------------------------------------------------------ skips, in a worker
@contextlib.contextmanager
def _patched(obj, name, value):
    old = getattr(obj, name)
    setattr(obj, name, value)
    try:
        yield
    finally:
        setattr(obj, name, old)


def _skip_run(variant: str, scene_json: str, seed: int) -> dict:
    """One run of the skip study with the skip `variant` turned off (or "base")."""
    from particle_model import flow, motion, neighbours
    from particle_model.engine import Simulation

    class EveryGradient(Simulation):
        def _break_up(self, u_hat, bound, t):
            super()._break_up(u_hat, math.inf, t)

    scene = Scene.from_json(scene_json)
    if variant == "aggregation_off":
        scene = scene.updated({"run.aggregation": False})
    if variant == "fragmentation_off":
        scene = scene.updated({"run.fragmentation": False})
    points = []
    builds = []
    tally_cost = [0.0]
    original_shear = flow.shear
    original_build = Simulation._build

    def shear(modes, u_hat, x, rows=None):
        points.append(x.shape[0] if rows is None else len(rows))
        return original_shear(modes, u_hat, x, rows)

    def build(self, lip):
        builds.append(self.step)
        return original_build(self, lip)

    def histogram(s):  # the per-step tally the engine does not keep
        start = time.process_time()
        np.bincount(s.a[: s.n][s.a[: s.n] > 0], minlength=s.N0 + 1)
        tally_cost[0] += time.process_time() - start

    cls = EveryGradient if variant == "shear_bound_off" else Simulation
    with contextlib.ExitStack() as stack:
        stack.enter_context(_patched(flow, "shear", shear))
        stack.enter_context(_patched(Simulation, "_build", build))
        if variant == "inertialess_off":
            stack.enter_context(_patched(motion, "INERTIALESS_RATIO", math.inf))
        if variant == "list_reuse_off":
            stack.enter_context(_patched(neighbours.NeighbourList, "valid",
                                         lambda self, M: False))
        sim = cls(scene, seed=seed)
        live = []
        cpu = time.process_time()
        sim.advance(on_step=(histogram if variant == "base" else
                             lambda s: live.append(s.n_live)))
        cpu = time.process_time() - cpu - tally_cost[0]
    steps = sim.plan.n_steps
    return dict(variant=variant, cpu=cpu, timers=dict(sim.timers), steps=steps,
                shear_points=sum(points), builds=len(builds), n_live_mean=(
                    float(np.mean(live)) if live else float("nan")),
                tally_cost=tally_cost[0],
                inertialess_up_to=int(np.flatnonzero(sim.tables.inert[1:] == 0).max(initial=-1)
                                      + 1))


SKIP_VARIANTS = ("base", "inertialess_off", "shear_bound_off", "list_reuse_off",
                 "aggregation_off", "fragmentation_off")


# ------------------------------------------------------------------------------ estimates
def _relax(run, window):
    alpha, alpha_se, tau, _, win = ob.relaxation(run["t"], run["mean_size"], window=window,
                                                 warn=False)
    return alpha, alpha_se, tau, win.steady


def _padded(runs):
    K = max(r["steady"].size for r in runs)
    out = np.zeros((len(runs), K))
    for i, r in enumerate(runs):
        out[i, : r["steady"].size] = r["steady"]
    return out


def _distribution(runs, scene, edges):
    counts = _padded(runs).mean(axis=0)
    _, d = ob.distribution_by_radius(counts, scene.particles.r1, scene.aggregates.df, edges)
    return d / d.sum()


def _tv(p, q):
    return 0.5 * float(np.abs(p - q).sum())


@dataclass
class Estimate:
    setting: str
    knob: str
    R: int
    cost: float
    wall: float
    alpha: float
    alpha_se: float
    tau: float
    tau_se: float
    dist: np.ndarray
    steady: bool
    e_alpha: float = float("nan")
    s_alpha: float = float("nan")
    e_tau: float = float("nan")
    s_tau: float = float("nan")
    tv: float = float("nan")


def _estimates(setting, scene, runs, edges, window, subsets=True):
    rows = [_relax(r, window) for r in runs]
    alphas = np.array([r[0] for r in rows])
    taus = np.array([r[2] for r in rows])
    if len(runs) > 1:
        s_alpha, s_tau = alphas.std(ddof=1), taus.std(ddof=1)
    else:
        s_alpha, s_tau = rows[0][1], float("nan")
    cpu = float(np.mean([r["cpu"] for r in runs]))
    wall = float(np.mean([r["wall"] for r in runs]))
    sizes = [1, 2, 4, 8, 16, 32]
    Rs = [R for R in sizes if R < len(runs)] + [len(runs)] if subsets else [len(runs)]
    out = []
    for R in Rs:
        out.append(Estimate(setting.name, setting.knob, R, R * cpu, R * wall,
                            float(alphas[:R].mean()), s_alpha / math.sqrt(R),
                            float(taus[:R].mean()), s_tau / math.sqrt(R),
                            _distribution(runs[:R], scene, edges),
                            all(r[3] for r in rows[:R])))
    return out


def _score(est, ref, ref_split_tv):
    est.e_alpha = abs(est.alpha - ref.alpha) / ref.alpha
    est.s_alpha = math.hypot(est.alpha_se, ref.alpha_se) / ref.alpha
    est.e_tau = abs(est.tau - ref.tau) / abs(ref.tau)
    est.s_tau = math.hypot(np.nan_to_num(est.tau_se), ref.tau_se) / abs(ref.tau)
    est.tv = _tv(est.dist, ref.dist)


def _within(est, X, what):
    if what == "alpha":
        return est.e_alpha + 2 * est.s_alpha <= X
    if what == "tau":
        return est.e_tau + 2 * est.s_tau <= X
    if what == "distribution":
        return est.tv <= X
    return all(_within(est, X, w) for w in ("alpha", "tau", "distribution"))


def _pareto(points, key):
    """Indices of the points not dominated in (cost, key)."""
    order = sorted(range(len(points)), key=lambda i: (points[i].cost, key(points[i])))
    front, best = [], math.inf
    for i in order:
        if key(points[i]) < best:
            front.append(i)
            best = key(points[i])
    return front


# --------------------------------------------------------------------------------- dt study
def _rates(runs):
    per = np.array([r["breakups"] / r["window"] / r["n_window"] for r in runs])
    coll = np.array([r["collisions"] / r["window"] / r["n_window"] for r in runs])
    se = lambda a: a.std(ddof=1) / math.sqrt(a.size) if a.size > 1 else float("nan")  # noqa: E731
    return per.mean(), se(per), coll.mean(), se(coll)


def _fit_sqrt(dts, y, se):
    """Weighted least squares y = a0 + c dt^(1/2): (a0, se_a0, c, se_c)."""
    X = np.stack([np.ones_like(dts), np.sqrt(dts)], 1)
    w = 1.0 / np.asarray(se) ** 2
    A = X.T @ (w[:, None] * X)
    cov = np.linalg.inv(A)
    beta = cov @ X.T @ (w * y)
    chi2 = float((w * (y - X @ beta) ** 2).sum()) / max(1, len(y) - 2)
    cov *= max(1.0, chi2)
    return beta[0], math.sqrt(cov[0, 0]), beta[1], math.sqrt(cov[1, 1])


def _fit_power(dts, y, se):
    """Weighted least squares of y = a0 + c dt^p (p free): (a0, p, se_p) or None."""
    from scipy.optimize import curve_fit

    try:
        popt, pcov = curve_fit(lambda d, a0, c, p: a0 + c * d ** p, dts, y, sigma=se,
                               p0=(y.min(), (y.max() - y.min()) / 0.3, 0.5),
                               bounds=([0, -np.inf, 0.05], [np.inf, np.inf, 3.0]),
                               absolute_sigma=False, maxfev=20000)
        return popt[0], popt[2], math.sqrt(pcov[2, 2])
    except (RuntimeError, ValueError):
        return None


def _slope(dts, y, se):
    """Weighted log-log slope d ln y / d ln dt and its error."""
    x, ly, w = np.log(dts), np.log(y), (np.asarray(y) / np.asarray(se)) ** 2
    X = np.stack([np.ones_like(x), x], 1)
    cov = np.linalg.inv(X.T @ (w[:, None] * X))
    beta = cov @ X.T @ (w * ly)
    chi2 = float((w * (ly - X @ beta) ** 2).sum()) / max(1, len(y) - 2)
    return beta[1], math.sqrt(cov[1, 1] * max(1.0, chi2))


# ----------------------------------------------------------------------------------- main
def _execute(plan, base, workers):
    """Every run of the plan (and the skip study), longest first, on `workers` processes."""
    tasks = []
    for s in (plan.reference, *plan.settings):
        scene = s.scene(base)
        cost = scene.particles.N0 * (1 + 0.03 / scene.run.dt) * (1 + scene.flow.kmax2 / 6)
        for i in range(s.runs):
            tasks.append((cost, s.name, _run_one, (scene.to_json(), s.first_seed + i)))
    skip_scene = base.updated({"run.t_end": plan.skip_t_end})
    for v in SKIP_VARIANTS:
        for _ in range(plan.skip_repeats):
            tasks.append((1e9 * plan.skip_t_end, "skip:" + v, _skip_run,
                          (v, skip_scene.to_json(), plan.skip_seed)))
    tasks.sort(key=lambda t: -t[0])
    results = {}
    ctx = get_context("spawn")
    with ProcessPoolExecutor(max_workers=workers, mp_context=ctx,
                             initializer=_init_worker) as pool:
        futures = [(name, pool.submit(fn, *args)) for _, name, fn, args in tasks]
        for name, fut in futures:
            results.setdefault(name, []).append(fut.result())
    for runs in results.values():
        runs.sort(key=lambda r: r.get("seed", 0))
    return results


def _best(runs):
    """The least of each time over repeats of one variant (the neighbours' load only adds)."""
    best = dict(runs[0])
    best["cpu"] = min(r["cpu"] for r in runs)
    best["tally_cost"] = min(r["tally_cost"] for r in runs)
    best["timers"] = {k: min(r["timers"][k] for r in runs) for k in runs[0]["timers"]}
    return best


def _skip_lines(skips) -> list[str]:
    by = {r[0]["variant"]: _best(r) for k, r in skips.items()}
    base = by["base"]
    T = base["timers"]
    total = base["cpu"]
    steps = base["steps"]

    def pct(x):
        return f"{100 * x / total:.1f} %"

    lines = ["| skip | with the skip | without it | saves |", "|---|---|---|---|"]
    ie = by["inertialess_off"]["timers"]["motion"]
    lines.append(f"| inertialess motion (sizes 1 to {base['inertialess_up_to']}) | motion "
                 f"{T['motion']:.2f} s | "
                 f"{ie:.2f} s | {ie - T['motion']:.2f} s ({pct(ie - T['motion'])} of the run) |")
    sb = by["shear_bound_off"]
    lines.append(f"| S only where S_crit(a) < box bound | {base['shear_points']} S evaluations, "
                 f"break-up stage {T['fragmentation']:.2f} s | {sb['shear_points']} evaluations, "
                 f"{sb['timers']['fragmentation']:.2f} s | "
                 f"{1 - base['shear_points'] / max(1, sb['shear_points']):.0%} of evaluations, "
                 f"{sb['timers']['fragmentation'] - T['fragmentation']:.2f} s |")
    lr = by["list_reuse_off"]
    lines.append(f"| candidate-list reuse | {base['builds']} builds in {steps} steps, contact "
                 f"stage {T['collisions']:.2f} s | {lr['builds']} builds, "
                 f"{lr['timers']['collisions']:.2f} s | "
                 f"{lr['timers']['collisions'] - T['collisions']:.2f} s "
                 f"({pct(lr['timers']['collisions'] - T['collisions'])}) |")
    ag = by["aggregation_off"]
    lines.append(f"| no contact search when aggregation is off | contact stage "
                 f"{ag['timers']['collisions']:.2f} s (wrap only) | {T['collisions']:.2f} s with "
                 f"aggregation on | {T['collisions'] - ag['timers']['collisions']:.2f} s "
                 f"({pct(T['collisions'] - ag['timers']['collisions'])}) |")
    fr = by["fragmentation_off"]
    lines.append(f"| no break-up pass when fragmentation is off | break-up stage "
                 f"{fr['timers']['fragmentation']:.3f} s | {T['fragmentation']:.2f} s with "
                 f"fragmentation on | {T['fragmentation'] - fr['timers']['fragmentation']:.2f} s "
                 f"({pct(T['fragmentation'] - fr['timers']['fragmentation'])}) |")
    lines.append(f"| size tallies closed at events, not per step | O(events) | per-step "
                 f"histogram {base['tally_cost']:.2f} s | {base['tally_cost']:.2f} s "
                 f"({pct(base['tally_cost'])}) |")
    return lines


def main(out_dir=None, *, fast: bool = False, workers: int = 2, plan: Plan | None = None):
    """Run the study and write particle_accuracy.{md,csv,png} and particle_accuracy_dt.png
    into out_dir (default reports/out/benchmarks/); returns the summary dict."""
    import matplotlib

    matplotlib.use("agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker

    plan = plan or (FAST if fast else FULL)
    out = Path(out_dir) if out_dir is not None else OUT
    out.mkdir(parents=True, exist_ok=True)
    base = accuracy_scene().updated({"run.t_end": plan.t_end})
    start = time.perf_counter()
    load0 = os.getloadavg()
    results = _execute(plan, base, workers)
    elapsed = time.perf_counter() - start
    load1 = os.getloadavg()
    window = base.run.window
    K = max(r["steady"].size for runs in results.values() for r in runs if "steady" in r)
    edges = ob.radius_bins(base.particles.r1, base.aggregates.df, K)
    ref_runs = results[plan.reference.name]
    ref_scene = plan.reference.scene(base)
    (ref,) = _estimates(plan.reference, ref_scene, ref_runs, edges, window, subsets=False)
    half = len(ref_runs) // 2
    split_tv = _tv(_distribution(ref_runs[:half], ref_scene, edges),
                   _distribution(ref_runs[half:], ref_scene, edges))
    points = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ob.NotSteadyWarning)
        for s in plan.settings:
            for est in _estimates(s, s.scene(base), results[s.name], edges, window):
                _score(est, ref, split_tv)
                points.append(est)

    # dt study (the dt settings and the reference)
    dt_settings = [s for s in plan.settings if s.knob == "dt"] + [plan.reference]
    dts, alpha, alpha_se, rate, rate_se, coll, coll_se = [], [], [], [], [], [], []
    for s in dt_settings:
        runs = results[s.name]
        (e,) = _estimates(s, s.scene(base), runs, edges, window, subsets=False)
        r = _rates(runs)
        dts.append(s.scene(base).run.dt)
        alpha.append(e.alpha)
        alpha_se.append(e.alpha_se)
        rate.append(r[0])
        rate_se.append(r[1])
        coll.append(r[2])
        coll_se.append(r[3])
    order = np.argsort(dts)
    dts, alpha, alpha_se = (np.asarray(a)[order] for a in (dts, alpha, alpha_se))
    rate, rate_se, coll, coll_se = (np.asarray(a)[order] for a in (rate, rate_se, coll,
                                                                   coll_se))
    a0, a0_se, c, c_se = _fit_sqrt(dts, alpha, alpha_se)
    power = _fit_power(dts, alpha, alpha_se) if len(dts) >= 4 else None
    q, q_se = _slope(dts, rate, rate_se)
    q_small, q_small_se = _slope(dts[:3], rate[:3], rate_se[:3])
    dt_ref = ref_scene.run.dt
    ref_bias = c * math.sqrt(dt_ref) / a0
    i01 = int(np.argmin(np.abs(dts - BASE_DT)))
    bias01 = (alpha[i01] - a0) / a0
    bias01_se = math.hypot(alpha_se[i01], a0_se) / a0

    # cheapest settings
    whats = ("alpha", "tau", "distribution", "all")
    cheapest = {}
    for X in (0.01, 0.05):
        for w in whats:
            ok = [p for p in points if _within(p, X, w)]
            cheapest[(X, w)] = min(ok, key=lambda p: p.cost) if ok else None

    # ---------------------------------------------------------------- figures
    colors = dict(dt="C0", kmax2="C1", N0="C2")
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.6))
    metrics = [("alpha_inf", lambda p: p.e_alpha, lambda p: p.s_alpha, ref.alpha_se / ref.alpha),
               ("tau_inf", lambda p: p.e_tau, lambda p: p.s_tau, ref.tau_se / abs(ref.tau)),
               ("steady distribution (TV distance)", lambda p: p.tv, None, split_tv)]
    for ax, (title, key, err, floor) in zip(axes, metrics):
        for knob, col in colors.items():
            sel = [p for p in points if p.knob == knob]
            if not sel:
                continue
            ys = [max(key(p), 1e-4) for p in sel]
            yerr = None if err is None else [
                [min(2 * err(p), 0.9 * y) for p, y in zip(sel, ys)], [2 * err(p) for p in sel]]
            ax.errorbar([p.cost for p in sel], ys, yerr=yerr, fmt="o",
                        color=col, ms=4, alpha=0.75, elinewidth=0.6, label=knob)
            for p in sel:
                if p.R == max(q.R for q in sel if q.setting == p.setting):
                    ax.annotate(p.setting.split("=")[1], (p.cost, max(key(p), 1e-4)),
                                fontsize=6, xytext=(3, 2), textcoords="offset points")
        front = _pareto(points, key)
        xs = [points[i].cost for i in front] + [max(p.cost for p in points)]
        ys = [max(key(points[i]), 1e-4) for i in front]
        ax.step(xs, ys + ys[-1:], where="post", color="k", lw=1, label="Pareto front")
        for X in (0.01, 0.05):
            ax.axhline(X, color="grey", ls=":", lw=0.8)
        ax.axhline(floor, color="C3", ls="--", lw=0.8, label="reference's own noise")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("run time of the estimate [s] (sum over realizations, one thread)")
        ax.set_title(title, fontsize=10)
    axes[0].set_ylabel("error against the reference")
    axes[0].legend(fontsize=7)
    fig.suptitle(f"particle engine, scene {base.name} (N0 = {base.particles.N0}, "
                 f"t_end = {base.run.t_end:g}): error against run time; reference dt = "
                 f"{dt_ref:g}, {len(ref_runs)} realizations", fontsize=10)
    fig.tight_layout()
    png = out / "particle_accuracy.png"
    fig.savefig(png, dpi=110)
    plt.close(fig)

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.2))
    ax1.errorbar(dts, alpha, yerr=2 * alpha_se, fmt="o", color="C0", label="alpha_inf (2 s.e.)")
    grid = np.geomspace(dts.min() / 4, dts.max(), 100)
    ax1.plot(grid, a0 + c * np.sqrt(grid), "k-", lw=1,
             label=f"a0 + c dt^1/2, a0 = {a0:.3g} ± {a0_se:.2g}")
    ax1.axhline(a0, color="grey", ls=":", lw=0.8)
    ax1.set_xscale("log")
    ax1.set_xlabel("dt [tau_f]")
    ax1.set_ylabel("alpha_inf")
    ax1.legend(fontsize=8)
    ax2.errorbar(dts, rate, yerr=2 * rate_se, fmt="o", color="C3", label="break-up events")
    ax2.errorbar(dts, coll, yerr=2 * coll_se, fmt="s", color="C0", ms=4,
                 label="merges")
    ax2.plot(grid, rate[0] * (grid / dts[0]) ** -0.5, "k:", lw=0.8, label="dt^(-1/2)")
    ax2.set_xscale("log")
    ax2.set_yscale("log")
    for ax in (ax1, ax2):
        ax.set_xticks(dts, [f"{d:g}" for d in dts])
        ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
    ax2.set_xlabel("dt [tau_f]")
    ax2.set_ylabel("events per aggregate per tau_f (steady window)")
    ax2.legend(fontsize=8)
    fig.tight_layout()
    png_dt = out / "particle_accuracy_dt.png"
    fig.savefig(png_dt, dpi=110)
    plt.close(fig)

    # ---------------------------------------------------------------- tables
    with open(out / "particle_accuracy.csv", "w", newline="") as fh:
        wr = csv.writer(fh)
        wr.writerow(["setting", "knob", "R", "cost_cpu_s", "wall_s", "alpha", "alpha_se",
                     "err_alpha", "sigma_err_alpha", "tau", "tau_se", "err_tau",
                     "sigma_err_tau", "tv", "steady"])
        wr.writerow(["reference", "reference", len(ref_runs), ref.cost, ref.wall, ref.alpha,
                     ref.alpha_se, 0, 0, ref.tau, ref.tau_se, 0, 0, split_tv, ref.steady])
        for p in points:
            wr.writerow([p.setting, p.knob, p.R, f"{p.cost:.2f}", f"{p.wall:.2f}",
                         f"{p.alpha:.5g}", f"{p.alpha_se:.3g}", f"{p.e_alpha:.4f}",
                         f"{p.s_alpha:.4f}", f"{p.tau:.5g}", f"{p.tau_se:.3g}",
                         f"{p.e_tau:.4f}", f"{p.s_tau:.4f}", f"{p.tv:.4f}", p.steady])
    with open(out / "particle_accuracy_runs.csv", "w", newline="") as fh:
        wr = csv.writer(fh)
        wr.writerow(["setting", "seed", "cpu_s", "wall_s", "load", "alpha", "tau", "steady",
                     "breakups_per_aggregate_per_tau", "merges_per_aggregate_per_tau"])
        for name, runs in results.items():
            if name.startswith("skip:"):
                continue
            for r in runs:
                a, _, t, st = _relax(r, window)
                wr.writerow([name, r["seed"], f"{r['cpu']:.2f}", f"{r['wall']:.2f}",
                             f"{r['load']:.2f}", f"{a:.5g}", f"{t:.5g}", st,
                             f"{r['breakups'] / r['window'] / r['n_window']:.5g}",
                             f"{r['collisions'] / r['window'] / r['n_window']:.5g}"])

    def fmt_setting(p):
        if p is None:
            return "none"
        return (f"{p.setting}, R = {p.R}: {p.cost:.0f} s (alpha {100 * p.e_alpha:.1f} ± "
                f"{100 * p.s_alpha:.1f} %, tau {100 * p.e_tau:.1f} ± {100 * p.s_tau:.1f} %, "
                f"TV {p.tv:.3f})")

    best_rows = ["| target | alpha_inf | tau_inf | distribution | all three |",
                 "|---|---|---|---|---|"]
    for X in (0.01, 0.05):
        best_rows.append(f"| within {X:.0%} | " + " | ".join(
            fmt_setting(cheapest[(X, w)]) for w in whats) + " |")
    table = ["| setting | R | run time [s] | wall [s] | alpha_inf | err alpha [%] | tau_inf | "
             "err tau [%] | TV |", "|---|---|---|---|---|---|---|---|---|",
             f"| **reference** (dt = {dt_ref:g}) | {len(ref_runs)} | {ref.cost:.0f} | "
             f"{ref.wall:.0f} | {ref.alpha:.3f} ± {ref.alpha_se:.3f} | - | {ref.tau:.2f} ± "
             f"{ref.tau_se:.2f} | - | split-half {split_tv:.3f} |"]
    for p in points:
        table.append(f"| {p.setting} | {p.R} | {p.cost:.1f} | {p.wall:.1f} | {p.alpha:.3f} ± "
                     f"{p.alpha_se:.3f} | {100 * p.e_alpha:.1f} ± {100 * p.s_alpha:.1f} | "
                     f"{p.tau:.2f} ± {p.tau_se:.2f} | {100 * p.e_tau:.1f} ± "
                     f"{100 * p.s_tau:.1f} | {p.tv:.3f} |")
    dt_rows = ["| dt | realizations | alpha_inf | break-ups / aggregate / tau_f | "
               "merges / aggregate / tau_f |", "|---|---|---|---|---|"]
    counts = {s.scene(base).run.dt: s.runs for s in dt_settings}
    for i in range(len(dts)):
        dt_rows.append(f"| {dts[i]:g} | {counts[dts[i]]} | {alpha[i]:.3f} ± {alpha_se[i]:.3f} "
                       f"| {rate[i]:.4f} ± {rate_se[i]:.4f} | {coll[i]:.4f} ± {coll_se[i]:.4f} |")
    findings = [
        f"- alpha_inf against dt, fitted a0 + c dt^(1/2): a0 = {a0:.3f} ± {a0_se:.3f}, "
        f"c = {c:.2f} ± {c_se:.2f}"
        + (f"; with the exponent free, p = {power[1]:.2f} ± {power[2]:.2f} "
           f"(a0 = {power[0]:.3f})" if power else "") + ".",
        f"- dt = {dts[i01]:g} against the dt -> 0 extrapolation: {100 * bias01:+.1f} ± "
        f"{100 * bias01_se:.1f} %; against the reference: "
        + next((f"{100 * p.e_alpha:.1f} ± {100 * p.s_alpha:.1f} %" for p in points
                if p.setting == "dt=0.01" and p.R == max(q.R for q in points
                                                         if q.setting == "dt=0.01")), "n/a")
        + ".",
        f"- the reference's own error: statistical {100 * ref.alpha_se / ref.alpha:.1f} % "
        f"(alpha_inf), {100 * ref.tau_se / abs(ref.tau):.1f} % (tau_inf), split-half TV "
        f"{split_tv:.3f}; its dt bias from the fit, c dt_ref^(1/2) / a0 = "
        f"{100 * ref_bias:+.1f} %.",
        f"- break-up events per aggregate per tau_f against dt: log-log slope {q:.2f} ± "
        f"{q_se:.2f} over dt = {dts.min():g} to {dts.max():g} ({q_small:.2f} ± "
        f"{q_small_se:.2f} over the three smallest dt); dt^(-1/2) would be -0.5. In the "
        f"steady state merges balance the fragments made, so the break-up rate follows the "
        f"steady size distribution.",
    ]
    text = "\n".join([
        f"# Particle engine: error against run time (scene {base.name}, hash "
        f"{base.content_hash()})", "",
        f"Regenerate: `python -m reports.benchmarks.particle_accuracy{' --fast' if fast else ''}`"
        f" ({workers} worker processes, one Numba thread each). Study wall time "
        f"{elapsed / 60:.1f} min; load average {load0[0]:.1f} at the start, {load1[0]:.1f} at "
        f"the end.", "",
        f"![Pareto]({png.name})", "", f"![dt]({png_dt.name})", "",
        "## Cheapest settings (error + 2 s.e. below the target; TV below it)", "",
        *best_rows, "", "## dt dependence", "", *dt_rows, "", *findings, "",
        f"## What the skips save (accuracy scene to t = {plan.skip_t_end:g}, dt = "
        f"{base.run.dt:g}, seed {plan.skip_seed}, one thread; stage times are the least of "
        f"{plan.skip_repeats} repeats; percentages are of the whole run with every skip)", "",
        *_skip_lines(
            {k: v for k, v in results.items() if k.startswith("skip:")}), "",
        "## Every setting", "", *table, ""])
    (out / "particle_accuracy.md").write_text(text)
    print(text, flush=True)
    return dict(reference=ref, points=points, a0=(a0, a0_se), sqrt_coefficient=(c, c_se),
                power_fit=power, breakup_slope=(q, q_se), dt01_bias=(bias01, bias01_se),
                reference_bias=ref_bias, split_tv=split_tv, cheapest=cheapest,
                page=out / "particle_accuracy.md", elapsed=elapsed)


def _cli(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--fast", action="store_true", help="a few-minute version")
    parser.add_argument("--workers", type=int, default=2, help="worker processes (default 2)")
    parser.add_argument("--out", type=Path, default=None, help=f"output folder ({OUT})")
    args = parser.parse_args(argv)
    main(args.out, fast=args.fast, workers=args.workers)


if __name__ == "__main__":
    _cli()
