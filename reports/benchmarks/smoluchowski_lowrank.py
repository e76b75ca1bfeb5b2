"""Benchmark of array kernels on the separable path: compression, speed against scipy's BDF,
and the cost of a right-hand side against K and the rank.

    python -m reports.benchmarks.smoluchowski_lowrank [--fast] [--out DIR]

Part 1, `integrate()` on case (b) of `reports.benchmarks.smoluchowski` (K = 1000, K_ij = 1,
uniform binary break-up at rate 0.25 (k - 1), t = 20, rtol 1e-8, atol 1e-14) with the
kernel given four ways, against scipy `solve_ivp(method="BDF")` with the analytic Jacobian,
all interleaved in one process, medians of CPU time (and wall time):
  dense:       `np.ones((K, K))` on the dense path (a `KernelParts` without factors: what
               `integrate()` did with an array before the compression);
  array:       `np.ones((K, K))` as a user gives it: compressed, rank 1;
  constant:    `ConstantKernel(1.0)`, whose factors are analytic;
  brownian:    (i^1/3 + j^1/3)(i^-1/3 + j^-1/3) as an array (rank 3), and its dense path.
For each: the rank, the error against a rtol = 1e-12 reference, the threads that did the
work (compare.base.threads.busy_threads: one, where the process is pinned to one core). Then
the dense case once more in a child process on every core with only the one-thread
variables, to show what they leave to XLA.
Part 2, the right-hand side alone (aggregation; the fragmentation operator is a dense
O(K^2) product and left out) with factors only, no K x K matrix, for K = 1000 .. 16 000 and
ranks 1, 4, 16: CPU time per call (a compiled loop of calls, median of 5), and the fitted
slopes of log t against log K and log r.
Part 3, a tabulated kernel on the sectional grid (the `paper` grid's pivots): the share of
a right-hand side that a low rank could make cheaper (K n, against the pair-list gain).

Both sides run on one thread: the one-thread variables and the process on one core, set
before numpy and jax load (from a process that loaded them already, it runs itself again
in a fresh one); the first line says so.
"""

from __future__ import annotations

import os
import sys

from compare.base import threads as pins  # noqa: E402
from compare.base.options import Parser, add_fast, add_out  # noqa: E402

_LOADED_BEFORE = [m for m in ("numpy", "jax", "scipy") if m in sys.modules]
_UNPINNED = [k for k, v in pins.ONE_THREAD.items() if os.environ.get(k) != v]
_CHILD = "--child-all-cores" in sys.argv
if __name__ == "__main__":
    PINNED = not (_LOADED_BEFORE and _UNPINNED)
    os.environ.update(pins.ONE_THREAD)
    if _CHILD:   # every core of the machine (the parent's single core is inherited)
        os.sched_setaffinity(0, range(os.cpu_count()))
    else:
        pins.pin_one_core()
else:
    PINNED = False

import json  # noqa: E402
import math  # noqa: E402
import subprocess  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402
from pathlib import Path  # noqa: E402

import jax  # noqa: E402
import numpy as np  # noqa: E402
from scipy.integrate import solve_ivp  # noqa: E402

import smoluchowski_model as sm  # noqa: E402
from compare.base.io import write_text  # noqa: E402
from reports.benchmarks.smoluchowski import (  # noqa: E402
    CASES,
    RTOL,
    T_END,
    fragmentation_problem,
    interleaved,
    max_rel_error,
    scipy_constant_problem,
)
from smoluchowski_model.kernels import KernelParts  # noqa: E402

K_CASE = 1000
K_SCALING = (1000, 2000, 4000, 8000, 10000, 16000)
RANKS = (1, 4, 16)


def thread_line() -> str:
    state = ("set before numpy and jax were loaded" if PINNED else
             f"NOT effective: {', '.join(_LOADED_BEFORE)} loaded before the settings")
    return f"threads: {pins.thread_settings()}, {pins.affinity()} ({state})"


