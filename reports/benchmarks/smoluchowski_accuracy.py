"""Smoluchowski solver: error against run time over its accuracy knobs, and what each of its
skips saves (issue 6).

    python -m reports.benchmarks.smoluchowski_accuracy [--fast] [--scene NAME] [--out DIR]
                                                       [--reuse]

Scene: the particle accuracy scene (`reports.benchmarks.particle_accuracy.accuracy_scene`:
`quick` at N0 = 5000, same volume fraction) with its mean-field defaults (ghost kernel,
formation_crossing closure, sectional grid ratio 1.1 above size 32, max_size 1000, NDF
integrator, rtol 1e-8, atol 1e-14), so that the mean field's numerical error can be set
beside its distance from the particles; `--scene paper` runs the paper scene instead.

Reference: every size 1..max_size (the discrete grid) at rtol 1e-11, atol 1e-17, checked
against an independent integrator (diffrax Kvaerno5 at rtol 1e-10 on a sectional grid of
ratio 1.01, and the NDF on the same) and against the direct steady state.

Knobs, one at a time from the defaults: rtol (atol = 1e-6 rtol) from 1e-3 to 1e-10; atol at
rtol 1e-6; the sectional grid ratio 1.02 to 2; discrete_below 4 to 64; max_size 100 to 3000;
the discrete grid K = 100 to max_size; the solver (NDF, diffrax Kvaerno5 and KenCarp4); the
direct steady state (alpha_inf and the distribution only: it has no time course); and the
cheap corner, ratio x rtol x discrete_below.

Errors: |alpha - alpha_ref| / alpha_ref, the same for tau_inf, and the total variation
distance of the steady distributions summed into the shared radius bins
(`compare.analysis.observables.distribution_by_radius`, sectional pivots carrying their sections).
Cost: the median wall time of a full `smoluchowski_model.solve(scene)` call (model build
included) over repeats after a first call, which also compiles; the first call's time is
recorded too. Run as a program: one thread each for XLA, OpenBLAS, OpenMP, MKL and Numba
(`compare.base.threads`; the page states the settings it ran under).
"""

from __future__ import annotations

from compare.base.threads import pin_one_thread, thread_settings

# One thread each, where this module is the program (set before numpy and jax load);
# imported, it leaves the importing process's thread settings alone.
if __name__ == "__main__":
    pin_one_thread()

import math  # noqa: E402
import os  # noqa: E402
import statistics  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402
from dataclasses import dataclass  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

import smoluchowski_model as sm  # noqa: E402
from compare.analysis.agreement import total_variation  # noqa: E402
from compare.base import names as nm  # noqa: E402
from compare.base.io import write_text  # noqa: E402
from compare.base.options import positive_int  # noqa: E402
from compare.base.scene import Scene, load_scene  # noqa: E402
from compare.physics.crossings import check_correlation  # noqa: E402
from reports.benchmarks import accuracy  # noqa: E402
from smoluchowski_model.model import build_model  # noqa: E402

OUT = accuracy.OUT


@dataclass(frozen=True)
class SolveSetting(accuracy.Setting):
    """A setting and the call that measures it."""
    method: str = "solve"          # or "steady_state"


def tolerances(rtol: float) -> dict:
    """Scene changes for the solver tolerance rtol (atol = 1e-6 rtol)."""
    return {"meanfield.rtol": rtol, "meanfield.atol": 1e-6 * rtol}


