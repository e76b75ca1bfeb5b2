"""Cost of the first-passage mean field (closure F4, size x shear) against the size-only
crossing closure (F3), on the `paper` scene, one thread each, measured in one run:

- warm solve: median CPU and wall time of `repeats` solves in one process (after one);
- first result: a new Python process imports, loads the scene and solves (wall time from
  outside, interpreter start included; the persistent caches as they are);
- the study's rows: the wall time the stored first_passage rows of reports/paper/points.csv
  took, summed, and over two workers.

    python -m reports.benchmarks.first_passage [--repeats 3]
"""

from __future__ import annotations

import argparse
import csv
import json
import subprocess
import sys
import time
from pathlib import Path

# every child: one thread per library (compare.base.threads.one_thread_env) and one core (XLA
# sizes its pool by the CPU affinity, compare.base.threads.pin_one_core)
WARM = """
from compare.base.threads import pin_one_core
pin_one_core()
import json, statistics, time, warnings
warnings.simplefilter("ignore")
import smoluchowski_model as sm
from compare.base.scene import load_scene
out = {}
for closure in ("formation_crossing", "first_passage"):
    scene = load_scene("paper").updated({"meanfield.closure": closure})
    ds = sm.solve(scene)
    cpu, wall = [], []
    for _ in range(REPEATS):
        t, c = time.perf_counter(), time.process_time()
        ds = sm.solve(scene)
        wall.append(time.perf_counter() - t)
        cpu.append(time.process_time() - c)
    out[closure] = dict(cpu_s=statistics.median(cpu), wall_s=statistics.median(wall),
                        alpha=ds.attrs["alpha_inf"])
print(json.dumps(out))
"""

FIRST = """
from compare.base.threads import pin_one_core
pin_one_core()
import json, warnings
warnings.simplefilter("ignore")
import smoluchowski_model as sm
from compare.base.scene import load_scene
ds = sm.solve(load_scene("paper").updated({"meanfield.closure": "CLOSURE"}))
print(json.dumps(dict(alpha=ds.attrs["alpha_inf"])))
"""


def _python(code: str) -> dict:
    from compare.base.threads import one_thread_env

    out = subprocess.run([sys.executable, "-c", code], env=one_thread_env(), capture_output=True,
                         text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def study_rows(points: Path) -> tuple[int, float]:
    """(rows, summed wall seconds) of the first_passage rows in a study's points.csv."""
    if not points.exists():
        return 0, 0.0
    with points.open() as f:
        rows = [r for r in csv.DictReader(f) if r["closure"] == "first_passage"]
    return len(rows), sum(float(r["wall_s"]) for r in rows)


def main(out_dir=None, repeats: int = 3) -> dict:
    warm = _python(WARM.replace("REPEATS", str(int(repeats))))
    first = {}
    for closure in ("formation_crossing", "first_passage"):
        t = time.perf_counter()
        _python(FIRST.replace("CLOSURE", closure))
        first[closure] = time.perf_counter() - t
    n, wall = study_rows(Path(__file__).resolve().parents[1] / "paper" / "points.csv")
    fc, fp = warm["formation_crossing"], warm["first_passage"]
    print(f"warm solve, paper scene, one thread (median of {repeats}): first_passage "
          f"{fp['cpu_s']:.2f} CPU-s ({fp['wall_s']:.2f} s wall), formation_crossing "
          f"{fc['cpu_s']:.2f} CPU-s: ratio {fp['cpu_s'] / fc['cpu_s']:.1f}x (target: "
          f"first_passage within 1 s)")
    print(f"first result in a new process: first_passage {first['first_passage']:.1f} s, "
          f"formation_crossing {first['formation_crossing']:.1f} s (target 10 s)")
    if n:
        print(f"study rows: {n} first_passage rows took {wall / 60:.1f} min of one worker, "
              f"{wall / 120:.1f} min on two (target 30 min on two cores)")
    return {"warm": warm, "first": first, "study_rows": n, "study_wall_s": wall}


if __name__ == "__main__":
    p = argparse.ArgumentParser(prog="python -m reports.benchmarks.first_passage",
                                description=__doc__)
    p.add_argument("--repeats", type=int, default=3)
    repeats = p.parse_args().repeats
    from reports.benchmarks import configure

    configure()
    main(repeats=repeats)
