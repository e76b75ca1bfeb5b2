"""Benchmark of the Smoluchowski solver against scipy's BDF with an analytic Jacobian.

    python -m reports.benchmarks.smoluchowski [--fast] [--out DIR]

Part 1, `integrate()` on dense discrete grids against scipy `solve_ivp(method="BDF")` with
the analytic Jacobian and a vectorised NumPy right-hand side (np.convolve gain, dense
fragmentation product), on two cases of constant aggregation K_ij = 1 from n_k(0) =
delta_k1 (M = 1) with uniform binary break-up (fragments uniform on 1..k-1, daughters
2 / (k - 1)) at rate lam (k - 1), to t = 20 at rtol = 1e-8:
  (a) slow break-up, lam = 1e-3, atol = 1e-12: at t = 20 the mean size is 10.3, half way
      to the detailed-balance steady state (22.9); sizes beyond 300 hold 2e-12 of the mass,
      so the larger grids cost more without changing the answer (as in practice, where a
      grid is sized for the worst case);
  (b) fast break-up, lam = 0.25, atol = 1e-14: break-up rates up to 0.25 (K - 1), the
      stiff case (the Newton matrices are dominated by the dense fragmentation operator).
  The error is the largest relative error over sizes with n > 1e-10 against a reference at
  rtol = 1e-12 (our integrator; checked against scipy Radau at rtol = 1e-12 for K = 300).
Part 1b, factor reuse: the integrator (`ndf.ndf_solve`) with lu_reuse 1, 1.5, 2 and 3
  and with float64 factors (lu_reuse 1.5), on both cases at K = 1000, on the `paper`
  scene's sectional grid (to its steady time) and on the stiffest stress case (shear kernel
  spanning 1e14; both below 128 equations, so float64 factors throughout), against scipy
  in the same run where there is a scipy version, with the mass in negative concentrations.
Part 2, the `paper` scene (kernel shear, closure formation): time to alpha_inf and tau_inf
  within 1 % of a converged reference (sectional grid, ratio 1.02, rtol 1e-10), for the
  sectional grid, the discrete grid, the direct steady state, and scipy BDF on the same
  discrete equations (K = 2000: sizes beyond 2000 hold 1e-8 of the steady mass; K = 1000
  loses mass steadily and reaches no steady state).

Both sides run on one thread: the module pins XLA, OpenBLAS, OpenMP and Numba to one
thread and the process to one core before numpy and jax are loaded (run from a process
that loaded them already, it runs itself again in a fresh one), and says so in its first
line. Times are CPU seconds (process time), medians of repeats after a first (compiling)
call, our runs and scipy's interleaved; ratios are taken within the same run. The
machine's load average is printed before and after: on a shared 2-core machine the
absolute numbers move by factors of 2 to 4 with the neighbours' load, the ratios much
less.
"""

from __future__ import annotations

import os
import sys

from compare.base import threads as pins  # noqa: E402
from compare.base.options import Parser, add_fast, add_out  # noqa: E402

# One thread each for XLA, OpenBLAS, OpenMP, MKL and Numba, so the comparison is like for
# like and stable on a shared machine: the variables, and one core for the process (XLA's
# thread pool has a thread per core it may use, whatever XLA_FLAGS says: compare.base.threads).
# Effective only before numpy and jax are loaded: `main` runs the module again in a fresh
# process where that is not so. Pinned only where this module is the program: imported (by
# the tests, by another benchmark), it must not change the settings of the importer.
_LOADED_BEFORE = [m for m in ("numpy", "jax", "scipy") if m in sys.modules]
_UNPINNED = [k for k, v in pins.ONE_THREAD.items() if os.environ.get(k) != v]
if __name__ == "__main__":
    PINNED = not (_LOADED_BEFORE and _UNPINNED)   # one thread each, for sure
    os.environ.update(pins.ONE_THREAD)
    pins.pin_one_core()
else:
    PINNED = not _UNPINNED

import json  # noqa: E402
import statistics  # noqa: E402
import subprocess  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402
from pathlib import Path  # noqa: E402

import jax  # noqa: E402
import numpy as np  # noqa: E402
from scipy.integrate import solve_ivp  # noqa: E402

import smoluchowski_model as sm  # noqa: E402
from compare.base.io import write_text  # noqa: E402
from compare.base.scene import load_scene  # noqa: E402
from compare.physics import fragments  # noqa: E402
from smoluchowski_model.model import build_model  # noqa: E402

