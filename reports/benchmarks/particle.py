"""Particle engine throughput: particle-steps per second of the full step and of its parts.

For N0 = 1e4, 1e5, 1e6 primaries in the `paper` scene's box (L = 4, r1 = 0.004, dt = 0.01),
two states are timed:
- start: the paper's initial state (uniform primaries, nothing breaks yet);
- mixed: the same primaries grouped into aggregates of a broad size distribution (mean
  size ~ 8, a few hundred primaries at most), so that break-up checks, big-aggregate
  searches and chain merges all do work; particle-steps count aggregates here.
Each figure is the median over `repeats` blocks of `steps` steps, after a warm-up of at
least 20 steps. The bare flow evaluation
(fluid velocity at every aggregate, nothing else) is timed on the same state in the same
run, and the ratio full step / bare flow is the engine's overhead over the flow it needs
anyway. Timings use every Numba thread the machine gives (printed with the table).

    python -m reports.benchmarks.particle
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numba
import numpy as np

from compare.base.io import write_text
from compare.base.scene import load_scene
from particle_model import flow
from particle_model.engine import Simulation

SIZES = (10_000, 100_000, 1_000_000)
PARTS = ("flow", "motion", "collisions", "fragmentation")
TARGETS = dict(ratio=2.0, rate_1e5=1e7, flatness=0.25, paper_minutes=15.0)


def _mixed_state(N0, L, rng) -> dict:
    """The primaries regrouped into aggregates with sizes 1 + geometric (mean 8), capped at
    400, at uniform positions (a transient: the largest break up in the first steps)."""
    sizes = []
    left = N0
    while left > 0:
        s = int(min(left, min(1 + rng.geometric(1.0 / 7.0), 400)))
        sizes.append(s)
        left -= s
    a = np.array(sizes, np.int64)
    return dict(x=rng.uniform(0.0, L, (a.shape[0], 3)), a=a)


def _bare_flow(sim, repeats=3):
    u_hat = flow.projected(sim.modes, sim.v_hat)
    out = np.empty((sim.n, 3))
    best = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        flow.velocity(sim.modes, u_hat, sim.x, out=out, lo=0, hi=sim.n)
        best.append(time.perf_counter() - t0)
    return float(np.median(best))


def measure(N0, state, *, steps, repeats, seed=0):
    scene = load_scene("paper").updated({"particles.N0": N0})
    warm = max(20, steps)
    initial = ("uniform" if state == "start" else
               _mixed_state(N0, scene.flow.L, np.random.default_rng(seed)))
    sim = Simulation(scene, seed=seed, t_end=(warm + steps * repeats + 1) * scene.run.dt,
                     initial=initial)
    # warm-up: compilation, the first build, the merges of pairs that overlap at t = 0
    sim.advance(warm)
    blocks = []
    for _ in range(repeats):
        for key in sim.timers:
            sim.timers[key] = 0.0
        n_before = sim.n
        flow_bare = 0.0
        t0 = time.perf_counter()
        sim.advance(sim.step + steps)
        wall = time.perf_counter() - t0
        flow_bare = _bare_flow(sim) * steps
        work = 0.5 * (n_before + sim.n) * steps  # particle-steps
        blocks.append(dict(full=work / wall, bare_flow=work / flow_bare,
                           ratio=wall / flow_bare,
                           **{p: work / max(sim.timers[p], 1e-12) for p in PARTS},
                           other=work / max(sim.timers["other"], 1e-12), n=sim.n))
    med = {k: float(np.median([b[k] for b in blocks])) for k in blocks[0]}
    med.update(N0=N0, state=state, steps=steps, repeats=repeats)
    return med


def _paper_estimate(rate_1e5):
    """Minutes for the paper scene to t_end at the measured rate at N = 1e5 (an upper bound:
    N falls as aggregates form)."""
    paper = load_scene("paper")
    steps = int(round(paper.run.t_end / paper.run.dt))
    return paper.particles.N0 * steps / rate_1e5 / 60.0, paper.run.t_end, steps


def main(out_dir=None, *, sizes=SIZES, steps=None, repeats=5):
    rows = []
    for N0 in sizes:
        k = steps or max(10, int(1e7 // N0))  # about 1e7 particle-steps per block, >= 10 steps
        for state in ("start", "mixed"):
            rows.append(measure(N0, state, steps=min(k, 200), repeats=repeats))
    threads = numba.get_num_threads()
    header = ("| N0 | state | full step | bare flow | ratio full/flow | flow | motion | "
              "collisions | fragmentation |")
    lines = [f"Particle-steps per second (median of {repeats} blocks), {threads} Numba "
             f"threads, paper box (L = 4, r1 = 0.004, dt = 0.01):", "", header,
             "|" + "---|" * 9]
    for r in rows:
        lines.append(f"| {r['N0']:.0e} | {r['state']} | {r['full']:.3g} | {r['bare_flow']:.3g}"
                     f" | {r['ratio']:.2f} | {r['flow']:.3g} | {r['motion']:.3g} | "
                     f"{r['collisions']:.3g} | {r['fragmentation']:.3g} |")
    by = {(r["N0"], r["state"]): r for r in rows}
    summary = []
    if (100_000, "start") in by:
        rate = by[(100_000, "start")]["full"]
        minutes, t_end, nsteps = _paper_estimate(rate)
        summary.append(f"- `paper` scene to t_end = {t_end:g} tau_f ({nsteps} steps) at the "
                       f"N0 = 1e5 start rate: about {minutes:.0f} min (upper bound; target "
                       f"< {TARGETS['paper_minutes']:g} min)")
        summary.append(f"- full step at N0 = 1e5: {rate:.3g} particle-steps/s (target >= "
                       f"{TARGETS['rate_1e5']:.0e})")
    for state in ("start", "mixed"):
        costs = [1.0 / by[(N, state)]["full"] for N in sizes if (N, state) in by]
        if len(costs) > 1:
            spread = max(costs) / min(costs) - 1.0
            summary.append(f"- cost per particle-step, {state}: max/min - 1 = {spread:.0%} "
                           f"over N0 = {sizes[0]:.0e}..{sizes[-1]:.0e} (target <= "
                           f"{TARGETS['flatness']:.0%})")
    worst = max(r["ratio"] for r in rows)
    summary.append(f"- full step / bare flow: up to {worst:.2f} (target <= "
                   f"{TARGETS['ratio']:g})")
    text = "\n".join(lines + [""] + summary)
    print(text, flush=True)
    if out_dir is not None:
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        write_text(out / "particle_benchmark.md", text + "\n")
        write_text(out / "particle_benchmark.json", json.dumps(rows, indent=1))
    return rows


if __name__ == "__main__":
    from reports.benchmarks import configure

    configure(meanfield=False)
    main()
