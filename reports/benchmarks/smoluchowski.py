"""Benchmark of the Smoluchowski solver against scipy's BDF with an analytic Jacobian.

    python -m reports.benchmarks.smoluchowski [--quick]

Part 1, `integrate()` (discrete grid) on constant aggregation plus uniform binary
fragmentation to t = 20, at K = 300, 1000 and 3000:
  K_ij = 1, n_k(0) = delta_k1 (M = 1), break-up of size k at rate lam (k - 1), lam = 1e-3,
  fragments uniform on 1..k-1 (daughters 2 / (k - 1)); rtol = 1e-8, atol = 1e-12.
  At t = 20 the mean size is 10.3, half way from 1 to the detailed-balance steady state
  (n_k = A z^k, mean 22.9), so both processes matter; sizes beyond 300 hold 2e-12 of the
  mass, so the larger grids cost more without changing the answer (as in practice, where a
  grid is sized for the worst case). The error is the largest relative error over sizes
  with n > 1e-10 against a reference at rtol = 1e-12 (our integrator, checked against
  scipy Radau at rtol = 1e-12 for K = 300).
Part 2, the `paper` scene (kernel shear, closure formation): time to alpha_inf and tau_inf
  within 1 % of a converged reference (sectional grid, ratio 1.02, rtol 1e-10), for the
  sectional grid, the discrete grid, the direct steady state, and scipy BDF on the same
  discrete equations (K = 2000: sizes beyond 2000 hold 1e-8 of the steady mass; K = 1000
  loses mass steadily and reaches no steady state).

Times are medians of repeats after a first (compiling) call; ratios are taken within the
same run. The machine's load is printed: on a shared 2-core machine the absolute numbers
move by factors of 2 to 4 with the neighbours' load.
"""

from __future__ import annotations

import os

# One thread each for XLA and OpenBLAS, so the comparison is like for like and stable on a
# shared machine; effective only when this module is the first to load jax and numpy.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false "
                                   "intra_op_parallelism_threads=1")

import argparse  # noqa: E402
import json  # noqa: E402
import statistics  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402
from pathlib import Path  # noqa: E402

import jax  # noqa: E402
import numpy as np  # noqa: E402
from scipy.integrate import solve_ivp  # noqa: E402

import smoluchowski_model as sm  # noqa: E402
from compare.physics import fragments  # noqa: E402
from compare.scene import load_scene  # noqa: E402
from smoluchowski_model.model import build_model  # noqa: E402

LAM = 1e-3
T_END = 20.0
RTOL, ATOL = 1e-8, 1e-12


# ------------------------------------------------------------------ part 1: integrate()
def fragmentation_problem(K):
    """(n0, rate, daughters) of the constant-kernel benchmark."""
    x = np.arange(1, K + 1, dtype=float)
    n0 = np.zeros(K)
    n0[0] = 1.0
    rate = LAM * (x - 1.0)
    return n0, rate, fragments.daughter_matrix(K, "uniform")


def scipy_constant_problem(K):
    """rhs and analytic Jacobian in NumPy (np.convolve gain, dense fragmentation)."""
    _, rate, B = fragmentation_problem(K)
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
        J = G - n.sum() * np.eye(K) - n[:, None] + F
        return J

    return rhs, jac


def _timed(fn, repeats):
    times, out = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), out


def _max_rel_error(n, ref):
    big = ref > 1e-10
    return float(np.max(np.abs(n[big] - ref[big]) / ref[big]))


def bench_integrate(Ks=(300, 1000, 3000), repeats=None):
    rows = []
    for K in Ks:
        reps = repeats or (5 if K <= 300 else 3 if K <= 1000 else 1)
        n0, rate, B = fragmentation_problem(K)
        kernel = sm.ConstantKernel(1.0)

        def ours(rtol=RTOL, atol=ATOL, n0=n0, kernel=kernel, rate=rate, B=B):
            return sm.integrate(n0, kernel, rate=rate, daughters=B, t_eval=[T_END],
                                rtol=rtol, atol=atol)

        t0 = time.perf_counter()
        ours()
        first = time.perf_counter() - t0
        run, ds = _timed(ours, reps)
        ref = ours(1e-12, 1e-20).concentration.values[0]
        rhs, jac = scipy_constant_problem(K)
        def scipy_bdf(rhs=rhs, jac=jac, n0=n0):
            return solve_ivp(rhs, (0.0, T_END), n0, method="BDF", jac=jac, rtol=RTOL,
                             atol=ATOL, t_eval=[T_END])

        sp_time, sol = _timed(scipy_bdf, max(1, reps - 2) if K > 1000 else reps)
        check = None
        if K <= 300:
            radau = solve_ivp(rhs, (0.0, T_END), n0, method="Radau", jac=jac, rtol=1e-12,
                              atol=1e-20, t_eval=[T_END]).y[:, -1]
            check = _max_rel_error(ref, radau)
        rows.append(dict(
            K=K, compile_s=first - run, run_s=run, scipy_s=sp_time, speedup=sp_time / run,
            error=_max_rel_error(ds.concentration.values[0], ref),
            scipy_error=_max_rel_error(sol.y[:, -1], ref), steps=ds.attrs["n_steps"],
            lu=ds.attrs["n_lu"], jac=ds.attrs["n_jac"], scipy_nlu=int(sol.nlu),
            scipy_njev=int(sol.njev), reference_vs_radau=check,
            mass_error=ds.attrs["mass_error"]))
        print(_row_text(rows[-1]), flush=True)
    return rows


