"""Particle engine on whole runs: where a paper run's time goes, the cost of a step against
the bare flow, and the fixed cost of a step (issue "the dense phase and the step loop").

Measured in one process on one Numba thread (`numba.set_num_threads(1)` for the duration),
in CPU time (`time.process_time`, so other jobs on a shared machine count only through the
caches and memory they share):

1. a `paper` run of t_end tau_f (default 500): CPU-s in the dense phase (t < 150) and the
   steady phase, per stage (the engine's wall-clock timers, scaled to the phase's CPU time),
   the list's life in steps, the listed pairs per aggregate in each phase and how many of
   them were tested (the others ruled out by the drift bound);
2. the `quick` scene's run: CPU per aggregate-step against the bare flow evaluation (fluid
   velocity and its gradient, u and grad u, at the same number of points), measured in the
   same process on the run's own mean number of aggregates;
3. the fixed cost of a step: a run of N0 = 200 primaries (the cost left when the work per
   aggregate is negligible), CPU-s per step;
4. the paper run's flow work (`flow_floor`): u once per aggregate-step and S once per
   break-up test, at their cost per point in the same process: the part of the run no
   engine of the same physics can leave out.

    python -m reports.benchmarks.particle_run [--t-end 500] [--skip-paper]
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from compare.base.scene import load_scene

TARGETS = dict(paper_cpu=40.0, quick_ratio=2.5, fixed_us=15.0)
DENSE_END = 150.0


def _phase(sim, to_step):
    """Advance to `to_step`; CPU-s, stage shares, counters used in this phase."""
    t0 = dict(sim.timers)
    c0 = dict(sim.counters)
    agg_steps = [0]

    def count(s):     # the aggregates each step moved (the flow evaluations it needed)
        agg_steps[0] += s.n_live

    cpu = time.process_time()
    live0 = sim.n_live
    sim.advance(to_step, on_step=count) if to_step is not None else sim.advance(on_step=count)
    cpu = time.process_time() - cpu
    wall = {k: sim.timers[k] - t0[k] for k in t0}
    total = sum(wall.values()) or 1.0
    c = {k: sim.counters[k] - c0[k] for k in c0}
    steps = max(c["steps"], 1)
    live = max(0.5 * (live0 + sim.n_live), 1.0)
    return dict(cpu=cpu, stages={k: cpu * v / total for k, v in wall.items()},
                steps=c["steps"], builds=c["builds"], life=steps / max(c["builds"], 1),
                pairs_per_aggregate=c["listed_pair_steps"] / steps / live,
                tested_per_aggregate=c["listed_pairs_tested"] / steps / live,
                dynamic_per_step=c["dynamic_slot_steps"] / steps, n_end=sim.n_live,
                aggregate_steps=agg_steps[0], shear_points=c["shear_points"])


def paper_run(t_end=500.0, seed=0):
    from particle_model.engine import Simulation

    scene = load_scene("paper")
    sim = Simulation(scene, seed=seed, t_end=t_end)
    sim.advance(1)  # compilation (or the on-disk cache) outside the timing
    dense = _phase(sim, int(round(min(DENSE_END, t_end) / scene.run.dt)))
    steady = _phase(sim, None)
    return dense, steady


def _flow_at(scene, n, seed=0):
    """The scene's flow modes, stationary amplitudes and n uniform points."""
    from particle_model import flow

    modes = flow.modes_from_scene(scene)
    rng = np.random.default_rng(seed)
    u_hat = flow.projected(modes, flow.stationary_amplitudes(modes, rng))
    return modes, u_hat, rng.uniform(0.0, scene.flow.L, (n, 3))


def _median_cpu(f, repeats):
    """CPU-s of f() (median of repeats, after one untimed call)."""
    f()
    out = []
    for _ in range(repeats):
        t0 = time.process_time()
        f()
        out.append(time.process_time() - t0)
    return float(np.median(out))


def _bare_flow_cpu(scene, n, seed=0, repeats=5):
    """CPU-s of u and grad u at n uniform points (median of repeats), one evaluation each."""
    from particle_model import flow

    modes, u_hat, x = _flow_at(scene, n, seed)
    return _median_cpu(lambda: (flow.velocity(modes, u_hat, x),
                                flow.velocity_gradient(modes, u_hat, x)), repeats)


def flow_floor(scene, aggregate_steps, shear_points, n=50_000, seed=0, repeats=5):
    """CPU-s of the flow work a run cannot do without: the fluid velocity once per
    aggregate-step and S once per point the break-up passes tested, each at its cost per
    point measured here on n uniform points (median of repeats). No engine that moves the
    same aggregates and tests the same break-ups costs less."""
    from particle_model import flow

    modes, u_hat, x = _flow_at(scene, n, seed)
    out = np.empty((n, 3))
    costs = [_median_cpu(f, repeats) / n
             for f in (lambda: flow.velocity(modes, u_hat, x, out=out, lo=0, hi=n),
                       lambda: flow.shear(modes, u_hat, x))]
    return aggregate_steps * costs[0] + shear_points * costs[1], costs


