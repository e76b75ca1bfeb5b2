"""Particle engine: error against run time over its accuracy knobs, the dt dependence of
alpha_inf and of the break-up rate, and what each skip saves (issue 6).

    python -m reports.benchmarks.particle_accuracy [--fast] [--workers N] [--out DIR] [--reuse]

Scene: `quick` with a quarter of its primaries at the same volume fraction (N0 = 5000,
r1 = 0.02 * 4^(1/3)) and t_end = 100 tau_f (steady from about 50 tau_f): `accuracy_scene`.
Reference: the same scene at dt = 0.000625 over 12 flow realizations (seeds 1000...), the
settings at seeds 0, 1, ... Knobs, one at a time from dt = 0.01, kmax2 = 3, N0 = 5000:
dt from 0.1 to 0.00125; kmax2 = 1, 2, 6; N0 = 2500 and 10 000 (r1 scaled to keep the volume
fraction; N0 sets the concentration, so this is another scene, not a discretisation); and
the number of realizations R = 1, 2, 4, ... (the first R seeds of each setting). Since
every estimate is noisy, the cheapest settings are also predicted from a fit of alpha_inf
against dt (its bias) and one realization's spread.

Errors against the reference: |alpha - alpha_ref| / alpha_ref and the same for tau_inf
(`compare.analysis.observables.relaxation` per run, mean over runs), and the total variation
distance of the time-averaged steady distribution (the Dataset's, averaged from t_end / 2) on shared
radius bins (`compare.analysis.observables.distribution_by_radius`). The standard error of a mean of
R runs is s / sqrt(R), s the spread over all runs of that setting. A setting is "within X %"
when its error plus twice the combined standard error of setting and reference is below X %
(for the distance: when the distance itself, which noise only inflates, is below X / 100).

Cost: CPU seconds of one-thread runs (each worker runs one Numba thread), summed over the R
runs: the wall time the estimate would take on one idle core. On this shared machine the
wall times (also recorded) move with the neighbours' load, which is printed.
"""

from __future__ import annotations

import math
import os
import time
import warnings
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from multiprocessing import get_context
from pathlib import Path

import numpy as np

from compare.analysis import observables as ob
from compare.analysis.agreement import total_variation
from compare.base import names as nm
from compare.base.io import write_text
from compare.base.options import positive_int
from compare.base.scene import Scene
from compare.base.threads import thread_settings
from reports.benchmarks import accuracy
from reports.benchmarks.particle_plan import (
    FAST,
    FULL,
    Plan,
    accuracy_scene,
    estimate_cost,
    relax,
)
from reports.benchmarks.particle_skips import SKIP_VARIANTS, skip_run

OUT = accuracy.OUT
SAVED = "particle_accuracy_runs.json"      # the runs of the last study, in its out folder
SERIES = ("t", "mean_size", "steady")      # the arrays of a run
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
    sim.advance(sim.time_grid.average_from)
    tal = sim.tallies
    c0, b0 = tal.collisions.total, int(tal.breakups.sum())
    f0 = tal.fragments_per_event.copy()
    sim.advance()
    ds = to_dataset(sim)
    cpu, wall = time.process_time() - cpu, time.perf_counter() - wall
    t = ds[nm.TIME].values
    n = ds[nm.N_AGGREGATES].values
    t0 = sim.time_grid.average_from * sim.time_grid.h
    return dict(seed=seed, cpu=cpu, wall=wall, load=os.getloadavg()[0], t=t,
                mean_size=ds[nm.MEAN_SIZE].values, steady=ds[nm.STEADY_DISTRIBUTION].values,
                n_window=float(n[t >= t0].mean()), window=float(sim.time_grid.t_end - t0),
                collisions=tal.collisions.total - c0, breakups=int(tal.breakups.sum()) - b0,
                fragments=int((np.arange(f0.size) * (sim.tallies.fragments_per_event - f0))
                              .sum()), timers=dict(sim.timers))


# ------------------------------------------------------------------------------ estimates
def _padded(runs):
    K = max(r["steady"].size for r in runs)
    out = np.zeros((len(runs), K))
    for i, r in enumerate(runs):
        out[i, : r["steady"].size] = r["steady"]
    return out


