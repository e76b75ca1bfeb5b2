"""One scene through both models: estimates, distributions on shared bins, verdicts."""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field

import numpy as np
import xarray as xr

from compare.analysis import agreement as agr
from compare.analysis import observables as ob
from compare.base import names
from compare.base.scene import Scene


@dataclass
class SceneComparison:
    scene: Scene
    particle: list[xr.Dataset]
    meanfield: xr.Dataset | None
    alpha_particle: ob.Estimate
    tau_particle: ob.Estimate
    alpha_meanfield: ob.Estimate | None
    tau_meanfield: ob.Estimate | None
    edges: np.ndarray
    dist_particle: np.ndarray          # mean number per box in each radius bin
    dist_meanfield: np.ndarray | None
    n_aggregates: float                # mean aggregates per box in the steady windows
    n_effective: float                 # independent aggregates behind dist_particle
    windows: list[ob.SteadyWindow] = field(default_factory=list)
    verdicts: list[agr.Verdict] = field(default_factory=list)

    def table(self) -> str:
        return agr.table(self.verdicts)


def particle_steady_counts(run: xr.Dataset, window: ob.SteadyWindow) -> tuple[np.ndarray, int]:
    """Mean counts per size over the steady window, and the number of snapshots used."""
    if names.SIZE_SNAPSHOTS in run:
        snaps = run[names.SIZE_SNAPSHOTS]
        t = snaps[names.SNAPSHOT_TIME].values
        sel = window.mask(t)
        if sel.sum() == 0:   # snapshots sparser than the window: take the last one
            sel = t == t.max()
        return snaps.values[sel].mean(axis=0), int(sel.sum())
    return run[names.STEADY_DISTRIBUTION].values, 1


def _statistical_inefficiency(y: np.ndarray, block: int) -> float:
    se = ob.block_standard_error(y, block)
    var = y.var()
    if not (se > 0 and var > 0):
        return 1.0
    return max(1.0, se**2 * y.size / var)


def compare_scene(scene: Scene, particle_runs: list[xr.Dataset],
                  meanfield: xr.Dataset | None, *, z_agree: float = 2.0,
                  min_aggregates: int = 30, n_boot: int = 2000) -> SceneComparison:
    """Estimates, shared-bin distributions and the verdict table for one scene."""
    stacked = ob.stack_realizations(particle_runs)
    t = stacked[names.TIME].values
    window = scene.run.window
    windows, counts, n_eff, n_agg = [], [], 0.0, []
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", ob.NotSteadyWarning)
        for run, y in zip(particle_runs, stacked[names.MEAN_SIZE].values):
            win = ob.steady_window(t, y, window=window)
            windows.append(win)
            c, _ = particle_steady_counts(run, win)
            counts.append(c)
            sel = win.mask(t)
            n_series = run[names.N_AGGREGATES].values[: t.size][sel]
            n_agg.append(n_series.mean())
            dt = np.median(np.diff(t))
            g = _statistical_inefficiency(y[sel], max(1, int(round(window / dt))))
            n_eff += n_series.mean() * max(1.0, sel.sum() / g)
    for w in caught:
        warnings.warn(w.message, w.category, stacklevel=2)
    alpha_p, tau_p = ob.alpha_inf(stacked), ob.tau_inf(stacked)
    size_max = max(len(c) for c in counts)
    if meanfield is not None:
        size_max = max(size_max, int(np.ceil(meanfield[names.SIZE].values.max())))
    edges = ob.radius_bins(scene.particles.r1, scene.aggregates.df, size_max)
    padded = np.zeros((len(counts), size_max))
    for i, c in enumerate(counts):
        padded[i, : len(c)] = c
    _, dist_p = ob.distribution_by_radius(padded.mean(axis=0), scene.particles.r1,
                                          scene.aggregates.df, edges)
    n_aggregates = float(np.mean(n_agg))
    comp = SceneComparison(scene, particle_runs, meanfield, alpha_p, tau_p, None, None,
                           edges, dist_p, None, n_aggregates, float(n_eff), windows)
    if meanfield is None:
        return comp
    alpha_m = ob.Estimate(float(meanfield.attrs["alpha_inf"]), 0.0, 1,
                          bool(meanfield.attrs.get("steady", True)), deterministic=True)
    tau_m = ob.Estimate(float(meanfield.attrs["tau_inf"]), 0.0, 1,
                        bool(meanfield.attrs.get("steady", True)), deterministic=True)
    # per size on a discrete grid, per pivot (the whole section) on a sectional one
    _, dist_m = ob.distribution_by_radius(meanfield[names.STEADY_DISTRIBUTION].values,
                                          scene.particles.r1, scene.aggregates.df, edges,
                                          sizes=meanfield[names.SIZE].values)
    comp.alpha_meanfield, comp.tau_meanfield, comp.dist_meanfield = alpha_m, tau_m, dist_m
    comp.verdicts = [
        agr.compare_scalars("alpha_inf", alpha_p, alpha_m, z_agree=z_agree,
                            n_aggregates=n_aggregates, min_aggregates=min_aggregates),
        agr.compare_scalars("tau_inf", tau_p, tau_m, z_agree=z_agree,
                            n_aggregates=n_aggregates, min_aggregates=min_aggregates),
    ]
    name = "steady distribution (radius bins)"
    if np.isfinite(dist_m).all() and dist_p.sum() > 0 and dist_m.sum() > 0:
        test = agr.compare_distributions(dist_p, dist_m, n_effective=n_eff, n_boot=n_boot,
                                         seed=scene.run.seed)
        comp.verdicts.append(agr.distribution_verdict(
            name, test, min_aggregates=min_aggregates, steady=all(w.steady for w in windows)))
    else:
        comp.verdicts.append(agr.Verdict(name, "", "", "", agr.UNDECIDED,
                                         "no steady mean-field distribution"))
    return comp
