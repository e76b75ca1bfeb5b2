"""The mean field's dt -> 0 limit: alpha_inf and tau_inf of the `paper` scene against the
break-up check interval run.dt, for the crossing closure (F3, no limit) and the first-passage
closure (F4), large-scale and erosion with the zeta-free threshold; F4 also at dt = 0 (the
continuous first passage). Rows are kept in dt_convergence.csv and computed only when
missing; the page is rendered from them.

    python -m reports.dt_convergence [--out reports/paper]
"""

from __future__ import annotations

import argparse
import csv
import math
import os
import warnings
from pathlib import Path

from compare.base.scene import load_scene

__all__ = ["main", "DTS", "VARIANTS", "CLOSURES_COMPARED", "planned_rows", "solve_row"]

DTS = (0.02, 0.01, 0.005, 0.0025, 0.00125, 0.000625)
VARIANTS = {"large_scale": {"aggregates.rule": "large_scale"},
            "erosion_zeta0": {"aggregates.rule": "erosion", "aggregates.zeta_threshold": 0.0}}
CLOSURES_COMPARED = ("formation_crossing", "first_passage", "first_passage_unswept")
# a label of CLOSURES_COMPARED -> (closure, scene changes): first_passage without the speed-up
# of settling aggregates (meanfield.sweeping = "off", the closure before it)
SETTINGS = {"formation_crossing": ("formation_crossing", {}),
            "first_passage": ("first_passage", {}),
            "first_passage_unswept": ("first_passage", {"meanfield.sweeping": "off"})}
FIELDS = ("variant", "closure", "dt", "alpha_inf", "tau_inf", "steady", "wall_s", "version")
CSV_NAME, PAGE_NAME = "dt_convergence.csv", "dt_convergence.md"


def solve_row(variant: str, closure: str, dt: float) -> dict:
    import time

    import smoluchowski_model as sm
    from reports.study.rows import code_version
    from smoluchowski_model.resolved_solve import solve_resolved

    name, changes = SETTINGS[closure]
    scene = load_scene("paper").updated({**VARIANTS[variant], "meanfield.closure": name,
                                         "run.dt": dt if dt > 0 else 0.01, **changes})
    start = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        ds = solve_resolved(scene, dt=dt) if name == "first_passage" else sm.solve(scene)
    steady = int(ds.attrs["steady"])
    # not steady by the solver's criterion: the values at its last time (100 t_end)
    alpha = ds.attrs["alpha_inf"] if steady else ds.attrs["final_mean_size"]
    tau = ds.attrs["tau_inf"] if steady else ds.attrs["final_tau"]
    return {"variant": variant, "closure": closure, "dt": dt,
            "alpha_inf": float(alpha), "tau_inf": float(tau),
            "steady": steady, "wall_s": time.perf_counter() - start,
            "version": code_version()}


def planned_rows():
    for variant in VARIANTS:
        for closure in CLOSURES_COMPARED:
            for dt in DTS + ((0.0,) if closure.startswith("first_passage") else ()):
                yield variant, closure, dt


def _read(path: Path) -> dict:
    if not path.exists():
        return {}
    with path.open() as f:
        rows = list(csv.DictReader(f))
    return {(r["variant"], r["closure"], float(r["dt"])): r for r in rows}


def _write(path: Path, rows: dict) -> None:
    tmp = path.with_suffix(".tmp")
    with tmp.open("w", newline="") as f:
        w = csv.DictWriter(f, FIELDS)
        w.writeheader()
        for key in planned_rows():
            if key in rows:
                w.writerow({k: rows[key][k] for k in FIELDS})
    os.replace(tmp, path)


def fill(out: Path, progress=print) -> dict:
    """Compute the missing rows (each written as soon as it is done)."""
    path = out / CSV_NAME
    rows = _read(path)
    for key in planned_rows():
        if key in rows:
            continue
        rows[key] = {k: str(v) for k, v in solve_row(*key).items()}
        _write(path, rows)
        progress(f"{key[0]}, {key[1]}, dt = {key[2]:g}: alpha_inf "
                 f"{float(rows[key]['alpha_inf']):.4g}")
    return rows


def render(out: Path, rows: dict) -> Path:
    lines = ["# The mean field's dt -> 0 limit", "",
             "Scene `paper` (gamma 8, N0 1e5, df 2, W1 0.1, kernel `ghost`), run.dt the "
             "break-up check interval; `first_passage` at dt = 0 is the continuous first "
             "passage; `first_passage_unswept` is it without the speed-up of settling "
             "aggregates (meanfield.sweeping = \"off\"). Regenerate: "
             "`python -m reports.dt_convergence` (rows in "
             f"`{CSV_NAME}`, computed only where missing).", ""]
    for variant in VARIANTS:
        for q in ("alpha_inf", "tau_inf"):
            lines += [f"## {variant}: {q}", "",
                      "| closure | " + " | ".join(f"{d:g}" for d in DTS) + " | 0 |",
                      "|---|" + "---|" * (len(DTS) + 1)]
            for closure in CLOSURES_COMPARED:
                cells = []
                for dt in DTS + (0.0,):
                    r = rows.get((variant, closure, dt))
                    v = float(r[q]) if r else math.nan
                    mark = "*" if r and r["steady"] in ("0", 0) else ""
                    cells.append("-" if not math.isfinite(v) else f"{v:.4g}{mark}")
                lines.append(f"| {closure} | " + " | ".join(cells) + " |")
            lines.append("")
            for closure in CLOSURES_COMPARED:
                vals = [float(rows[(variant, closure, d)][q])
                        if (variant, closure, d) in rows else math.nan for d in DTS]
                steps = [f"{b / a - 1:+.1%}" for a, b in zip(vals, vals[1:])]
                lines.append(f"- {closure}: change per halving of dt " + ", ".join(steps))
            lines.append("")
    if any(r["steady"] in ("0", 0) for r in rows.values()):
        lines += ["\\* not steady by the solver's criterion (the mean size still drifts by more "
                  "than its tolerance over the last half of the run): the value at its last "
                  "time, 100 t_end.", ""]
    versions = sorted({r["version"] for r in rows.values()})
    lines.append("Computed at " + ", ".join(f"`{v}`" for v in versions) + ".")
    path = out / PAGE_NAME
    path.write_text("\n".join(lines) + "\n")
    return path


def main(out_dir: str | Path = "reports/paper") -> Path:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    return render(out, fill(out))


if __name__ == "__main__":
    p = argparse.ArgumentParser(prog="python -m reports.dt_convergence", description=__doc__)
    p.add_argument("--out", default="reports/paper", help="folder (default: reports/paper)")
    out = p.parse_args().out
    from compare.base.threads import set_wait_policy
    from smoluchowski_model.cache import enable_compilation_cache

    set_wait_policy()                 # this entry point's settings, before any work
    enable_compilation_cache()
    print(f"wrote {main(out)}")