def _distribution(runs, scene, edges):
    return accuracy.by_radius(_padded(runs).mean(axis=0), scene, edges)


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
    rows = [relax(r, window) for r in runs]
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


def _score(est, ref):
    est.e_alpha = abs(est.alpha - ref.alpha) / ref.alpha
    est.s_alpha = math.hypot(est.alpha_se, ref.alpha_se) / ref.alpha
    est.e_tau = abs(est.tau - ref.tau) / abs(ref.tau)
    est.s_tau = math.hypot(np.nan_to_num(est.tau_se), ref.tau_se) / abs(ref.tau)
    est.tv = total_variation(est.dist, ref.dist)


def _error(est, what, strict=True):
    """The error of `what` (plus twice its standard error when strict; the distance is taken
    as it is: noise only inflates it); for "all", the largest of the three."""
    k = 2.0 if strict else 0.0
    if what == "alpha":
        return est.e_alpha + k * est.s_alpha
    if what == "tau":
        return est.e_tau + k * est.s_tau
    if what == "distribution":
        return est.tv
    return float(np.max([_error(est, w, strict) for w in ("alpha", "tau", "distribution")]))


# --------------------------------------------------------------------------------- dt study
def _se(a):
    a = np.asarray(a, float)
    return a.std(ddof=1) / math.sqrt(a.size) if a.size > 1 else float("nan")


def _rates(runs):
    """Per aggregate per tau_f in the averaging window: break-ups, merges; fragments per
    break-up; each (mean, standard error) over the runs."""
    per = [r["breakups"] / r["window"] / r["n_window"] for r in runs]
    coll = [r["collisions"] / r["window"] / r["n_window"] for r in runs]
    frag = [r["fragments"] / max(1, r["breakups"]) for r in runs]
    return {k: (float(np.mean(v)), _se(v)) for k, v in
            dict(breakups=per, merges=coll, fragments=frag).items()}


def _fit_sqrt(dts, y, se):
    """Weighted least squares y = a0 + c dt^(1/2): (a0, se_a0, c, se_c)."""
    X = np.stack([np.ones_like(dts), np.sqrt(dts)], 1)
    w = 1.0 / np.asarray(se) ** 2
    cov = np.linalg.inv(X.T @ (w[:, None] * X))
    beta = cov @ X.T @ (w * y)
    chi2 = float((w * (y - X @ beta) ** 2).sum()) / max(1, len(y) - 2)
    cov *= max(1.0, chi2)
    return beta[0], math.sqrt(cov[0, 0]), beta[1], math.sqrt(cov[1, 1])


def _fit_power(dts, y, se):
    """Weighted least squares y = a0 + c dt^p, p free: (a0, se_a0, c, p, se_p) or None."""
    from scipy.optimize import curve_fit

    try:
        popt, pcov = curve_fit(lambda d, a0, c, p: a0 + c * d ** p, dts, y, sigma=se,
                               p0=(y.min(), (y.max() - y.min()) / 0.3, 0.5),
                               bounds=([0, -np.inf, 0.05], [np.inf, np.inf, 3.0]),
                               absolute_sigma=False, maxfev=20000)
    except (RuntimeError, ValueError):
        return None
    return popt[0], math.sqrt(pcov[0, 0]), popt[1], popt[2], math.sqrt(pcov[2, 2])


def _slope(dts, y, se):
    """Weighted log-log slope d ln y / d ln dt and its error."""
    x, ly, w = np.log(dts), np.log(y), (np.asarray(y) / np.asarray(se)) ** 2
    X = np.stack([np.ones_like(x), x], 1)
    cov = np.linalg.inv(X.T @ (w[:, None] * X))
    beta = cov @ X.T @ (w * ly)
    chi2 = float((w * (ly - X @ beta) ** 2).sum()) / max(1, len(y) - 2)
    return beta[1], math.sqrt(cov[1, 1] * max(1.0, chi2))


