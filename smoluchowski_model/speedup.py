"""The first-passage speed-up of settling aggregates for a scene's flow
(`compare.physics.sweeping`), the table the size x shear closure scales each size's S
process by (meanfield.sweeping = "passage").

The table depends on the flow alone, and only through its shape: kmax2, beta and
mean_shear tau_f, with the settling speed in units of L / tau_f. The flow of the shipped
scenes (`paper`, `quick`) has its table in speedup_tables.json, made by

    python -m smoluchowski_model.speedup

(MC_PATHS paths per speed for MC_TIME tau_f, checks every MC_DT tau_f: about 4 minutes on
one core); any other flow's is computed once and kept on disk (`cache.table`).
"""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import numpy as np

from compare.physics import shear as shear_laws
from compare.physics import sweeping

from .cache import source_hash, table

__all__ = ["speedup_table", "speedup_for", "flow_key", "SHIPPED", "MC_DT", "MC_PATHS",
           "MC_TIME"]

SHIPPED = Path(__file__).with_name("speedup_tables.json")
MC_DT = 0.01          # the check interval of the Monte Carlo, x tau_f
MC_PATHS = 2000       # paths per settling speed
MC_TIME = 100.0       # x tau_f


def flow_key(scene) -> dict:
    """What the table depends on: the flow's shape, and the Monte Carlo's code and size."""
    f = scene.flow
    return {"kmax2": int(f.kmax2), "beta": float(f.beta),
            "mean_shear_tau_f": float(f.mean_shear) * float(f.tau_f), "dt": MC_DT,
            "paths": MC_PATHS, "time": MC_TIME,
            "source": source_hash("compare.physics.sweeping", "compare.physics.modes")}


def _compute(scene) -> dict:
    modes = shear_laws.flow_modes(scene)
    law = shear_laws.shear_law(scene)
    tau_f = float(scene.flow.tau_f)
    W, g, hits = sweeping.passage_speedup(modes, law, MC_DT * tau_f, n_paths=MC_PATHS,
                                          t_total=MC_TIME)
    return {"W": W * tau_f / float(scene.flow.L), "g": g, "passages": hits}


def _shipped(key: dict):
    if not SHIPPED.exists():
        return None
    for entry in json.loads(SHIPPED.read_text()):
        if entry["key"] == key:
            return np.asarray(entry["W"], float), np.asarray(entry["g"], float)
    return None


def speedup_table(scene):
    """(W [n] in units of L / tau_f, g [n]): the flow's first-passage speed-up table, the
    shipped one where the flow has one, else computed once (a warning says so) and kept."""
    key = flow_key(scene)
    found = _shipped(key)
    if found is not None:
        return found

    def compute():
        warnings.warn("computing the first-passage speed-up of settling aggregates for this "
                      "flow (a Monte Carlo of its modes, once per flow: a few minutes; "
                      "meanfield.sweeping = 'off' or 'integral' skips it)", RuntimeWarning,
                      stacklevel=4)
        return _compute(scene)

    t = table("passage_speedup", key, compute)
    return np.asarray(t["W"], float), np.asarray(t["g"], float)


def speedup_for(scene, W) -> np.ndarray:
    """g at the settling speeds W of the scene's aggregates (`sweeping.speedup_at`)."""
    Wt, g = speedup_table(scene)
    scale = float(scene.flow.L) / float(scene.flow.tau_f)
    return sweeping.speedup_at(Wt * scale, g, W)


def main() -> int:
    """Write speedup_tables.json: the table of the shipped scenes' flow."""
    from compare.base.scene import load_scene

    scene = load_scene("paper")
    t = _compute(scene)
    entry = {"key": flow_key(scene), "W": t["W"].tolist(), "g": t["g"].tolist(),
             "passages": np.asarray(t["passages"]).astype(int).tolist(),
             "levels": list(sweeping.LEVELS)}
    SHIPPED.write_text(json.dumps([entry], indent=1) + "\n")
    print(f"wrote {SHIPPED}: g = {np.round(t['g'], 3).tolist()}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
