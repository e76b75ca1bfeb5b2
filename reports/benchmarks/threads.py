"""Two Numba threads against one on a `paper` run, with idle OpenMP threads sleeping at once
(OMP_WAIT_POLICY=PASSIVE) and spinning about a millisecond first (GOMP_SPINCOUNT =
`compare.base.threads.SPIN_IDLE`, what `compare.base.threads.set_wait_policy` picks where every
thread has a free core).

Windows of the run from saved states (seed 0; t = 50, dense, and t = 300, steady: made once
under reports/out/bench/threads/), each wait setting in a fresh process (OpenMP reads it at
start), one and two threads alternately in that process, `repeats` pairs: wall ms per step
(median), the ratio one / two threads, the CPU both threads used, and whether both thread
counts end in the same bits. `--busy K` runs K busy loops beside the measurement (a shared
machine). Prints the machine's runnable tasks at the start.

    python -m reports.benchmarks.threads [--repeats 3] [--busy 0]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

import numpy as np

from compare.analysis.places import OUT_ROOT

STATES = ((50.0, 300), (300.0, 2000))      # (t, steps of the window)
WAITS = ("sleep", "spin")
FOLDER = OUT_ROOT / "bench" / "threads"


def _state_path(t: float):
    return FOLDER / f"paper_seed0_t{t:g}.ckpt"


def make_states() -> None:
    """The saved states of the `paper` run (seed 0), made where missing."""
    import numba

    from compare.base.scene import load_scene
    from particle_model import checkpoint as ck
    from particle_model.engine import Simulation

    if all(_state_path(t).exists() for t, _ in STATES):
        return
    numba.set_num_threads(1)
    scene = load_scene("paper")
    sim = Simulation(scene, seed=0, t_end=500.0)
    for t, _ in STATES:
        sim.advance(int(round(t / scene.run.dt)))
        _state_path(t).parent.mkdir(parents=True, exist_ok=True)
        ck.save(sim, _state_path(t))


def child(repeats: int) -> dict:
    """In this process: each window with one and two threads, alternately."""
    import numba

    from compare.base.scene import load_scene
    from particle_model import checkpoint as ck
    from particle_model.engine import Simulation

    scene = load_scene("paper")
    out = {}
    for t, steps in STATES:
        rows = {1: [], 2: []}
        sums = {}
        for _ in range(repeats):
            for threads in (1, 2):
                numba.set_num_threads(threads)
                sim = Simulation(scene, seed=0, t_end=500.0)
                ck.load(_state_path(t), sim)
                sim.advance(sim.step + 3)         # compilation, first touch
                w0, c0 = time.perf_counter(), time.process_time()
                sim.advance(sim.step + steps)
                rows[threads].append(((time.perf_counter() - w0) / steps,
                                      (time.process_time() - c0) / steps))
                live = sim.a[: sim.n] > 0
                sums.setdefault(threads, float(sim.x[: sim.n][live].sum()))
        out[f"{t:g}"] = dict(n=int(sim.n_live), steps=steps, wall=_medians(rows, 0),
                             cpu=_medians(rows, 1), same_bits=sums[1] == sums[2])
    return out


def _medians(rows: dict, part: int) -> dict:
    return {str(k): float(np.median([r[part] for r in v])) for k, v in rows.items()}


def wait_env(wait: str) -> dict:
    from compare.base.threads import SPIN_IDLE

    env = {k: v for k, v in os.environ.items() if k not in ("OMP_WAIT_POLICY", "GOMP_SPINCOUNT")}
    env.update(NUMBA_NUM_THREADS="2", OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1",
               MKL_NUM_THREADS="1", OMP_WAIT_POLICY="PASSIVE")
    if wait == "spin":
        env["GOMP_SPINCOUNT"] = str(SPIN_IDLE)
    return env


def main(out_dir=None, *, repeats: int = 3, busy: int = 0) -> str:
    from compare.base.threads import runnable_others

    make_states()
    others = runnable_others()
    loops = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(busy)]
    try:
        results = {}
        for wait in WAITS:
            proc = subprocess.run([sys.executable, "-m", "reports.benchmarks.threads",
                                   "--child", str(repeats)], env=wait_env(wait),
                                  capture_output=True, text=True, check=True)
            results[wait] = json.loads(proc.stdout.strip().splitlines()[-1])
    finally:
        for p in loops:
            p.kill()
    lines = [f"Two Numba threads against one, `paper` run windows (seed 0), {repeats} "
             f"alternating pairs per process; {others} other tasks runnable at the start"
             f"{f', {busy} busy loops beside' if busy else ''}; OMP_NUM_THREADS, "
             "OPENBLAS_NUM_THREADS, MKL_NUM_THREADS = 1", "",
             "| window | aggregates | idle threads | 1 thread ms/step | 2 threads ms/step | "
             "speed-up (wall) | CPU of 2 threads / wall | same bits |", "|" + "---|" * 8]
    for t, steps in STATES:
        for wait in WAITS:
            r = results[wait][f"{t:g}"]
            w1, w2 = r["wall"]["1"], r["wall"]["2"]
            lines.append(f"| t = {t:g}, {steps} steps | {r['n']} | {wait} | {w1 * 1e3:.3f} | "
                         f"{w2 * 1e3:.3f} | {w1 / w2:.2f}x | {r['cpu']['2'] / w2:.2f} | "
                         f"{'yes' if r['same_bits'] else 'NO'} |")
    text = "\n".join(lines)
    print(text, flush=True)
    if out_dir is not None:
        from pathlib import Path

        from compare.base.io import write_text

        Path(out_dir).mkdir(parents=True, exist_ok=True)
        write_text(Path(out_dir) / "threads.md", text + "\n")
    return text


if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--busy", type=int, default=0, help="busy loops to run beside")
    p.add_argument("--child", type=int, default=0, help=argparse.SUPPRESS)
    a = p.parse_args()
    if a.child:
        print(json.dumps(child(a.child)))
    else:
        main(repeats=a.repeats, busy=a.busy)