T_END = 20.0
RTOL = 1e-8
CASES = {
    "a": dict(lam=1e-3, atol=1e-12, label="slow break-up, rate 1e-3 (k - 1), atol 1e-12"),
    "b": dict(lam=0.25, atol=1e-14, label="fast break-up, rate 0.25 (k - 1), atol 1e-14"),
}
REUSE = (1.0, 1.5, 2.0, 3.0)


def thread_line() -> str:
    state = ("set before numpy and jax were loaded: one thread each" if PINNED else
             f"NOT effective: {', '.join(_LOADED_BEFORE)} loaded before "
             f"{', '.join(_UNPINNED)} were set")
    return f"threads: {pins.thread_settings()}, {pins.affinity()} ({state})"


def interleaved(fns: dict, repeats: int, warm: bool = True) -> dict:
    """{name: (median CPU seconds, last result)} of the callables, run in turn `repeats`
    times (after one call each that is not timed, where warm: compilation, caches)."""
    for fn in fns.values() if warm else ():
        fn()
    times = {k: [] for k in fns}
    out = {}
    for _ in range(repeats):
        for k, fn in fns.items():
            t0 = time.process_time()
            out[k] = fn()
            times[k].append(time.process_time() - t0)
    return {k: (statistics.median(times[k]), out[k]) for k in fns}


def _timed(fn, repeats):
    """(median CPU seconds, last result) of `repeats` calls."""
    timed = interleaved({"fn": fn}, repeats, warm=False)
    return timed["fn"]


def max_rel_error(n, ref):
    """The largest relative error of n against ref where ref is above 1e-10."""
    big = ref > 1e-10
    return float(np.max(np.abs(n[big] - ref[big]) / ref[big]))


# ------------------------------------------------------------------ part 1: integrate()
def fragmentation_problem(K, lam):
    """(n0, rate, daughters) of a benchmark case on K sizes."""
    x = np.arange(1, K + 1, dtype=float)
    n0 = np.zeros(K)
    n0[0] = 1.0
    return n0, lam * (x - 1.0), fragments.daughter_matrix(K, "uniform")


def scipy_constant_problem(K, lam):
    """rhs and analytic Jacobian in NumPy (np.convolve gain, dense fragmentation)."""
    _, rate, B = fragmentation_problem(K, lam)
    F = B * rate[None, :] - np.diag(rate)
    idx = np.arange(K)
    diff = idx[:, None] - idx[None, :] - 1
    below = diff >= 0
    gather = np.clip(diff, 0, None)

    def rhs(t, n):
        out = -n * n.sum() + F @ n
        out[1:] += 0.5 * np.convolve(n, n)[: K - 1]
        return out

    def jac(t, n):
        G = np.where(below, n[gather], 0.0)
        return G - n.sum() * np.eye(K) - n[:, None] + F

    return rhs, jac


def _repeats(K):
    return 5 if K <= 300 else 3 if K <= 1000 else 1


def bench_integrate(case, Ks, repeats=None):
    lam, atol = CASES[case]["lam"], CASES[case]["atol"]
    rows = []
    for K in Ks:
        n0, rate, B = fragmentation_problem(K, lam)
        kernel = sm.ConstantKernel(1.0)

        def ours(rtol=RTOL, atol=atol, n0=n0, kernel=kernel, rate=rate, B=B):
            return sm.integrate(n0, kernel, rate=rate, daughters=B, t_eval=[T_END],
                                rtol=rtol, atol=atol)

        rhs, jac = scipy_constant_problem(K, lam)

        def scipy_bdf(rhs=rhs, jac=jac, n0=n0, atol=atol):
            return solve_ivp(rhs, (0.0, T_END), n0, method="BDF", jac=jac, rtol=RTOL,
                             atol=atol, t_eval=[T_END])

        t0 = time.process_time()
        ours()
        first = time.process_time() - t0
        timed = interleaved({"ours": ours, "scipy": scipy_bdf}, repeats or _repeats(K))
        (run, ds), (sp_time, sol) = timed["ours"], timed["scipy"]
        with warnings.catch_warnings():
            # at atol = 1e-20 the 2e-12 of the mass that passes K = 300 in case (a) is flagged
            warnings.simplefilter("ignore", RuntimeWarning)
            ref = ours(1e-12, 1e-20).concentration.values[0]
        check = None
        if K <= 300:
            radau = solve_ivp(rhs, (0.0, T_END), n0, method="Radau", jac=jac, rtol=1e-12,
                              atol=1e-20, t_eval=[T_END]).y[:, -1]
            check = max_rel_error(ref, radau)
        rows.append(dict(
            case=case, K=K, compile_s=max(first - run, 0.0), run_s=run, scipy_s=sp_time,
            speedup=sp_time / run, error=max_rel_error(ds.concentration.values[0], ref),
            scipy_error=max_rel_error(sol.y[:, -1], ref), steps=ds.attrs["n_steps"],
            rhs=ds.attrs["n_rhs"], lu=ds.attrs["n_lu"], lu_f64=ds.attrs.get("n_lu_f64", -1),
            jac=ds.attrs["n_jac"],
            scipy_nfev=int(sol.nfev), scipy_nlu=int(sol.nlu), scipy_njev=int(sol.njev),
            reference_vs_radau=check, mass_error=ds.attrs["mass_error"],
            load=os.getloadavg()[0]))
        print(_row_text(rows[-1]), flush=True)
    return rows