def _row_text(r):
    return (f"K={r['K']:5d}  compile {r['compile_s']:6.2f} s  run {r['run_s']:7.3f} s  "
            f"scipy BDF {r['scipy_s']:7.3f} s  speed-up {r['speedup']:5.1f}x  "
            f"error {r['error']:.1e} (scipy {r['scipy_error']:.1e})  LU {r['lu']} "
            f"(scipy {r['scipy_nlu']})")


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
        t0 = time.perf_counter()
        ref = sm.solve(scenes["reference"], snapshots=2)
        ref_time = time.perf_counter() - t0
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
        t0 = time.perf_counter()
        sm.solve(sc, snapshots=2)
        first = time.perf_counter() - t0
        run, ds = _timed(lambda: sm.solve(sc, snapshots=2), repeats)
        record(f"solve, sectional (K={ds.attrs['n_pivots']})", run, first, ds.attrs["alpha_inf"],
               ds.attrs["tau_inf"], dict(mass_error=ds.attrs["mass_error"]))

        t0 = time.perf_counter()
        sm.steady_state(sc)
        first = time.perf_counter() - t0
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
            t0 = time.perf_counter()
            dd = sm.solve(sd, snapshots=2, steady_limit=T)
            record("solve, discrete (K=2000)", time.perf_counter() - t0, None,
                   dd.attrs["final_mean_size"], dd.attrs["final_tau"],
                   dict(mass_error=dd.attrs["mass_error"], note="includes compilation"))
            model = build_model(sd)
            rhs, jac = scipy_model_problem(model)
            y0 = np.concatenate([model.n0, [0.0, 0.0]])
            t0 = time.perf_counter()
            sol = solve_ivp(rhs, (0.0, T), y0, method="BDF", jac=jac, rtol=sd.meanfield.rtol,
                            atol=sd.meanfield.atol, t_eval=[T])
            sp = time.perf_counter() - t0
            y = sol.y[:, -1]
            K = model.grid.K
            alpha = float(np.dot(model.grid.x, y[:K]) / y[:K].sum())
            tau = T - y[K + 1] / alpha
            record("scipy BDF, discrete (K=2000)", sp, None, alpha, tau,
                   dict(scipy_nlu=int(sol.nlu), scipy_njev=int(sol.njev)))
    return dict(alpha_ref=alpha_ref, tau_ref=tau_ref, rows=rows)


def markdown(integ, paper) -> str:
    lines = ["| K | compile (s) | run (s) | scipy BDF (s) | speed-up | max rel. error | "
             "scipy error | LU (ours / scipy) |", "|---|---|---|---|---|---|---|---|"]
    for r in integ:
        lines.append(f"| {r['K']} | {r['compile_s']:.2f} | {r['run_s']:.3f} | "
                     f"{r['scipy_s']:.3f} | {r['speedup']:.1f}x | {r['error']:.1e} | "
                     f"{r['scipy_error']:.1e} | {r['lu']} / {r['scipy_nlu']} |")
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


def main(out_dir=None, *, quick=False):
    """Run the benchmark; print (and write to out_dir, if given) a Markdown table."""
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"jax {jax.__version__}, backend {jax.default_backend()}, {os.cpu_count()} cores, "
          f"load average {load:.2f}, XLA_FLAGS={os.environ.get('XLA_FLAGS')!r}, "
          f"OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS')}", flush=True)
    integ = bench_integrate((300,) if quick else (300, 1000, 3000))
    paper = bench_paper(repeats=1 if quick else 3, with_discrete=not quick)
    text = markdown(integ, paper)
    print(text)
    if out_dir is not None:
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        (out / "smoluchowski.md").write_text(text + "\n")
        (out / "smoluchowski.json").write_text(json.dumps(
            dict(integrate=integ, paper=paper, load=load), indent=1, default=float))
    return dict(integrate=integ, paper=paper)


if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="K = 300 and the sectional runs only")
    p.add_argument("--out", default=None, help="directory for smoluchowski.md / .json")
    a = p.parse_args()
    main(a.out, quick=a.quick)