def brownian(x):
    c = x ** (1.0 / 3.0)
    return (c[:, None] + c[None, :]) * (1.0 / c[:, None] + 1.0 / c[None, :])


def _kernels(K):
    x = np.arange(1, K + 1, dtype=float)
    ones = np.ones((K, K))
    b = brownian(x)
    return {"dense": KernelParts.single(ones), "array": ones,
            "constant": sm.ConstantKernel(1.0), "brownian array": b,
            "brownian dense": KernelParts.single(b)}


def _integrator(n0, rate, B, atol, kernel):
    def run(rtol=RTOL, atol=atol):
        return sm.integrate(n0, kernel, rate=rate, daughters=B, t_eval=[T_END], rtol=rtol,
                            atol=atol)
    return run


def _walled(fn):
    """fn with its wall time and busy threads kept beside its result."""
    def run():
        before, w0 = pins.thread_cpu(), time.perf_counter()
        out = fn()
        return out, time.perf_counter() - w0, pins.busy_threads(before, pins.thread_cpu())
    return run


def bench_case(repeats=3, K=K_CASE):
    c = CASES["b"]
    n0, rate, B = fragmentation_problem(K, c["lam"])
    rhs, jac = scipy_constant_problem(K, c["lam"])
    fns = {name: _walled(_integrator(n0, rate, B, c["atol"], k))
           for name, k in _kernels(K).items()}
    fns["scipy"] = _walled(lambda: solve_ivp(rhs, (0.0, T_END), n0, method="BDF", jac=jac,
                                             rtol=RTOL, atol=c["atol"], t_eval=[T_END]))
    timed = interleaved(fns, repeats)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        refs = {"ones": _integrator(n0, rate, B, 1e-20, sm.ConstantKernel(1.0))(1e-12),
                "brownian": _integrator(n0, rate, B, 1e-20,
                                        _kernels(K)["brownian dense"])(1e-12)}
    sp = timed["scipy"][0]
    rows = []
    for name, (cpu, (out, wall, busy)) in timed.items():
        ref = refs["brownian" if name.startswith("brownian") else "ones"]
        y = out.y[:, -1] if name == "scipy" else out.concentration.values[0]
        rows.append(dict(kernel=name, cpu_s=cpu, wall_s=wall, vs_scipy=sp / cpu,
                         rank=None if name == "scipy" else int(out.attrs["kernel_rank"]),
                         error=max_rel_error(y, ref.concentration.values[0]),
                         busy=[(n, round(t, 2)) for n, t in busy], load=os.getloadavg()[0]))
        r = rows[-1]
        print(f"{name:15s} rank {r['rank']}  CPU {cpu:7.3f} s  wall {wall:7.3f} s  "
              f"{r['vs_scipy']:5.2f}x scipy  error {r['error']:.1e}  busy threads {r['busy']}",
              flush=True)
    return rows


def child_all_cores():
    """The dense case once, on every core, with only the one-thread variables."""
    c = CASES["b"]
    n0, rate, B = fragmentation_problem(K_CASE, c["lam"])
    run = _walled(_integrator(n0, rate, B, c["atol"], _kernels(K_CASE)["dense"]))
    run()
    c0 = time.process_time()
    _, wall, busy = run()
    print(json.dumps(dict(cpu_s=time.process_time() - c0, wall_s=wall, busy=busy,
                          cores=pins.affinity())))


def bench_all_cores():
    out = subprocess.run([sys.executable, "-m", "reports.benchmarks.smoluchowski_lowrank",
                          "--child-all-cores"], env=pins.one_thread_env(), check=True,
                         capture_output=True, text=True).stdout
    r = json.loads(out.strip().splitlines()[-1])
    print(f"dense, {r['cores']}, one-thread variables only: CPU {r['cpu_s']:.3f} s, wall "
          f"{r['wall_s']:.3f} s, busy threads {r['busy']}", flush=True)
    return r