def plan(base: Scene, *, fast: bool = False
         ) -> tuple[SolveSetting, list[SolveSetting], list[SolveSetting]]:
    """(reference, checks of the reference, settings) for the base scene."""
    M = base.meanfield.max_size
    ref = SolveSetting("reference", "reference",
                       {"meanfield.grid": "discrete", **tolerances(1e-11)})
    fine = {"meanfield.grid": "sectional", "meanfield.grid_ratio": 1.01,
            "meanfield.discrete_below": 64}
    checks = [SolveSetting("check: kvaerno5, ratio 1.01", "check",
                      {**fine, "meanfield.solver": "kvaerno5", **tolerances(1e-10)}),
              SolveSetting("check: ndf, ratio 1.01", "check", {**fine, **tolerances(1e-11)}),
              SolveSetting("check: steady_state, discrete", "check",
                      {"meanfield.grid": "discrete", **tolerances(1e-10)}, "steady_state")]
    rtols = (1e-2, 1e-3, 1e-4, 1e-5, 1e-6, 1e-7, 1e-8, 1e-9, 1e-10)
    ratios = (1.02, 1.05, 1.1, 1.2, 1.35, 1.5, 1.75, 2.0)
    belows = (1, 2, 4, 8, 16, 32, 64)
    sizes = tuple(s for s in (30, 50, 100, 200, 300, 500, 1000, 2000, 3000) if s <= 3 * M)
    Ks = tuple(k for k in (100, 200, 300, 500, 1000, 2000) if k <= M)
    corner = [(r, t, d) for r in (1.2, 1.5, 2.0) for t in (1e-3, 1e-4, 1e-6) for d in (4, 8, 16)]
    if fast:
        rtols, ratios, belows = (1e-4, 1e-6, 1e-8), (1.05, 1.1, 1.5), (8, 32)
        sizes, Ks = tuple(s for s in (200, M) if s <= M), (min(300, M),)
        corner = [(1.5, 1e-5, 8)]
    out = [SolveSetting(f"rtol={t:g}", "rtol", tolerances(t)) for t in rtols]
    out += [SolveSetting(f"atol={a:g}", "atol", {"meanfield.rtol": 1e-6, "meanfield.atol": a})
            for a in ((1e-6, 1e-9, 1e-12) if not fast else (1e-9,))]
    out += [SolveSetting(f"ratio={r:g}", "grid_ratio", {"meanfield.grid_ratio": r}) for r in ratios]
    out += [SolveSetting(f"discrete_below={d}", "discrete_below", {"meanfield.discrete_below": d})
            for d in belows]
    out += [SolveSetting(f"max_size={s}", "max_size", {"meanfield.max_size": s}) for s in sizes]
    out += [SolveSetting(f"discrete K={k}", "discrete",
                    {"meanfield.grid": "discrete", "meanfield.max_size": k}) for k in Ks]
    out += [SolveSetting(f"solver={s}", "solver", {"meanfield.solver": s})
            for s in (("kvaerno5", "kencarp4") if not fast else ("kvaerno5",))]
    out += [SolveSetting("steady_state", "steady_state", {}, "steady_state"),
            SolveSetting("steady_state, ratio=1.5", "steady_state",
                    {"meanfield.grid_ratio": 1.5}, "steady_state")]
    out += [SolveSetting(f"ratio={r:g}, rtol={t:g}, below={d}", "corner",
                    {"meanfield.grid_ratio": r, "meanfield.discrete_below": d, **tolerances(t)})
            for r, t, d in corner]
    return ref, checks, out


# ------------------------------------------------------------------------------ one setting
def _fresh():
    """Forget what an earlier call of the same scene left cached (the crossing spline), so
    that a timed call costs what a new scene of a sweep costs; compiled code is kept."""
    from smoluchowski_model import closures

    closures.clear_caches()


def _call(scene: Scene, method: str):
    _fresh()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        if method == "steady_state":
            return sm.steady_state(scene)
        return sm.solve(scene, snapshots=2)