def _row_text(r):
    return (f"({r['case']}) K={r['K']:5d}  compile {r['compile_s']:6.2f} s  run "
            f"{r['run_s']:7.3f} s  scipy BDF {r['scipy_s']:7.3f} s  speed-up "
            f"{r['speedup']:5.2f}x  error {r['error']:.1e} (scipy {r['scipy_error']:.1e})  "
            f"LU {r['lu']} (scipy {r['scipy_nlu']})  rhs {r['rhs']} (scipy {r['scipy_nfev']})"
            f"  mass error {r['mass_error']:.1e}  load {r['load']:.1f}")


# ------------------------------------------------------------------ part 1b: factor reuse
def reuse_problems():
    """name -> (system, y0, output times, rtol, atol, scipy's (rhs, jac, n0) or None, x):
    both cases at K = 1000, the paper scene's sectional grid to its steady time, and the
    stiffest stress case (shear kernel spanning 1e14 on a sectional grid,
    tests/stress/test_smoluchowski_stress.py), where the Jacobian must be refreshed."""
    from smoluchowski_model.closures import daughters_on_grid, fragmentation_operator
    from smoluchowski_model.grid import discrete_grid, sectional_grid
    from smoluchowski_model.kernels import kernel_parts
    from smoluchowski_model.operators import build_system

    out = {}
    K = 1000
    for case, c in CASES.items():
        n0, rate, B = fragmentation_problem(K, c["lam"])
        grid = discrete_grid(K)
        system = build_system(grid, kernel_parts(sm.ConstantKernel(1.0), grid.x),
                              fragmentation=fragmentation_operator(rate, B))
        rhs, jac = scipy_constant_problem(K, c["lam"])
        out[f"({case}) K = {K}"] = (system, np.concatenate([n0, [0.0]]), [T_END], RTOL,
                                    c["atol"], (rhs, jac, n0), grid.x)
    sc = paper_scenes()["sectional"]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        T = float(sm.solve(sc, snapshots=2).attrs["steady_time"])
    model = build_model(sc, track_mean=False)
    mf = sc.meanfield
    out[f"paper, sectional ({model.grid.K} pivots)"] = (
        model.system, np.concatenate([model.n0, [0.0]]), [T], mf.rtol, mf.atol, None,
        model.grid.x)
    g = sectional_grid(max_size=10**7, ratio=1.2, discrete_below=16)
    r = g.x ** (1.0 / 1.5)
    kmat = (r[:, None] + r[None, :]) ** 3
    F = fragmentation_operator(1e-9 * (g.x - 1.0) ** 3,
                               daughters_on_grid(g, {"rule": "large_scale"}))
    n0 = np.zeros(g.K)
    n0[0] = 1.0
    out[f"stress, kernel span 1e14 ({g.K} pivots)"] = (
        build_system(g, kernel_parts(kmat, g.x), fragmentation=F),
        np.concatenate([n0, [0.0]]), [0.01, 0.03, 0.05, 0.1, 0.3, 1.0], 1e-8, 1e-14, None,
        g.x)
    return out


