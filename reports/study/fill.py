"""Filling the study: the rows not done yet, one dask task each, each stored when it ends."""

from __future__ import annotations

import datetime as _dt
import json
import time
from pathlib import Path

import numpy as np

from reports.study.definition import (
    GROUPS,
    Study,
)
from reports.study.rows import compute_row
from reports.study.store import (
    Store,
)


# ------------------------------------------------------------------------------- fill
def fill(study: Study, *, folder: Path | None = None, workers: int | None = None,
         scheduler: str | None = None, limit: int | None = None, only: tuple = (),
         models: tuple = ("meanfield", "particle"), local: bool = False,
         progress: bool = True) -> dict:
    """Compute the study's missing rows (at most `limit`, of the groups `only`) and add
    each to the data as it finishes. Returns {"planned", "present", "computed", "failed"}."""
    from compare.analysis.cluster import compute

    store = Store(folder or study.folder)
    bad = sorted(set(only) - set(GROUPS))
    if bad:
        raise ValueError(f"group {bad[0]!r} is unknown: must be one of " + ", ".join(GROUPS))
    planned = study.rows(only=tuple(only), models=tuple(models))
    done = store.done()
    todo = [r for r in planned if r.key not in done]
    if limit is not None:
        todo = todo[: max(0, int(limit))]
    say = print if progress else (lambda *a, **k: None)
    present = sum(r.key in done for r in planned)
    say(f"study {study.name}: {len(planned)} rows planned"
        f"{' in ' + ', '.join(only) if only else ''}, {present} present, computing "
        f"{len(todo)} -> {store.folder}", flush=True)
    calls = [(json.dumps({"model": r.model, "scene": r.scene.to_json(), "seed": r.seed,
                          "checkpoint": r.checkpoint}),) for r in todo]
    start = time.perf_counter()
    computed, failed = 0, []
    for i, result, exc in compute(compute_row, calls, keys=[r.key for r in todo],
                                  scheduler=scheduler, workers=workers, local=local):
        r = todo[i]
        if exc is not None:
            failed.append((r.key, f"{type(exc).__name__}: {exc}"))
            say(f"  FAILED {r.label()} ({r.key}): {type(exc).__name__}: {exc}", flush=True)
            continue
        measured, summary = result
        row = {**r.static(), **measured,
               "finished": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")}
        store.add([(row, summary)])
        if r.checkpoint:
            Path(r.checkpoint).unlink(missing_ok=True)
        computed += 1
        say(f"  [{computed + len(failed)}/{len(todo)}] {r.label()}: alpha_inf "
            f"{row['alpha_inf']:.4g}, tau_inf {row['tau_inf']:.4g}"
            f"{'' if row['steady'] else ' (not steady)'}, {row['wall_s']:.0f} s; "
            f"{time.perf_counter() - start:.0f} s so far", flush=True)
    if failed:
        say(f"study {study.name}: {len(failed)} rows failed (left missing, retried by the "
            f"next fill)", flush=True)
    return {"planned": len(planned), "present": present, "computed": computed,
            "failed": failed}


def status(study: Study, folder: Path | None = None) -> list[str]:
    """Rows present against planned, per group and model, and the time the missing ones
    will take (`time_left`)."""
    store = Store(folder or study.folder)
    done = store.done()
    lines = []
    for group, _, _ in study.groups:
        for model in ("meanfield", "particle"):
            keys = [r.key for r in study.rows(only=(group,), models=(model,))]
            lines.append(f"{group:<6} {model:<10} {sum(k in done for k in keys):>4} of "
                         f"{len(keys)}")
    everything = study.rows()
    lines.append(f"all    rows       {sum(r.key in done for r in everything):>4} of "
                 f"{len(everything)}")
    todo = [r for r in everything if r.key not in done]
    if todo:
        lines.append(time_left(study, store.rows(), todo))
    return lines


def time_left(study: Study, rows: dict[str, dict], todo: list) -> str:
    """The missing rows' cost at the computed rows' median wall time (runs not resumed from a
    checkpoint): per model, and for particles per (N0, df, dt, W1, t_end), where the cost
    changes. A class with no computed row yet is scaled by t_end from the same class at
    another t_end, or else from the base point's median by N0 t_end / dt (so an unmeasured
    df counts as df's base value: a lower bound where df is lower)."""
    b = study.base
    walls: dict = {}                      # (N0, df, dt, W1) -> {t_end: [wall_s, ...]}
    mf_walls = []
    for row in rows.values():
        if not np.isfinite(row["wall_s"]) or row.get("resumed"):
            continue                      # a resumed run's wall time is its last part's
        if row["model"] == "particle":
            k = (row["N0"], row["df"], row["dt"], row["W1"])
            walls.setdefault(k, {}).setdefault(row["t_end"], []).append(row["wall_s"])
        else:
            mf_walls.append(row["wall_s"])
    med = {k: {t: float(np.median(v)) for t, v in byt.items()} for k, byt in walls.items()}
    mf_med = float(np.median(mf_walls)) if mf_walls else 0.0
    base = med.get((b.particles.N0, b.aggregates.df, b.run.dt, b.particles.W1), {}).get(
        b.run.t_end)
    total, scaled, stretched, unknown = 0.0, 0, 0, 0
    for r in todo:
        if r.model != "particle":
            total += mf_med
            continue
        s = r.scene
        t_end = s.run.t_end
        byt = med.get((s.particles.N0, s.aggregates.df, s.run.dt, s.particles.W1), {})
        if t_end in byt:
            total += byt[t_end]
        elif byt:
            t_near = min(byt, key=lambda t: abs(t - t_end))
            total += byt[t_near] * t_end / t_near
            stretched += 1
        elif base is not None:
            total += (base * s.particles.N0 / b.particles.N0 * b.run.dt / s.run.dt
                      * t_end / b.run.t_end)
            scaled += 1
        else:
            unknown += 1
    n_part = sum(r.model == "particle" for r in todo)
    note = f"; {stretched} scaled by t_end from their class" if stretched else ""
    note += f"; {scaled} scaled from the base point" if scaled else ""
    note += f"; {unknown} with no estimate" if unknown else ""
    return (f"left   {len(todo)} rows ({n_part} particle): about {total / 3600:.1f} h of one "
            f"worker at the computed rows' median wall time per N0, df, dt, W1 and t_end{note}")
