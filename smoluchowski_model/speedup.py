"""The first-passage speed-up of settling aggregates for a scene's flow
(`compare.physics.sweeping`), the table the size x shear closure scales each size's S
process by (meanfield.sweeping = "passage").

The table depends on the flow alone, and only through its shape: kmax2, beta and
mean_shear tau_f, with the settling speed in units of L / tau_f; and on the check interval,
weakly: at the paper's flow g(4.8) is 1.62 with checks every 0.01 tau_f and 1.68 every
0.0025 (the rough part of S that a finer check sees). It is made at the two check intervals
MC_DTS and taken at run.dt linearly in sqrt(dt) between them (`speedup_for`; below the
finer one on to dt = 0, above the coarser one held at its value). The flow of the shipped
scenes (`paper`, `quick`) has its tables in speedup_tables.json, made by

    python -m smoluchowski_model.speedup

(MC_PATHS paths per speed in each of MC_FLOWS independent flows for MC_TIMES tau_f: about
4 and 10 minutes on one core); any other flow's are computed once, smaller (COMPUTED_PATHS
in COMPUTED_FLOWS flows for COMPUTED_TIMES: about 1.5 minutes), and kept on disk
(`cache.table`).
"""

from __future__ import annotations

import functools
import json
import warnings
from pathlib import Path

import numpy as np

from compare.physics import shear as shear_laws
from compare.physics import sweeping

from .cache import source_hash, table

__all__ = ["speedup_table", "speedup_for", "shipped_table", "flow_key", "SHIPPED", "MC_DTS",
           "MC_PATHS", "MC_TIMES", "MC_FLOWS", "COMPUTED_PATHS", "COMPUTED_TIMES",
           "COMPUTED_FLOWS"]

SHIPPED = Path(__file__).with_name("speedup_tables.json")
MC_DTS = (0.01, 0.0025)   # the check intervals of the Monte Carlo, x tau_f
MC_TIMES = {0.01: 100.0, 0.0025: 50.0}   # its length at each, x tau_f (shipped tables)
MC_PATHS = 500            # paths per settling speed and flow (shipped tables) ...
MC_FLOWS = 4              # ... in this many independent flows
# a flow without a shipped table: a quarter of the paths for half the time (about 1.5 min
# on one core for both check intervals; 2 to 4 % sampling error on g instead of 1 to 2 %)
COMPUTED_PATHS = 250
COMPUTED_TIMES = {0.01: 50.0, 0.0025: 25.0}
COMPUTED_FLOWS = 2


def flow_key(scene, dt: float, *, shipped: bool = True) -> dict:
    """What a table depends on: the flow's shape, the check interval, and the Monte
    Carlo's code and size (the shipped tables' or the smaller one of a computed table)."""
    f = scene.flow
    paths, time, flows = (MC_PATHS, MC_TIMES[dt], MC_FLOWS) if shipped else \
        (COMPUTED_PATHS, COMPUTED_TIMES[dt], COMPUTED_FLOWS)
    return {"kmax2": int(f.kmax2), "beta": float(f.beta),
            "mean_shear_tau_f": float(f.mean_shear) * float(f.tau_f), "dt": float(dt),
            "paths": paths, "time": time, "flows": flows,
            "source": source_hash("compare.physics.sweeping", "compare.physics.modes")}


def _compute(scene, dt: float, *, shipped: bool = True) -> dict:
    modes = shear_laws.flow_modes(scene)
    law = shear_laws.shear_law(scene)
    tau_f = float(scene.flow.tau_f)
    key = flow_key(scene, dt, shipped=shipped)
    W, g, hits = sweeping.passage_speedup(modes, law, dt * tau_f, n_paths=key["paths"],
                                          t_total=key["time"], n_flows=key["flows"])
    return {"W": W * tau_f / float(scene.flow.L), "g": g, "passages": hits}


def shipped_table(key: dict):
    """(W, g) of the table in speedup_tables.json made for `key`, or None."""
    if not SHIPPED.exists():
        return None
    for entry in _entries(SHIPPED.stat().st_mtime_ns):
        if entry["key"] == key:
            return np.asarray(entry["W"], float), np.asarray(entry["g"], float)
    return None


@functools.lru_cache(maxsize=4)
def _entries(mtime_ns: int) -> list:
    """The shipped file's entries, read once per version of the file."""
    return json.loads(SHIPPED.read_text())


def speedup_table(scene, dt: float = MC_DTS[0]):
    """(W [n] in units of L / tau_f, g [n]): the flow's first-passage speed-up table at the
    check interval dt (one of MC_DTS, x tau_f), the shipped one where the flow has one,
    else computed once (a warning says so) and kept."""
    found = shipped_table(flow_key(scene, dt))
    if found is not None:
        return found

    def compute():
        warnings.warn("computing the first-passage speed-up of settling aggregates for this "
                      f"flow at checks every {dt:g} tau_f (a Monte Carlo of its modes, once "
                      "per flow: about a minute; meanfield.sweeping = 'off' or 'integral' "
                      "skips it)", RuntimeWarning, stacklevel=4)
        return _compute(scene, dt, shipped=False)

    t = table("passage_speedup", flow_key(scene, dt, shipped=False), compute)
    return np.asarray(t["W"], float), np.asarray(t["g"], float)


def speedup_for(scene, W, dt: float | None = None) -> np.ndarray:
    """g at the settling speeds W of the scene's aggregates, checked every dt (default
    run.dt): each table's `sweeping.speedup_at`, taken linearly in sqrt(dt) between the
    two check intervals (module docstring)."""
    dt = float(scene.run.dt if dt is None else dt) / float(scene.flow.tau_f)
    scale = float(scene.flow.L) / float(scene.flow.tau_f)
    coarse, fine = MC_DTS
    g = [sweeping.speedup_at(Wt * scale, gt, W)
         for Wt, gt in (speedup_table(scene, coarse), speedup_table(scene, fine))]
    u = (np.sqrt(min(max(dt, 0.0), coarse)) - np.sqrt(fine)) / (np.sqrt(coarse) - np.sqrt(fine))
    return g[1] + u * (g[0] - g[1])


def main(argv=None) -> int:
    """Write speedup_tables.json: the tables of the shipped scenes' flow at the check
    intervals given (default every one of MC_DTS), keeping the others there."""
    import argparse

    from compare.base.scene import load_scene

    p = argparse.ArgumentParser(prog="python -m smoluchowski_model.speedup",
                                description=main.__doc__.splitlines()[0])
    p.add_argument("--dt", type=float, action="append", choices=MC_DTS)
    dts = p.parse_args(argv).dt or list(MC_DTS)
    scene = load_scene("paper")
    entries = json.loads(SHIPPED.read_text()) if SHIPPED.exists() else []
    for dt in dts:
        t = _compute(scene, dt)
        key = flow_key(scene, dt)
        entries = [e for e in entries if e["key"] != key]
        entries.append({"key": key, "W": t["W"].tolist(), "g": t["g"].tolist(),
                        "passages": np.asarray(t["passages"]).astype(int).tolist(),
                        "levels": list(sweeping.LEVELS)})
        SHIPPED.write_text(json.dumps(entries, indent=1) + "\n")
        print(f"wrote {SHIPPED} (dt {dt:g}): g = {np.round(t['g'], 3).tolist()}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