def bench_reuse(repeats=3):
    from smoluchowski_model.ndf import ndf_solve

    rows = []
    for name, (system, y0, t_out, rtol, atol, sp, x) in reuse_problems().items():
        settings = {f"lu_reuse {r:g}": dict(lu_reuse=r) for r in REUSE}
        settings["lu_reuse 1.5, float64 factors"] = dict(lu_reuse=1.5, mixed=False)

        def runner(kw, system=system, y0=y0, t_out=t_out, rtol=rtol, atol=atol):
            def once():
                r = ndf_solve(system, y0, t_out, rtol=rtol, atol=atol, **kw)
                jax.block_until_ready(r.ys)
                return r
            return once

        fns = {k: runner(kw) for k, kw in settings.items()}
        if sp is not None:
            rhs, jac, n0 = sp
            T = t_out[-1]
            fns["scipy"] = lambda rhs=rhs, jac=jac, n0=n0, T=T, rtol=rtol, atol=atol: (
                solve_ivp(rhs, (0.0, T), n0, method="BDF", jac=jac, rtol=rtol, atol=atol,
                          t_eval=[T]))
        timed = interleaved(fns, repeats)
        sp_time = timed["scipy"][0] if sp is not None else None
        base = timed["lu_reuse 1"][0]
        for k in settings:
            t, r = timed[k]
            st = {q: int(v) for q, v in r.stats.items()}
            # mass in negative concentrations over the outputs (integrate() flags > 1e-4)
            ys = np.asarray(r.ys)[:, : x.size]
            negative = float(np.max(-(np.minimum(ys, 0.0) @ x)) / (x @ y0[: x.size]))
            rows.append(dict(problem=name, setting=k, run_s=t, vs_reuse_1=base / t,
                             vs_scipy=None if sp_time is None else sp_time / t,
                             scipy_s=sp_time, negative_mass=negative, **st))
            vs = "" if sp_time is None else f"  {sp_time / t:5.2f}x scipy"
            print(f"{name:34s} {k:30s} {t:7.3f} s  {base / t:5.2f}x lu_reuse 1{vs}  LU "
                  f"{st['n_lu']}  rhs {st['n_rhs']}  jac {st['n_jac']}  steps "
                  f"{st['n_steps']}  negative mass {negative:.1e}", flush=True)
    return rows


# ------------------------------------------------------------------ part 2: paper scene
def paper_scenes():
    """The paper scene with kernel shear and closure formation (F1), pinned so the figures
    do not move when the scene's defaults do."""
    base = load_scene("paper").updated({"meanfield.kernel": "shear",
                                        "meanfield.closure": "formation"})
    return {
        "reference": base.updated({"meanfield.grid": "sectional", "meanfield.grid_ratio": 1.02,
                                   "meanfield.discrete_below": 64,
                                   "meanfield.max_size": 8000, "meanfield.rtol": 1e-10}),
        "sectional": base.updated({"meanfield.grid": "sectional"}),
        "discrete": base.updated({"meanfield.grid": "discrete", "meanfield.max_size": 2000}),
    }


def scipy_model_problem(model):
    """NumPy rhs/Jacobian of a discrete-grid model (shear kernel, F1 formation map):
    state [n, mass lost, q = int <a> dt], as the JAX model's."""
    grid = model.grid
    K = grid.K
    x = grid.x
    kern = model.kernel
    Kmat = kern.matrix
    Kout = np.where(x[:, None] + x[None, :] > x[-1], Kmat, 0.0)
    a = np.stack([f[0] for f in kern.factors])
    b = np.stack([f[1] for f in kern.factors])
    Phi = model.closure.maps.get(kern.parts[0][0])
    F = model.closure.operator
    idx = np.arange(K)
    diff = idx[:, None] - idx[None, :] - 1
    below = diff >= 0
    gather = np.clip(diff, 0, None)

    def rhs(t, y):
        n = y[:K]
        g = np.zeros(K)
        for ar, br in zip(a, b):
            g[1:] += 0.5 * np.convolve(ar * n, br * n)[: K - 1]
        dn = (g if Phi is None else Phi @ g) - n * (Kmat @ n)
        if F is not None:
            dn = dn + F @ n
        N = n.sum()
        return np.concatenate([dn, [np.dot(x * n, Kout @ n), np.dot(x, n) / N]])

    def jac(t, y):
        n = y[:K]
        P = Kmat * n[None, :]
        G = np.where(below, P[idx[None, :], gather], 0.0)
        Jn = (G if Phi is None else Phi @ G) - np.diag(Kmat @ n) - n[:, None] * Kmat
        if F is not None:
            Jn = Jn + F
        J = np.zeros((K + 2, K + 2))
        J[:K, :K] = Jn
        J[K, :K] = x * (Kout @ n) + (x * n) @ Kout
        N = n.sum()
        J[K + 1, :K] = (x * N - np.dot(x, n)) / N**2
        return J

    return rhs, jac


