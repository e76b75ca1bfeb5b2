"""Start-up cost of the mean field: a first result in a new process, a new gamma in a warm one.

    python -m reports.benchmarks.smoluchowski_startup [--repeats 3] [--root DIR] [--json F]

- first result: a new Python process imports `smoluchowski_model`, loads the `paper` scene
  and solves it (wall time from outside, interpreter start included); once with an empty
  cache directory (AGGFRAG_CACHE_DIR: the persistent caches cold) and `repeats` times with
  the caches it left (median);
- new gamma: one process solves the paper scene, then each of a few new gammas (median
  over them): gamma 8.5, 8.75, 9 share the base point's grid shape (96 pivots), the
  paper's own sweep values 4, 6, 10, 12 need two more shapes (80 and 112 pivots).

`--root` runs the same measurement on another source tree (e.g. a worktree of an earlier
commit), so before and after are measured on the same machine at the same time. On a
shared machine the wall times move by factors of 2 to 4 with the neighbours' load: the CPU
times (process time of the new process, or of the solve) are reported beside them.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

FIRST = """
import time, json
t0, c0 = time.perf_counter(), time.process_time()
import smoluchowski_model as sm
from compare.base.scene import load_scene
sm.enable_compilation_cache()
t1, c1 = time.perf_counter(), time.process_time()
ds = sm.solve(load_scene("paper"))
t2, c2 = time.perf_counter(), time.process_time()
print(json.dumps(dict(import_s=t1 - t0, solve_s=t2 - t1, import_cpu_s=c1 - c0,
                      solve_cpu_s=c2 - c1, alpha=ds.attrs["alpha_inf"])))
"""

WARM = """
import time, json, warnings
import smoluchowski_model as sm
from compare.base.scene import load_scene
sm.enable_compilation_cache()
base = load_scene("paper")
sm.solve(base)
out = {}
for g in GAMMAS:
    t, c = time.perf_counter(), time.process_time()
    ds = sm.solve(base.updated({"aggregates.gamma": g}))
    out[repr(g)] = dict(s=time.perf_counter() - t, cpu_s=time.process_time() - c,
                        alpha=ds.attrs["alpha_inf"], pivots=int(ds.attrs["n_pivots"]))
t, c = time.perf_counter(), time.process_time()
sm.solve(base)
out["again"] = dict(s=time.perf_counter() - t, cpu_s=time.process_time() - c)
print(json.dumps(out))
"""

SAME_SHAPE = (8.5, 8.75, 9.0)
SWEEP = (4.0, 6.0, 10.0, 12.0)


def _run(code: str, root: Path, env: dict) -> tuple[float, dict]:
    """(wall time, printed JSON + the process's CPU time "cpu_s") of `code` in a new process."""
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t = time.perf_counter()
    res = subprocess.run([sys.executable, "-c", code], cwd=root, env=env, capture_output=True,
                         text=True, check=True)
    wall = time.perf_counter() - t
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    out = json.loads(res.stdout.strip().splitlines()[-1])
    out["cpu_s"] = (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)
    return wall, out


def measure(root: Path, repeats: int = 3) -> dict:
    root = Path(root).resolve()
    cache = Path(tempfile.mkdtemp(prefix="aggfrag-cache-"))
    env = {**os.environ, "AGGFRAG_CACHE_DIR": str(cache), "PYTHONPATH": str(root)}
    env.pop("JAX_COMPILATION_CACHE_DIR", None)
    cold_wall, cold = _run(FIRST, root, env)
    firsts = [_run(FIRST, root, env) for _ in range(repeats)]
    out = {"root": str(root), "load": os.getloadavg(),
           "first_cold_s": cold_wall, "first_cold": cold,
           "first_s": statistics.median(w for w, _ in firsts),
           "first_cpu_s": statistics.median(d["cpu_s"] for _, d in firsts),
           "first": [dict(wall_s=w, **d) for w, d in firsts]}
    # the sweep twice: new pivot counts compile in the first process, load in the second
    for name, gammas in (("same_shape", SAME_SHAPE), ("sweep", SWEEP), ("sweep_again", SWEEP)):
        _, d = _run(WARM.replace("GAMMAS", repr(gammas)), root, env)
        out[name] = d
        out[name + "_median_s"] = statistics.median(d[repr(g)]["s"] for g in gammas)
        out[name + "_median_cpu_s"] = statistics.median(d[repr(g)]["cpu_s"] for g in gammas)
    out["load_end"] = os.getloadavg()
    shutil.rmtree(cache, ignore_errors=True)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--root", default=".")
    ap.add_argument("--json", default=None, help="write the numbers here")
    args = ap.parse_args(argv)
    out = measure(Path(args.root), args.repeats)
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1))
    print(f"{out['root']} (load {out['load'][0]:.1f} .. {out['load_end'][0]:.1f})")
    print(f"  first result, new process: cold caches {out['first_cold_s']:.1f} s "
          f"(CPU {out['first_cold']['cpu_s']:.1f} s), warm caches {out['first_s']:.1f} s, "
          f"CPU {out['first_cpu_s']:.1f} s (medians of {args.repeats}; "
          + ", ".join(f"{f['wall_s']:.1f}/{f['cpu_s']:.1f}" for f in out["first"]) + ")")
    for name in ("same_shape", "sweep", "sweep_again"):
        d = out[name]
        print(f"  new gamma, warm process ({name}): median {out[name + '_median_s']:.2f} s, "
              f"CPU {out[name + '_median_cpu_s']:.2f} s ("
              + ", ".join(f"gamma {k} {v['s']:.2f}/{v['cpu_s']:.2f} s [{v['pivots']}]"
                          for k, v in d.items() if isinstance(v, dict) and k != "again")
              + f"; the base again {d['again']['s']:.2f}/{d['again']['cpu_s']:.2f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