def quick_ratio(seed=0):
    """(CPU per aggregate-step of a quick run, of the bare flow, their ratio)."""
    from particle_model.engine import Simulation

    scene = load_scene("quick")
    sim = Simulation(scene, seed=seed)
    sim.advance(1)
    live = []
    cpu = time.process_time()
    sim.advance(on_step=lambda s: live.append(s.n_live))
    cpu = time.process_time() - cpu
    n_mean = float(np.mean(live))
    per_step = cpu / len(live) / n_mean
    bare_per = _bare_flow_cpu(scene, int(n_mean), seed, repeats=200) / n_mean
    return per_step, bare_per, per_step / bare_per, n_mean


def fixed_cost(seed=0, steps=2000):
    """CPU-s per step of N0 = 200 primaries (median of 3 blocks)."""
    from particle_model.engine import Simulation

    scene = load_scene("paper").updated({"particles.N0": 200})
    sim = Simulation(scene, seed=seed, t_end=(3 * steps + 20) * scene.run.dt)
    sim.advance(20)
    out = []
    for _ in range(3):
        t0 = time.process_time()
        sim.advance(sim.step + steps)
        out.append((time.process_time() - t0) / steps)
    return float(np.median(out))


def main(out_dir=None, *, t_end=500.0, paper=True):
    from reports.benchmarks import one_numba_thread

    with one_numba_thread():
        return _main(out_dir, t_end=t_end, paper=paper)


def _main(out_dir, *, t_end, paper):
    import numba

    lines = [f"Particle runs, {numba.get_num_threads()} Numba thread, CPU time "
             f"(load average {os.getloadavg()[0]:.1f} at the start)", ""]
    if paper:
        dense, steady = paper_run(t_end)
        total = dense["cpu"] + steady["cpu"]
        lines += [f"`paper` run to t = {t_end:g} tau_f: {total:.1f} CPU-s (target <= "
                  f"{TARGETS['paper_cpu']:g})", "",
                  "| phase | CPU-s | flow | fragmentation | motion | collisions | other | "
                  "steps per build | listed pairs / aggregate | of which tested | "
                  "dynamic slots / step | aggregates at the end |", "|" + "---|" * 12]
        for name, ph in ((f"t < {DENSE_END:g}", dense), ("steady", steady)):
            st = ph["stages"]
            lines.append(f"| {name} | {ph['cpu']:.1f} | {st['flow']:.1f} | "
                         f"{st['fragmentation']:.1f} | {st['motion']:.1f} | "
                         f"{st['collisions']:.1f} | {st['other']:.1f} | {ph['life']:.1f} | "
                         f"{ph['pairs_per_aggregate']:.3f} | "
                         f"{ph['tested_per_aggregate']:.3f} | {ph['dynamic_per_step']:.0f} | "
                         f"{ph['n_end']} |")
        agg = dense["aggregate_steps"] + steady["aggregate_steps"]
        shear = dense["shear_points"] + steady["shear_points"]
        floor, (cu, cs) = flow_floor(load_scene("paper"), agg, shear)
        lines += ["", f"- the flow work of that run, at its cost per point in this process: "
                  f"u at {agg:.3g} aggregate-steps ({cu * 1e9:.1f} ns each) and S at "
                  f"{shear:.3g} break-up tests ({cs * 1e9:.1f} ns each) = {floor:.1f} CPU-s, "
                  f"{floor / total:.0%} of the run; the run costs {total / floor:.2f}x its "
                  f"flow work, and the target leaves {TARGETS['paper_cpu'] - floor:.1f} CPU-s "
                  f"for everything else"]
        lines.append("")
    per, bare, ratio, n_mean = quick_ratio()
    lines.append(f"- `quick` run: {per * 1e9:.0f} ns per aggregate-step against {bare * 1e9:.0f} "
                 f"ns for u and grad u at one point (mean {n_mean:.0f} aggregates): ratio "
                 f"{ratio:.2f} (target <= {TARGETS['quick_ratio']:g})")
    fixed = fixed_cost()
    lines.append(f"- fixed cost of a step (N0 = 200): {fixed * 1e6:.0f} us (target <= "
                 f"{TARGETS['fixed_us']:g})")
    from reports.benchmarks import publish

    return publish("\n".join(lines), out_dir, "particle_run.md")


if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--t-end", type=float, default=500.0)
    p.add_argument("--skip-paper", action="store_true", help="leave out the paper run")
    a = p.parse_args()
    from reports.benchmarks import configure

    configure(meanfield=False)
    main(t_end=a.t_end, paper=not a.skip_paper)