# ------------------------------------------------------------------ part 2: K r log K
def rhs_seconds(K, rank, calls=None, repeats=5):
    """CPU seconds per aggregation right-hand side with `rank` positive factors, no matrix."""
    from smoluchowski_model.grid import discrete_grid
    from smoluchowski_model.operators import build_system

    rng = np.random.default_rng(K + rank)
    f = tuple((rng.random(K), rng.random(K)) for _ in range(rank))
    system = build_system(discrete_grid(K), KernelParts.single(None, factors=f))
    y = jax.numpy.asarray(np.concatenate([rng.random(K) * 1e-3, [0.0]]))
    calls = calls or max(20, int(2e7 / (K * rank * math.log2(K))))
    loop = jax.jit(lambda s, y: jax.lax.fori_loop(0, calls, lambda i, y: y + 1e-12 * s.rhs(y),
                                                  y))
    loop(system, y).block_until_ready()
    times = []
    for _ in range(repeats):
        c0 = time.process_time()
        loop(system, y).block_until_ready()
        times.append(time.process_time() - c0)
    return float(np.median(times)) / calls


def bench_scaling(Ks=K_SCALING, ranks=RANKS):
    rows = []
    for r in ranks:
        for K in Ks:
            t = rhs_seconds(K, r)
            rows.append(dict(K=K, rank=r, us=t * 1e6,
                             ns_per_KrlogK=t * 1e9 / (K * r * math.log2(K))))
            print(f"rhs K={K:6d} rank {r:3d}: {t * 1e6:9.1f} us  "
                  f"({rows[-1]['ns_per_KrlogK']:.3f} ns per K r log2 K)", flush=True)
    fits = {}
    for r in ranks:
        sel = [q for q in rows if q["rank"] == r]
        lk = np.log([q["K"] for q in sel])
        lt = np.log([q["us"] for q in sel])
        fits[f"K, rank {r}"] = float(np.polyfit(lk, lt, 1)[0])
        fits[f"K log K, rank {r}"] = float(np.polyfit(lk + np.log(lk), lt, 1)[0])
    for K in (Ks[0], Ks[-1]):
        sel = [q for q in rows if q["K"] == K]
        fits[f"rank, K {K}"] = float(np.polyfit(np.log([q["rank"] for q in sel]),
                                                np.log([q["us"] for q in sel]), 1)[0])
    print("fitted slopes: " + ", ".join(f"{k}: {v:.2f}" for k, v in fits.items()), flush=True)
    return rows, fits


# ------------------------------------------------------------------ part 3: sectional grid
def bench_sectional(repeats=5):
    """The `paper` sectional grid with its shear kernel tabulated: a right-hand side of the
    aggregation against its K n product alone."""
    from compare.base.scene import load_scene
    from smoluchowski_model.grid import sectional_grid
    from smoluchowski_model.kernels import kernel_parts, scene_kernel
    from smoluchowski_model.operators import build_system

    sc = load_scene("paper")
    g = sectional_grid(max_size=4096, ratio=sc.meanfield.grid_ratio,
                       discrete_below=sc.meanfield.discrete_below)
    m = scene_kernel("shear", sc, g.x).matrix
    system = build_system(g, kernel_parts(m, g.x))
    y = jax.numpy.asarray(np.concatenate([np.exp(-g.x / 50.0), [0.0]]))
    calls = 2000
    agg = system.agg

    def loop(fn):
        f = jax.jit(lambda s, y: jax.lax.fori_loop(0, calls, lambda i, y: y + 1e-12 * fn(s, y),
                                                   y))
        f(system, y).block_until_ready()
        ts = []
        for _ in range(repeats):
            c0 = time.process_time()
            f(system, y).block_until_ready()
            ts.append(time.process_time() - c0)
        return float(np.median(ts)) / calls * 1e6

    full = loop(lambda s, y: s.rhs(y))
    kn = loop(lambda s, y: y.at[: g.K].add(s.agg.kmat @ y[: g.K]))
    out = dict(K=g.K, pairs=int(agg.pairs[0].shape[0]), rhs_us=full, kn_us=kn)
    print(f"sectional K={g.K} ({out['pairs']} pairs): rhs {full:.1f} us, K n alone {kn:.1f} us",
          flush=True)
    return out