def bench_paper(repeats=3, with_discrete=True):
    scenes = paper_scenes()
    rows = {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        t0 = time.process_time()
        ref = sm.solve(scenes["reference"], snapshots=2)
        ref_time = time.process_time() - t0
        alpha_ref, tau_ref = ref.attrs["alpha_inf"], ref.attrs["tau_inf"]
        print(f"reference: alpha_inf {alpha_ref:.6f}  tau_inf {tau_ref:.4f}  "
              f"(sectional ratio 1.02, K = {ref.attrs['n_pivots']}, {ref_time:.1f} s)",
              flush=True)

        def record(name, run, first, alpha, tau, extra=None):
            r = dict(name=name, compile_s=None if first is None else first - run, run_s=run,
                     alpha=alpha, tau=tau, alpha_error=abs(alpha / alpha_ref - 1.0),
                     tau_error=None if tau is None else abs(tau / tau_ref - 1.0), **(extra or {}))
            rows[name] = r
            tau_txt = "" if tau is None else f"tau {tau:.2f} ({r['tau_error']:.1e})"
            print(f"{name:28s} run {run:8.3f} s  alpha {alpha:.4f} ({r['alpha_error']:.1e})  "
                  f"{tau_txt}", flush=True)

        sc = scenes["sectional"]
        t0 = time.process_time()
        sm.solve(sc, snapshots=2)
        first = time.process_time() - t0
        run, ds = _timed(lambda: sm.solve(sc, snapshots=2), repeats)
        record(f"solve, sectional (K={ds.attrs['n_pivots']})", run, first, ds.attrs["alpha_inf"],
               ds.attrs["tau_inf"], dict(mass_error=ds.attrs["mass_error"]))

        t0 = time.process_time()
        sm.steady_state(sc)
        first = time.process_time() - t0
        run, ss = _timed(lambda: sm.steady_state(sc), repeats)
        model_time, _ = _timed(lambda: build_model(sc, track_mean=False), repeats)
        record("steady_state, sectional", run, first, ss.attrs["alpha_inf"], None,
               dict(model_build_s=model_time))

        if with_discrete:
            # the discrete grid leaks a little mass at K = 2000 (1e-8 of it lies beyond), so
            # it never meets the rtol-level steady test: stop both discrete runs at the
            # reference's steady time and take <a> and Eq. 24 there
            T = float(ref.attrs["steady_time"])
            sd = scenes["discrete"].updated({"run.t_end": T, "run.output_interval": T / 100})
            t0 = time.process_time()
            dd = sm.solve(sd, snapshots=2, steady_limit=T)
            record("solve, discrete (K=2000)", time.process_time() - t0, None,
                   dd.attrs["final_mean_size"], dd.attrs["final_tau"],
                   dict(mass_error=dd.attrs["mass_error"], note="includes compilation"))
            model = build_model(sd)
            rhs, jac = scipy_model_problem(model)
            y0 = np.concatenate([model.n0, [0.0, 0.0]])
            t0 = time.process_time()
            sol = solve_ivp(rhs, (0.0, T), y0, method="BDF", jac=jac, rtol=sd.meanfield.rtol,
                            atol=sd.meanfield.atol, t_eval=[T])
            sp = time.process_time() - t0
            y = sol.y[:, -1]
            K = model.grid.K
            alpha = float(np.dot(model.grid.x, y[:K]) / y[:K].sum())
            tau = T - y[K + 1] / alpha
            record("scipy BDF, discrete (K=2000)", sp, None, alpha, tau,
                   dict(scipy_nlu=int(sol.nlu), scipy_njev=int(sol.njev)))
    return dict(alpha_ref=alpha_ref, tau_ref=tau_ref, rows=rows)


def markdown(integ, reuse, paper) -> str:
    lines = ["| case | K | compile (s) | run (s) | scipy BDF (s) | speed-up | max rel. error | "
             "scipy error | LU (ours / scipy) | rhs (ours / scipy) |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for r in integ:
        lines.append(f"| ({r['case']}) | {r['K']} | {r['compile_s']:.2f} | {r['run_s']:.3f} | "
                     f"{r['scipy_s']:.3f} | {r['speedup']:.2f}x | {r['error']:.1e} | "
                     f"{r['scipy_error']:.1e} | {r['lu']} / {r['scipy_nlu']} | "
                     f"{r['rhs']} / {r['scipy_nfev']} |")
    if reuse:
        lines += ["", "| problem | setting | run (s) | vs lu_reuse 1 | vs scipy | LU | rhs | "
                      "Jacobians | steps | negative mass |",
                  "|---|---|---|---|---|---|---|---|---|---|"]
        for r in reuse:
            vs = "-" if r["vs_scipy"] is None else f"{r['vs_scipy']:.2f}x"
            lines.append(f"| {r['problem']} | {r['setting']} | {r['run_s']:.3f} | "
                         f"{r['vs_reuse_1']:.2f}x | {vs} | {r['n_lu']} | {r['n_rhs']} | "
                         f"{r['n_jac']} | {r['n_steps']} | {r['negative_mass']:.1e} |")
    if paper:
        lines += ["", f"paper scene, reference alpha_inf = {paper['alpha_ref']:.5f}, "
                      f"tau_inf = {paper['tau_ref']:.3f}", "",
                  "| method | run (s) | alpha_inf (rel. error) | tau_inf (rel. error) |",
                  "|---|---|---|---|"]
        for r in paper["rows"].values():
            tau = "-" if r["tau"] is None else f"{r['tau']:.2f} ({r['tau_error']:.1e})"
            lines.append(f"| {r['name']} | {r['run_s']:.3f} | {r['alpha']:.4f} "
                         f"({r['alpha_error']:.1e}) | {tau} |")
    return "\n".join(lines)


def _rerun_pinned(out_dir, fast):
    """Run the benchmark in a fresh process with one thread each (this one loaded numpy or
    jax before the settings could take effect)."""
    cmd = [sys.executable, "-m", "reports.benchmarks.smoluchowski"]
    cmd += ["--fast"] if fast else []
    cmd += [] if out_dir is None else ["--out", str(out_dir)]
    print(f"{thread_line()}\nrunning again in a fresh process: {' '.join(cmd[1:])}",
          flush=True)
    subprocess.run(cmd, check=True, env=pins.one_thread_env())


def main(out_dir=None, *, fast=False):
    """Run the benchmark; print (and write to out_dir, if given) a Markdown table."""
    if not PINNED:
        return _rerun_pinned(out_dir, fast)
    load = os.getloadavg()
    print(f"jax {jax.__version__}, backend {jax.default_backend()}, {os.cpu_count()} cores, "
          f"load average {load[0]:.2f} / {load[1]:.2f} / {load[2]:.2f} (1 / 5 / 15 min)",
          flush=True)
    print(thread_line(), flush=True)
    Ks = (300,) if fast else (300, 1000, 3000)
    integ = bench_integrate("a", Ks) + bench_integrate("b", Ks)
    reuse = [] if fast else bench_reuse()
    paper = bench_paper(repeats=1 if fast else 3, with_discrete=not fast)
    end_load = os.getloadavg()
    print(f"load average at the end {end_load[0]:.2f} / {end_load[1]:.2f} / "
          f"{end_load[2]:.2f}", flush=True)
    text = markdown(integ, reuse, paper)
    print(text)
    if out_dir is not None:
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        write_text(out / "smoluchowski.md", text + "\n")
        write_text(out / "smoluchowski.json", json.dumps(
            dict(integrate=integ, reuse=reuse, paper=paper, load=load, end_load=end_load,
                 threads=thread_line()), indent=1, default=float))
    return dict(integrate=integ, reuse=reuse, paper=paper)


if __name__ == "__main__":
    p = Parser(prog="python -m reports.benchmarks.smoluchowski",
               description=__doc__.splitlines()[0])
    add_fast(p, "K = 300 and the sectional runs only (no factor-reuse study)")
    add_out(p, "folder for smoluchowski.md and .json (default: print only)")
    a = p.parse_args()
    from reports.benchmarks import configure

    configure()
    main(a.out, fast=a.fast)