def measure(setting: SolveSetting, base: Scene, *, repeats: int, budget_s: float = 20.0) -> dict:
    """Run one setting: first call, then up to `repeats` timed calls (fewer when one call
    takes longer than budget_s / repeats). Returns a JSON-able row."""
    scene = setting.scene(base)
    t0 = time.perf_counter()
    try:
        ds = _call(scene, setting.method)
    except sm.SolverError as exc:       # a setting that fails is a result too
        return dict(name=setting.name, knob=setting.knob, method=setting.method,
                    changes=setting.changes, first_s=time.perf_counter() - t0,
                    run_s=math.nan, repeats=0, alpha=math.nan, tau=math.nan, steady=False,
                    build_s=math.nan, K=-1, sizes=[1.0], counts=[0.0], mass_error=math.nan,
                    n_steps=-1,
                    n_lu=-1, load=os.getloadavg()[0], failed=str(exc))
    first = time.perf_counter() - t0
    n_rep = repeats if first * repeats <= 2 * budget_s else max(1, int(budget_s // first))
    times, builds = [], []
    for _ in range(n_rep):
        t0 = time.perf_counter()
        ds = _call(scene, setting.method)
        times.append(time.perf_counter() - t0)
        _fresh()
        t0 = time.perf_counter()
        build_model(scene, track_mean=setting.method == "solve")
        builds.append(time.perf_counter() - t0)
    a = ds.attrs
    steady = bool(a.get("steady", 1))
    return dict(name=setting.name, knob=setting.knob, method=setting.method,
                changes=setting.changes, first_s=first, run_s=statistics.median(times),
                build_s=statistics.median(builds), repeats=len(times), alpha=float(a["alpha_inf"]),
                tau=float(a["tau_inf"]) if setting.method == "solve" else float("nan"),
                steady=steady, K=int(ds.sizes[nm.SIZE]),
                sizes=ds[nm.SIZE].values.astype(float).tolist(),
                counts=ds[nm.STEADY_DISTRIBUTION].values.astype(float).tolist(),
                mass_error=float(a.get("mass_error", float("nan"))),
                n_steps=int(a.get("n_steps", -1)), n_lu=int(a.get("n_lu", -1)),
                load=os.getloadavg()[0])


# ----------------------------------------------------------------------------------- errors
def _dist(row, edges, base):
    return accuracy.by_radius(row["counts"], base, edges, sizes=row["sizes"])


def score(rows: list[dict], ref: dict, base: Scene) -> None:
    """Add e_alpha, e_tau, tv (and e_all, their largest) to every row, in place."""
    size_max = int(max(max(r["sizes"]) for r in rows + [ref]))
    edges = accuracy.radius_bins(base, size_max)
    d_ref = _dist(ref, edges, base)
    for r in rows:
        r["e_alpha"] = abs(r["alpha"] / ref["alpha"] - 1.0)
        r["e_tau"] = abs(r["tau"] / ref["tau"] - 1.0) if math.isfinite(r["tau"]) else math.nan
        r["tv"] = total_variation(_dist(r, edges, base), d_ref)
        r["e_all"] = max(r["e_alpha"], r["tv"], r["e_tau"]) if math.isfinite(r["e_tau"]) \
            else math.nan




# ------------------------------------------------------------------------------ mean-field skips
def skip_savings(base: Scene, repeats: int = 3) -> list[dict]:
    """What the solver's skips save on the base scene (each timed after a first call), and
    what each changes (`relative_change`, the largest relative change of what it reports in
    `change`)."""
    import jax

    from smoluchowski_model import closures as cl
    from smoluchowski_model.model import build_model
    from smoluchowski_model.ndf import LU_REUSE, ndf_solve

    def timed(fn):
        fn()
        ts = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            out = fn()
            ts.append(time.perf_counter() - t0)
        return statistics.median(ts), out

    rows = []
    t_solve, ds = timed(lambda: _call(base, "solve"))
    t_steady, ss = timed(lambda: _call(base, "steady_state"))
    change = abs(ss.attrs["alpha_inf"] / ds.attrs["alpha_inf"] - 1)
    rows.append(dict(skip="steady state solved directly instead of time-marched",
                     without_s=t_solve, with_s=t_steady, relative_change=change,
                     change=f"alpha_inf {change:.1e} relative"))
    disc = base.updated({"meanfield.grid": "discrete"})
    t_disc, dd = timed(lambda: _call(disc, "solve"))
    ea = abs(ds.attrs["alpha_inf"] / dd.attrs["alpha_inf"] - 1)
    et = abs(ds.attrs["tau_inf"] / dd.attrs["tau_inf"] - 1)
    rows.append(dict(skip=f"sectional grid ({ds.sizes[nm.SIZE]} pivots) instead of every size "
                          f"(K = {dd.sizes[nm.SIZE]})", without_s=t_disc, with_s=t_solve,
                     relative_change=max(ea, et),
                     change=f"alpha_inf {ea:.1e}, tau_inf {et:.1e} relative"))
    # LU reuse: the same NDF run, refactorising whenever the step or order changes
    T = float(ds.attrs["steady_time"])
    mf = base.meanfield
    K = min(300, base.meanfield.max_size)
    grids = [("sectional", base), (f"discrete K = {K}",
                                   base.updated({"meanfield.grid": "discrete",
                                                 "meanfield.max_size": K}))]
    for label, sc in grids:
        model = build_model(sc, track_mean=False)
        y0 = np.concatenate([model.n0, [0.0]])
        res = {}
        for reuse in (1.0, LU_REUSE):
            def once(reuse=reuse, model=model, y0=y0):
                r = ndf_solve(model.system, y0, [T], rtol=mf.rtol, atol=mf.atol,
                              lu_reuse=reuse)
                jax.block_until_ready(r.y)
                return r
            res[reuse] = timed(once)
        (t_no, r_no), (t_yes, r_yes) = res[1.0], res[LU_REUSE]
        n_no, n_yes = np.asarray(r_no.y)[:-1], np.asarray(r_yes.y)[:-1]
        a_no, a_yes = (float(model.grid.x @ n / n.sum()) for n in (n_no, n_yes))
        change = abs(a_yes / a_no - 1)
        rows.append(dict(
            skip=f"LU factors reused within a factor {LU_REUSE:g} of their c, {label} "
                 f"({int(r_yes.stats['n_lu'])} factorisations and {int(r_yes.stats['n_rhs'])} "
                 f"rhs calls instead of {int(r_no.stats['n_lu'])} and "
                 f"{int(r_no.stats['n_rhs'])}; integration to t = {T:.0f} only)",
            without_s=t_no, with_s=t_yes, relative_change=change,
            change=f"<a>(T) {change:.1e} relative (rtol {mf.rtol:g})"))
    model = build_model(base, track_mean=False)
    # crossing closure: the flow's spline table of log P (`closures.crossing_rates`) instead
    # of every threshold exactly
    if "crossing" in mf.closure:
        from compare.physics import aggregates as agg_laws
        from compare.physics import shear as shear_laws

        law = shear_laws.shear_law(base)
        laws = agg_laws.AggregateLaws.from_scene(base)
        x = model.grid.x
        s_crit = laws.critical_shear_on(x)
        dt = base.run.dt
        rho = check_correlation(dt, base.flow.tau_f)

        def spline():
            cl.clear_caches()
            return cl.crossing_rates(s_crit, dt, rho, law=law, scene=base)

        t_spline, P_s = timed(spline)
        t_exact, P_e = timed(lambda: cl.crossing_rates(s_crit, dt, rho, law=law))
        m = P_e > 1e-300
        change = float(np.max(np.abs(P_s[m] / P_e[m] - 1)))
        rows.append(dict(skip=f"crossing rates from the flow's spline table "
                              f"({int(np.isfinite(s_crit).sum())} thresholds)",
                         without_s=t_exact, with_s=t_spline, relative_change=change,
                         change=f"rates {change:.1e} relative"))
    for r in rows:
        r["saving"] = r["without_s"] / r["with_s"]
    return rows


# ------------------------------------------------------------------------------------ main
def base_scene(name) -> Scene:
    """'accuracy' (the particle accuracy scene), a scene name, or a Scene."""
    if isinstance(name, Scene):
        return name
    if name == "accuracy":
        from reports.benchmarks.particle_plan import accuracy_scene

        return accuracy_scene()
    return load_scene(name)


def can_reuse(out_dir, *, fast: bool = False, repeats: int = 3) -> bool:
    """Whether out_dir holds the complete saved study of the accuracy scene with this plan
    (`main(reuse=True)`)."""
    stored = accuracy.load(Path(out_dir) / "smoluchowski_accuracy.json")
    return accuracy.reusable(stored, base_scene("accuracy"), dict(fast=fast, repeats=repeats))


def main(out_dir=None, *, fast: bool = False, scene: str = "accuracy", reuse: bool = False,
         repeats: int = 3, progress: bool = True) -> dict:
    """Run the study (resuming from the rows saved by an interrupted call of the same plan)
    and write smoluchowski_accuracy{_<scene>}.{md,csv,png,json} into out_dir."""
    out = Path(out_dir) if out_dir is not None else OUT
    out.mkdir(parents=True, exist_ok=True)
    base = base_scene(scene)
    label = scene.name if isinstance(scene, Scene) else scene
    stem = "smoluchowski_accuracy" + ("" if label == "accuracy" else f"_{label}")
    saved = out / f"{stem}.json"
    ref_s, check_s, settings = plan(base, fast=fast)
    key = dict(fast=fast, repeats=repeats)
    stored = accuracy.reused(saved, base, key) if reuse else accuracy.load(saved)
    todo = [ref_s, *check_s, *settings]
    wanted = {s.name: (s.changes, s.method) for s in todo}
    # rows of an interrupted call of the same study are kept where their setting is the same
    same = accuracy.same_study(stored, base, key)
    done = {r["name"]: r for r in stored.get("all", [])
            if same and wanted.get(r["name"]) == (r["changes"], r["method"])}
    start, load0 = time.perf_counter(), os.getloadavg()[0]
    for i, s in enumerate(todo):
        if s.name in done:
            continue
        if progress:
            print(f"[{i + 1}/{len(todo)}] {s.name} ...", end="", flush=True)
        done[s.name] = measure(s, base, repeats=1 if s.knob in ("reference", "check")
                               else repeats)
        if progress:
            r = done[s.name]
            print(f" {r['run_s']:.3f} s (first {r['first_s']:.1f} s), alpha {r['alpha']:.8g}, "
                  f"tau {r['tau']:.8g}", flush=True)
        accuracy.save(saved, base, key, all=list(done.values()), complete=False)
    ref = done[ref_s.name]
    checks = [done[s.name] for s in check_s]
    rows = [done[s.name] for s in settings]
    score(checks + rows, ref, base)
    skips = stored.get("skips") if reuse else None
    if skips is None:
        if progress:
            print("skip savings ...", flush=True)
        skips = skip_savings(base)
    meta = stored.get("meta") if reuse else None
    if meta is None:
        from smoluchowski_model.version import version

        meta = dict(elapsed=time.perf_counter() - start, load0=load0, load1=os.getloadavg()[0],
                    fast=fast, scene_arg=label, version=version(), threads=thread_settings())
    result = accuracy.save(saved, base, key, all=list(done.values()), complete=True,
                           skips=skips, meta=meta, scene_name=base.name, reference=ref,
                           checks=checks, rows=rows)
    from reports.benchmarks.smoluchowski_accuracy_page import figure, page, write_csv

    png = figure(rows, base, out)
    if stem != "smoluchowski_accuracy":
        png = png.rename(out / f"{stem}.png")
    write_csv([ref, *checks, *rows], out / f"{stem}.csv")
    text = page(result, png)
    write_text(out / f"{stem}.md", text)
    if progress:
        print(text, flush=True)
    result.update(page=out / f"{stem}.md", png=png)
    return result


def _cli(argv=None):
    p = accuracy.options("reports.benchmarks.smoluchowski_accuracy", __doc__,
                         fast="a few settings per knob (~2 min)",
                         reuse="rewrite the page from the saved study instead of rerunning it")
    p.add_argument("--scene", default="accuracy",
                   help="'accuracy' (default: the particle accuracy scene) or a scene name")
    p.add_argument("--repeats", type=positive_int, default=3, metavar="N",
                   help="timed calls per setting (default 3)")
    a = p.parse_args(argv)
    from reports.benchmarks import configure

    configure()
    main(a.out, fast=a.fast, scene=a.scene, reuse=a.reuse, repeats=a.repeats)


if __name__ == "__main__":
    _cli()