def markdown(case, child, scaling, fits, sect) -> str:
    lines = ["| kernel | rank | CPU (s) | wall (s) | vs scipy (CPU) | max rel. error | "
             "threads that did the work (CPU s) |", "|---|---|---|---|---|---|---|"]
    for r in case:
        busy = ", ".join(f"{n} {t:.2f}" for n, t in r["busy"])
        lines.append(f"| {r['kernel']} | {'-' if r['rank'] is None else r['rank']} | "
                     f"{r['cpu_s']:.3f} | {r['wall_s']:.3f} | {r['vs_scipy']:.2f}x | "
                     f"{r['error']:.1e} | {busy} |")
    if child:
        busy = ", ".join(f"{n} {t:.2f}" for n, t in child["busy"])
        lines += ["", f"dense, {child['cores']}, one-thread variables only: CPU "
                      f"{child['cpu_s']:.3f} s, wall {child['wall_s']:.3f} s; {busy}"]
    if scaling:
        lines += ["", "| K | rank | us per rhs | ns per K r log2 K |", "|---|---|---|---|"]
        lines += [f"| {q['K']} | {q['rank']} | {q['us']:.1f} | {q['ns_per_KrlogK']:.3f} |"
                  for q in scaling]
        lines += ["", "fitted slopes: " + ", ".join(f"{k} {v:.2f}" for k, v in fits.items())]
    if sect:
        lines += ["", f"sectional grid, {sect['K']} pivots, {sect['pairs']} pairs: rhs "
                      f"{sect['rhs_us']:.1f} us, of which K n at most {sect['kn_us']:.1f} us"]
    return "\n".join(lines)


def main(out_dir=None, *, fast=False):
    if not PINNED:
        cmd = [sys.executable, "-m", "reports.benchmarks.smoluchowski_lowrank"]
        cmd += (["--fast"] if fast else []) + ([] if out_dir is None else ["--out", str(out_dir)])
        print(f"{thread_line()}\nrunning again in a fresh process", flush=True)
        subprocess.run(cmd, check=True, env=pins.one_thread_env())
        return None
    load = os.getloadavg()
    print(f"jax {jax.__version__}, {os.cpu_count()} cores, load average {load[0]:.2f}", flush=True)
    print(thread_line(), flush=True)
    case = bench_case(repeats=1 if fast else 3, K=300 if fast else K_CASE)
    child = None if fast else bench_all_cores()
    scaling, fits = bench_scaling(Ks=(1000, 2000, 4000) if fast else K_SCALING,
                                  ranks=(1, 4) if fast else RANKS)
    sect = bench_sectional()
    print(f"load average at the end {os.getloadavg()[0]:.2f}", flush=True)
    text = markdown(case, child, scaling, fits, sect)
    print(text)
    if out_dir is not None:
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        write_text(out / "smoluchowski_lowrank.md", text + "\n")
        write_text(out / "smoluchowski_lowrank.json", json.dumps(
            dict(case=case, all_cores=child, scaling=scaling, fits=fits, sectional=sect,
                 threads=thread_line(), load=load), indent=1, default=float))
    return dict(case=case, all_cores=child, scaling=scaling, fits=fits, sectional=sect)


if __name__ == "__main__":
    if _CHILD:
        child_all_cores()
        sys.exit(0)
    p = Parser(prog="python -m reports.benchmarks.smoluchowski_lowrank",
               description=__doc__.splitlines()[0])
    add_fast(p, "K = 300, K up to 4000, ranks 1 and 4, no all-cores child")
    add_out(p, "folder for smoluchowski_lowrank.md and .json (default: print only)")
    a = p.parse_args()
    from reports.benchmarks import configure

    configure()
    main(a.out, fast=a.fast)
