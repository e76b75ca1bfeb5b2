"""The particle step's fixed work against the plain NumPy way of doing it, in one process:
the random streams (`particle_model.streams` against building SeedSequence, PCG64 and
Generator each step), the flow's per-step work (`flow.StepFlow` against `projected`,
`shear_bound` and `ou_step`) and m*(S) of the break-up pass (`fragment.stable_sizes`
against `max_stable_size`), each checked to give the same bits; then the fixed cost of a
whole step (N0 = 200, `particle_run.fixed_cost`).

    python -m reports.benchmarks.step_overhead [--repeats 20000]

CPU time (`time.process_time`), medians of 7 blocks after a warm-up, one Numba thread.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from compare.base.scene import load_scene


def _per_call(f, repeats: int, blocks: int = 7) -> float:
    """Median CPU-s per call of f over `blocks` blocks of `repeats` calls."""
    for _ in range(min(repeats, 100)):
        f()
    out = []
    for _ in range(blocks):
        t0 = time.process_time()
        for _ in range(repeats):
            f()
        out.append((time.process_time() - t0) / repeats)
    return float(np.median(out))


def measure(repeats: int = 20_000) -> list[dict]:
    """One row per piece: name, old and new CPU-s per call, same bits."""
    from compare.physics.aggregates import max_stable_size
    from particle_model import flow, fragment, motion
    from particle_model.streams import Streams

    scene = load_scene("paper")
    modes = flow.modes_from_scene(scene)
    h = scene.run.dt
    rng = np.random.default_rng(0)
    v = flow.stationary_amplitudes(modes, rng)
    rows = []

    streams = Streams()
    key = (int(scene.run.seed), 1, 12_345)

    def old_stream():
        ss = np.random.SeedSequence(list(key))
        return np.random.Generator(np.random.PCG64(ss)).standard_normal((modes.M, 3, 2))

    def new_stream():
        return streams.generator(*key).standard_normal((modes.M, 3, 2))

    rows.append(dict(name="OU stream of a step (open, 13 x 3 x 2 normals)",
                     old=_per_call(old_stream, repeats), new=_per_call(new_stream, repeats),
                     same=bool(np.array_equal(old_stream(), new_stream()))))

    def old_word():
        return int(np.random.SeedSequence([key[0], 2, key[2]]).generate_state(1)[0])

    def new_word():
        return Streams.word(key[0], 2, key[2])

    rows.append(dict(name="break-up pass seed", old=_per_call(old_word, repeats),
                     new=_per_call(new_word, repeats), same=old_word() == new_word()))

    step = flow.StepFlow(modes, h)

    def old_flow():     # the NumPy calls each step made before StepFlow
        u_hat = flow.projected(modes, v)
        kn = np.sqrt((modes.k.astype(float) ** 2).sum(1))
        un = np.sqrt((u_hat.real ** 2 + u_hat.imag ** 2).sum(1))
        return u_hat, float(2.0 * (2.0 * np.pi / modes.L) * (kn * un).sum()) * (1.0 + 1e-12)

    def new_flow():
        bound = step.set(v)
        return step.u_hat, bound

    u_old, b_old = old_flow()
    u_new, b_new = new_flow()
    rows.append(dict(name="amplitudes projected and the bound of S",
                     old=_per_call(old_flow, repeats), new=_per_call(new_flow, repeats),
                     same=bool(np.array_equal(u_old, u_new) and b_old == b_new)))

    g_old, g_new = np.random.default_rng(1), np.random.default_rng(1)
    same_ou = bool(np.array_equal(flow.ou_step(v, modes, h, g_old), step.ou_step(v, g_new)))
    rows.append(dict(name="OU update (normals drawn inside both)",
                     old=_per_call(lambda: flow.ou_step(v, modes, h, g_old), repeats),
                     new=_per_call(lambda: step.ou_step(v, g_new), repeats), same=same_ou))

    tables = motion.SizeTables.build(scene, h, scene.particles.N0)
    falling = -tables.s_crit[2:]
    g = scene.aggregates
    S = tables.s_crit[rng.integers(2, 2000, 8)] * rng.uniform(1.0, 3.0, 8)
    rows.append(dict(name="m*(S) of 8 breaking aggregates",
                     old=_per_call(lambda: max_stable_size(S, g.gamma, g.df, g.zeta_break),
                                   repeats // 4),
                     new=_per_call(lambda: fragment.stable_sizes(falling, S), repeats // 4),
                     same=bool(np.array_equal(max_stable_size(S, g.gamma, g.df, g.zeta_break),
                                              fragment.stable_sizes(falling, S)))))
    return rows


def main(out_dir=None, *, repeats: int = 20_000) -> str:
    from reports.benchmarks import one_numba_thread, publish
    from reports.benchmarks.particle_run import fixed_cost

    with one_numba_thread():
        rows = measure(repeats)
        fixed = fixed_cost()
    lines = [f"The particle step's fixed work, one Numba thread, CPU time (load average "
             f"{os.getloadavg()[0]:.1f})", "",
             "| piece | NumPy way (us) | engine (us) | ratio | same bits |",
             "|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['name']} | {r['old'] * 1e6:.2f} | {r['new'] * 1e6:.2f} | "
                     f"{r['old'] / r['new']:.1f}x | {'yes' if r['same'] else 'NO'} |")
    lines += ["", f"- fixed cost of a whole step (N0 = 200): {fixed * 1e6:.0f} us"]
    return publish("\n".join(lines), out_dir, "step_overhead.md")


if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeats", type=int, default=20_000)
    a = p.parse_args()
    from reports.benchmarks import configure

    configure(meanfield=False)
    main(repeats=a.repeats)