def _predicted(bias, spread, cost, X):
    """Cheapest (dt, R, cost) with bias(dt)^2 + spread^2 / R <= X^2 on a grid of dt, from
    the fitted bias, the spread of one realization and the cost of one run."""
    best = None
    for dt in np.geomspace(1e-5, 0.1, 201):
        b = abs(bias(dt))
        if b >= X:
            continue
        R = max(1, math.ceil(spread ** 2 / (X ** 2 - b ** 2)))
        c = R * cost(dt)
        if best is None or c < best[2]:
            best = (float(dt), R, float(c), float(b))
    return best


# ----------------------------------------------------------------------------------- runs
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
            tasks.append((1e9 * plan.skip_t_end, "skip:" + v, skip_run,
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


# ------------------------------------------------------------------------------- analysis
def _analyse(plan, base, results):
    window = base.run.window
    K = max(r["steady"].size for runs in results.values() for r in runs if "steady" in r)
    edges = accuracy.radius_bins(base, K)
    ref_runs = results[plan.reference.name]
    ref_scene = plan.reference.scene(base)
    (ref,) = _estimates(plan.reference, ref_scene, ref_runs, edges, window, subsets=False)
    half = len(ref_runs) // 2
    split_tv = total_variation(_distribution(ref_runs[:half], ref_scene, edges),
                               _distribution(ref_runs[half:], ref_scene, edges))
    points, whole = [], {}
    for s in plan.settings:
        ests = _estimates(s, s.scene(base), results[s.name], edges, window)
        for est in ests:
            _score(est, ref)
        points.extend(ests)
        whole[s.name] = ests[-1]
    whole[ref.setting] = ref

    # dt study: the dt settings and the reference
    dt_settings = sorted([s for s in plan.settings if s.knob == "dt"] + [plan.reference],
                         key=lambda s: s.scene(base).run.dt)
    dts = np.array([s.scene(base).run.dt for s in dt_settings])
    alpha = np.array([whole[s.name].alpha for s in dt_settings])
    alpha_se = np.array([whole[s.name].alpha_se for s in dt_settings])
    rates = [_rates(results[s.name]) for s in dt_settings]
    cpu = np.array([np.mean([r["cpu"] for r in results[s.name]]) for s in dt_settings])
    a0, a0_se, c, c_se = _fit_sqrt(dts, alpha, alpha_se)
    power = _fit_power(dts, alpha, alpha_se) if len(dts) >= 4 else None
    br = np.array([r["breakups"][0] for r in rates])
    br_se = np.array([r["breakups"][1] for r in rates])
    q, q_se = _slope(dts, br, br_se)
    frag = np.array([r["fragments"][0] for r in rates])
    frag_se = np.array([r["fragments"][1] for r in rates])
    frag_fit = _fit_power(dts, frag, frag_se) if len(dts) >= 4 else None
    q3, q3_se = _slope(dts[:3], br[:3], br_se[:3])

    # spread of one realization (pooled over the dt settings), cost of one run (c0 + c1/dt)
    def pooled(key):
        num = den = 0.0
        for s in dt_settings:
            rows = [relax(r, window) for r in results[s.name]]
            vals = np.array([row[0] if key == "alpha" else row[2] for row in rows])
            if vals.size > 1:
                num += ((vals - vals.mean()) ** 2).sum() / vals.mean() ** 2
                den += vals.size - 1
        return math.sqrt(num / den)

    spread = dict(alpha=pooled("alpha"), tau=pooled("tau"))
    coef = np.linalg.lstsq(np.stack([np.ones_like(dts), 1 / dts], 1), cpu, rcond=None)[0]

    def cost(dt):
        return float(coef[0] + coef[1] / dt)

    predicted = {}
    for X in accuracy.TARGETS:
        predicted[("alpha", "sqrt", X)] = _predicted(lambda d: c * math.sqrt(d) / a0,
                                                     spread["alpha"], cost, X)
        if power:
            predicted[("alpha", "power", X)] = _predicted(
                lambda d: power[2] * d ** power[3] / power[0], spread["alpha"], cost, X)
        predicted[("tau", "none", X)] = _predicted(lambda d: 0.0, spread["tau"], cost, X)

    cheapest = {}
    for X in accuracy.TARGETS:
        for w in accuracy.WHATS:
            for strict in (True, False):
                cheapest[(X, w, strict)] = accuracy.cheapest(
                    points, lambda p, w=w, strict=strict: _error(p, w, strict), X,
                    cost=estimate_cost)
    return dict(ref=ref, ref_runs=ref_runs, ref_scene=ref_scene, split_tv=split_tv,
                points=points, whole=whole, dt_settings=dt_settings, dts=dts, alpha=alpha,
                alpha_se=alpha_se, rates=rates, cpu=cpu, a0=(a0, a0_se), c=(c, c_se),
                power=power, frag_fit=frag_fit, breakup_slope=(q, q_se),
                breakup_slope_small=(q3, q3_se),
                spread=spread, cost=cost, predicted=predicted, cheapest=cheapest)


# ----------------------------------------------------------------------------------- main
def _series(stored: dict) -> dict:
    """A saved study with each run's series as arrays again."""
    for runs in stored.get("results", {}).values():
        for run in runs:
            run.update({k: np.asarray(run[k]) for k in SERIES if k in run})
    return stored


def load_runs(path) -> dict:
    """The study saved in particle_accuracy_runs.json: scene, plan, results, meta; {} where
    there is no file."""
    return _series(accuracy.load(path))


def _base(plan: Plan) -> Scene:
    return accuracy_scene().updated({"run.t_end": plan.t_end})


def can_reuse(out_dir, *, fast: bool = False) -> bool:
    """Whether out_dir holds the complete saved runs of this plan (`main(reuse=True)`)."""
    plan = FAST if fast else FULL
    return accuracy.reusable(accuracy.load(Path(out_dir) / SAVED), _base(plan), plan)


def main(out_dir=None, *, fast: bool = False, workers: int = 2, plan: Plan | None = None,
         reuse: bool = False):
    """Run the study and write particle_accuracy.{md,csv,png}, particle_accuracy_dt.png and
    particle_accuracy_runs.{csv,json} into out_dir (default reports/out/benchmarks/);
    returns the analysis. reuse: analyse the runs saved by an earlier call with the same
    plan instead of running them again."""
    plan = plan or (FAST if fast else FULL)
    out = Path(out_dir) if out_dir is not None else OUT
    out.mkdir(parents=True, exist_ok=True)
    base = _base(plan)
    saved = out / SAVED
    if reuse and saved.exists():
        stored = _series(accuracy.reused(saved, base, plan))
        results, meta = stored["results"], stored["meta"]
    else:
        start = time.perf_counter()
        load0 = os.getloadavg()[0]
        results = _execute(plan, base, workers)
        meta = dict(elapsed=time.perf_counter() - start, load0=load0,
                    load1=os.getloadavg()[0], workers=workers,
                    cpu=sum(r["cpu"] for runs in results.values() for r in runs),
                    threads=f"one Numba thread in each worker; {thread_settings()}")
        accuracy.save(saved, base, plan, complete=True, results=results, meta=meta)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ob.NotSteadyWarning)
        A = _analyse(plan, base, results)
    from reports.benchmarks.particle_accuracy_page import figures, page, write_csv

    pngs = figures(A, base, out)
    write_csv(A, results, base.run.window, out)
    text = page(A, plan, base, results, meta, pngs)
    write_text(out / "particle_accuracy.md", text)
    print(text, flush=True)
    A.update(page=out / "particle_accuracy.md", meta=meta)
    return A


def _cli(argv=None):
    parser = accuracy.options(
        "reports.benchmarks.particle_accuracy", __doc__, fast="a few-minute version",
        reuse="analyse the runs saved by the last call instead of rerunning")
    parser.add_argument("--workers", type=positive_int, default=2, metavar="N",
                        help="worker processes (default 2)")
    args = parser.parse_args(argv)
    from reports.benchmarks import configure

    configure(meanfield=False)
    main(args.out, fast=args.fast, workers=args.workers, reuse=args.reuse)


if __name__ == "__main__":
    _cli()
