"""What dask's worker environment costs a particle run: the same window of a run in fresh
processes, alternately with the environment a default local cluster gives its workers
(MALLOC_TRIM_THRESHOLD_ = 65536, which also fixes glibc's mmap threshold at 128 KiB: the
engine's large temporary arrays are then mapped and faulted in afresh at every step) and with
the one `compare.analysis.sweep` starts its local clusters with (the variable unset: glibc's own
adaptive thresholds), one Numba thread each. Prints CPU time (user + system), page faults
and their ratio, median over the pairs, and checks that both give the same bits. Then the
local cluster's own process (scheduler, nannies, client): its CPU per second while two
workers run busy tasks, with dask's defaults and with
`compare.analysis.cluster.LOCAL_CLUSTER_CONFIG`.

    python -m reports.benchmarks.cluster_env [--scene paper] [--start 200] [--steps 800]
        [--repeats 3] [--busy 20]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys

import numpy as np

from compare.base.threads import ONE_THREAD, one_thread_env

TRIM = {"MALLOC_TRIM_THRESHOLD_": "65536"}   # dask's distributed.nanny.pre-spawn-environ


def child(scene_name: str, start: int, steps: int, N0: int | None) -> dict:
    """Run `steps` steps from step `start` of the scene (seed 0) in this process: CPU-s,
    page faults, and a checksum of the final state."""
    import resource
    import time

    from compare.base.scene import load_scene
    from particle_model.engine import Simulation

    scene = load_scene(scene_name)
    if N0:
        scene = scene.updated({"particles.N0": N0})
    sim = Simulation(scene, seed=0, t_end=(start + steps + 1) * scene.run.dt)
    sim.advance(start)                       # compiled, and into the phase measured
    r0, w0 = resource.getrusage(resource.RUSAGE_SELF), time.perf_counter()
    sim.advance(start + steps)
    r1 = resource.getrusage(resource.RUSAGE_SELF)
    live = sim.a[: sim.n] > 0
    return dict(user=r1.ru_utime - r0.ru_utime, sys=r1.ru_stime - r0.ru_stime,
                faults=r1.ru_minflt - r0.ru_minflt, wall=time.perf_counter() - w0,
                checksum=float(sim.x[: sim.n][live].sum()), n_live=int(sim.n_live))


def _spawn(args, env: dict) -> dict:
    full = one_thread_env({k: v for k, v in os.environ.items()
                           if k != "MALLOC_TRIM_THRESHOLD_"})
    full.update(env)
    out = subprocess.run([sys.executable, "-m", "reports.benchmarks.cluster_env", "--child",
                          "--scene", args.scene, "--start", str(args.start), "--steps",
                          str(args.steps)] + (["--N0", str(args.N0)] if args.N0 else []),
                         env=full, check=True, capture_output=True, text=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def measure(args) -> list[str]:
    pairs = []
    for _ in range(args.repeats):
        pairs.append((_spawn(args, TRIM), _spawn(args, {})))
    same = all(a["checksum"] == b["checksum"] and a["n_live"] == b["n_live"] for a, b in pairs)
    lines = [f"Scene `{args.scene}`{f' (N0 = {args.N0})' if args.N0 else ''}, seed 0, steps "
             f"{args.start}..{args.start + args.steps}, both sides with "
             f"{', '.join(f'{k}={v}' for k, v in ONE_THREAD.items())}, "
             f"{args.repeats} alternating pairs (load average {os.getloadavg()[0]:.1f} at "
             f"the start):", "",
             "| environment | CPU-s (user + system) | of which system | page faults / s | "
             "wall s |", "|---|---|---|---|---|"]
    for label, k in (("dask's default (MALLOC_TRIM_THRESHOLD_ = 65536)", 0),
                     ("compare.analysis.sweep's local cluster (unset)", 1)):
        cpu = [p[k]["user"] + p[k]["sys"] for p in pairs]
        lines.append(f"| {label} | {np.median(cpu):.2f} | "
                     f"{np.median([p[k]['sys'] for p in pairs]):.2f} | "
                     f"{np.median([p[k]['faults'] / p[k]['wall'] for p in pairs]):.0f} | "
                     f"{np.median([p[k]['wall'] for p in pairs]):.2f} |")
    ratio = np.median([(a["user"] + a["sys"]) / (b["user"] + b["sys"]) for a, b in pairs])
    lines += ["", f"- CPU time ratio, dask's default / unset: {ratio:.2f}x (median of the pairs)",
              f"- same bits in both: {'yes' if same else 'NO'}"]
    if args.busy > 0:
        from compare.analysis.cluster import LOCAL_CLUSTER_CONFIG

        default = cluster_overhead(args.busy, {})
        ours = cluster_overhead(args.busy, LOCAL_CLUSTER_CONFIG)
        lines.append(f"- the local cluster's own process, two workers busy for {args.busy:g} s: "
                     f"{default:.1%} of a core with dask's defaults, {ours:.1%} with "
                     f"compare.analysis.sweep's settings")
    return lines


def _busy(seconds: float) -> float:
    """Pure Python work for `seconds` of wall time (holds the GIL, as the engine's step
    loop does between kernels)."""
    import time

    end = time.time() + seconds
    while time.time() < end:
        sum(i * i for i in range(10_000))
    return seconds


def cluster_overhead(seconds: float, config: dict) -> float:
    """CPU-s per second of this process (a local cluster's scheduler, nannies and client)
    while two one-thread workers, started under `config`, run `seconds` of busy work."""
    import dask
    from dask.distributed import Client, LocalCluster

    with dask.config.set(config):
        cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                               dashboard_address=None)
    client = Client(cluster)
    try:
        client.gather([client.submit(_busy, 1.0, pure=False) for _ in range(2)])  # started
        t0 = os.times()
        client.gather([client.submit(_busy, seconds, pure=False) for _ in range(2)])
        t1 = os.times()
    finally:
        client.close()
        cluster.close()
    return (t1.user + t1.system - t0.user - t0.system) / (t1.elapsed - t0.elapsed)


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m reports.benchmarks.cluster_env",
                                description=__doc__.split("\n\n")[0])
    p.add_argument("--scene", default="paper")
    p.add_argument("--N0", type=int, default=None, help="primaries (default: the scene's)")
    p.add_argument("--start", type=int, default=200, help="steps run before the window")
    p.add_argument("--steps", type=int, default=800, help="steps measured")
    p.add_argument("--repeats", type=int, default=3, help="alternating pairs of processes")
    p.add_argument("--busy", type=float, default=20.0,
                   help="seconds of busy work per worker for the cluster's own CPU (0: skip)")
    p.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    return p


def main(out_dir=None, argv: list[str] | None = None) -> list[str]:
    args = _parser().parse_args([] if argv is None else argv)
    if args.child:
        print(json.dumps(child(args.scene, args.start, args.steps, args.N0)), flush=True)
        return []
    lines = measure(args)
    print("\n".join(lines), flush=True)
    if out_dir is not None:
        from pathlib import Path

        from compare.base.io import write_text

        write_text(Path(out_dir) / "cluster_env.md", "\n".join(lines) + "\n")
    return lines


if __name__ == "__main__":
    main(argv=sys.argv[1:])
