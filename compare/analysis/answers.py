"""The answers of a run: each particle realization's alpha_inf and tau_inf with their errors
and steady window (the attributes its file carries), and the lines `compare run` ends with,
alpha_inf and tau_inf per model rounded to their standard errors."""

from __future__ import annotations

import warnings
from pathlib import Path

from compare.base.scene import Scene

__all__ = ["realization_answer", "answers", "alpha_of"]


def realization_answer(ds, scene: Scene) -> dict:
    """The attributes a particle realization's file carries: its alpha_inf and tau_inf with
    their errors (`compare.analysis.observables.relaxation`), its steady window and whether it found
    one (a run without one warns, `NotSteadyWarning`)."""
    from compare.analysis import observables as ob
    from compare.base import names

    a, a_se, tau, tau_se, win = ob.relaxation(ds[names.TIME].values,
                                              ds[names.MEAN_SIZE].values,
                                              window=scene.run.window)
    return {"alpha_inf": float(a), "alpha_inf_se": float(a_se), "tau_inf": float(tau),
            "tau_inf_se": float(tau_se), "steady_window_start": float(win.start),
            "steady_window_end": float(win.end), "steady": int(win.steady)}


def answers(paths, scene: Scene) -> list[str]:
    """alpha_inf and tau_inf per model from the files `run_models` wrote or found, each
    rounded to its standard error (across realizations; of one, its own time average)."""
    from compare.analysis import observables as ob
    from compare.analysis.folder import read_result
    from compare.base import names

    runs = [read_result(p) for p in paths if Path(p).name.startswith("particle_")]
    meanfield = [read_result(p) for p in paths if Path(p).name.startswith("smoluchowski_")]
    lines = []
    if runs:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ob.NotSteadyWarning)
            stacked = ob.stack_realizations(runs)
            a = ob.alpha_inf(stacked, window=scene.run.window)
            tau = ob.tau_inf(stacked, window=scene.run.window)
        unsteady = sum(not int(r.attrs.get("steady", 1)) for r in runs)
        what = (f"not steady: {unsteady} of {len(runs)} realizations have no steady window "
                f"(run longer)" if unsteady or not a.steady else "")
        lines.append(f"particle model ({len(runs)} realization{'s' * (len(runs) > 1)}): "
                     f"alpha_inf = {a}, tau_inf = {tau}" + (f"; {what}" if what else ""))
    for ds in meanfield:
        steady = bool(int(ds.attrs.get("steady", 1)))
        if not steady:
            lines.append("mean field: no steady state (alpha_inf and tau_inf are nan)")
            continue
        a = ob.Estimate(float(ds.attrs[names.ALPHA_INF]), 0.0, 1, deterministic=True)
        tau = ob.Estimate(float(ds.attrs["tau_inf"]), 0.0, 1, deterministic=True)
        lines.append(f"mean field: alpha_inf = {a}, tau_inf = {tau}")
    return lines


def alpha_of(ds, scene: Scene) -> float:
    """One realization's alpha_inf, quietly where it is not steady."""
    from compare.analysis import observables as ob

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ob.NotSteadyWarning)
        return ob.alpha_inf(ds, window=scene.run.window).value
