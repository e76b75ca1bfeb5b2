"""`solve(scene)`: the mean-field run of a scene, from N0 primaries to the steady state."""

from __future__ import annotations

import math
import warnings
from typing import TYPE_CHECKING

import jax
import jax.numpy as jnp
import numpy as np

from compare.base import names
from compare.physics import shear as shear_laws

from .grid import is_auto
from .integrate import (
    DIFFRAX_SOLVERS,
    GridOverflowError,
    SolverError,
    check_result,
    run_system,
    size_coords,
    solver_name,
)
from .model import MeanFieldModel, auto_grids, build_model, given_size
from .version import version

if TYPE_CHECKING:
    import xarray as xr

__all__ = ["solve", "model_attrs", "version"]


def _observe(system, y):
    """[number, mass on grid, mass lost, mean size] of one state (concentrations)."""
    n = y[: system.K]
    N = n.sum()
    M = jnp.dot(system.x, n)
    return jnp.stack([N, M, y[system.K], jnp.where(N > 0, M / jnp.where(N > 0, N, 1.0),
                                                   jnp.nan)])


def model_attrs(model: MeanFieldModel) -> dict:
    """Dataset attrs describing the scene and the model (netCDF-safe types)."""
    scene = model.scene
    mf = scene.meanfield
    attrs = {
        names.ATTR_MODEL: "smoluchowski",
        names.ATTR_VERSION: version(),
        names.ATTR_SCENE: scene.to_json(),
        names.ATTR_SCENE_HASH: scene.content_hash(),
        "kernel": model.kernel_name,
        "closure": model.closure.name,
        "grid": model.grid.kind,
        "n_pivots": int(model.grid.K),
        "max_size": int(model.grid.max_size),
        "max_size_setting": str(mf.max_size),
        "grid_extensions": 0,
        "rtol": float(mf.rtol),
        "atol": float(mf.atol),
    }
    for k, v in model.closure.info.items():
        if k != "closure":
            attrs[k] = v
    if mf.collision_efficiency != 1.0:
        attrs["collision_efficiency"] = float(mf.collision_efficiency)
    return attrs


def solve(scene, *, t_end=None, closure=None, kernel=None, grid=None, law=None, solver=None,
          snapshots=101, steady_limit=None, strict=False, progress=False) -> xr.Dataset:
    """Integrate the scene's mean-field model from N0 / a0 aggregates of size a0.

    The output time grid is run.output_interval up to t_end (default run.t_end); the full
    size distribution is stored at `snapshots` times. The integration goes on past t_end
    until the steady state, at most to `steady_limit` (default 100 t_end): the relative
    rate of change must fall below rtol per elapsed time, ||dn/dt|| t <= atol + rtol ||n||
    (diffrax's steady-state event without the factor t, which would make slowly relaxing
    scenes run for ever), so that

    - alpha_inf (Eq. 25) is <a> at the steady state (no running mean is needed: the ODE
      is smooth), and
    - tau_inf (Eq. 24) = int_0^T (1 - <a>/alpha_inf) dt, integrated exactly with the
      solution (the state carries q = int <a> dt), T the steady time,

    both in attrs (with steady = 1), or alpha_inf = nan and steady = 0 when no steady
    state is reached (runaway growth, mass leaving the grid); final_mean_size and
    final_tau hold the same quantities at the last time (final_time) in every case.
    kernel / closure override meanfield.kernel / closure (names, or arrays and a
    `MeasuredClosure` from particle tallies); solver overrides meanfield.solver.

    Grid: `grid` if given, else meanfield.max_size. An integer is that grid's end: mass
    that passes it is booked as lost, with a warning (`GridOverflowError` when strict).
    "auto" starts at `grid.auto_max_size` and solves again on a grid AUTO_GROWTH times
    longer while more than rtol of the mass left it, up to `grid.max_size_cap`, where a
    loss is reported as above (runaway growth); attrs max_size (the end used),
    max_size_setting and grid_extensions say what happened. A kernel or closure given per
    size fixes the grid to its size.

    progress: True prints a line on stderr while the solve runs longer than a second (time
    reached, steps, mass on the grid; `progress.Progress`, which may also be given itself,
    e.g. with another stream or clock). The NDF integrator only; the result is the same.
    """
    name = scene.meanfield.closure if closure is None else closure
    if isinstance(name, str) and name == "first_passage" and scene.run.fragmentation:
        from .resolved_solve import solve_resolved

        parts = None
        if kernel is not None and not isinstance(kernel, str):
            from .resolved_solve import measured_parts

            parts, grid = measured_parts(scene, kernel, law=law)
        elif kernel is not None:
            scene = scene.updated({"meanfield.kernel": kernel})
        return solve_resolved(scene, t_end=t_end, grid=grid, law=law, snapshots=snapshots,
                              steady_limit=steady_limit, kernel=parts)
    reporter = _reporter(progress, scene)
    try:
        if grid is not None or not is_auto(scene):
            return solve_on_grid(scene, build_model(scene, kernel=kernel, closure=closure,
                                                    grid=grid, law=law),
                                 t_end=t_end, solver=solver, snapshots=snapshots,
                                 steady_limit=steady_limit, strict=strict, reporter=reporter)
        if law is None:
            law = shear_laws.shear_law(scene)
        return on_auto_grids(lambda g, tol: solve_on_grid(
            scene, build_model(scene, kernel=kernel, closure=closure, grid=g, law=law),
            t_end=t_end, solver=solver, snapshots=snapshots, steady_limit=steady_limit,
            strict=strict, tolerance=tol, reporter=reporter),
            scene, kernel=kernel, closure=closure, law=law)
    finally:
        if reporter is not None:
            reporter.close()


def _reporter(progress, scene):
    """The `Progress` of a solve (started now), or None."""
    if progress is None or progress is False:
        return None
    from .progress import Progress

    reporter = progress if isinstance(progress, Progress) else Progress(
        f"mean field {scene.name}")
    return reporter.start()


def on_auto_grids(attempt, scene, *, kernel, closure, law):
    """Run attempt(grid, tolerance) on the automatic grids until no more than the
    tolerance (rtol of the mass) leaves the grid; the last attempt's warnings are re-issued,
    the earlier ones dropped. An attempt returns a Dataset whose attrs hold mass_left_grid
    (1: the grid was too short)."""
    grids = list(auto_grids(scene, kernel=kernel, closure=closure, law=law))
    fixed = given_size(kernel, closure) is not None
    tolerance = scene.meanfield.rtol * _total_mass(scene)
    for i, grid in enumerate(grids):
        last = i == len(grids) - 1
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            try:
                ds = attempt(grid, tolerance)
            except GridOverflowError:
                if last:
                    raise
                continue
        if ds.attrs.get("mass_left_grid", 0) and not last:
            continue
        break
    for w in caught:
        warnings.warn(w.message, w.category, stacklevel=3)
    if ds.attrs.get("mass_left_grid", 0) and not fixed:
        warnings.warn(f"scene {scene.name!r}: mass still leaves the automatic grid at its "
                      f"last end, {grid.max_size}, after {i} extensions (meanfield.grid = "
                      f"{scene.meanfield.grid!r}, N0 = {scene.particles.N0}): runaway growth "
                      f"(an integer meanfield.max_size goes further)", RuntimeWarning,
                      stacklevel=3)
    ds.attrs.update({"max_size_setting": "auto", "grid_extensions": i,
                     "max_size_cap": int(grids[-1].max_size)})
    return ds


def _total_mass(scene) -> float:
    """Total mass (primaries per l_f^3) of the scene's initial state."""
    return float(scene.particles.N0) / float(scene.flow.L) ** 3


STILL_RTOL = 1e-6    # the relative change of <a> and N over the last half that is steady


def steady_in_observables(n_half, n_end, x) -> bool:
    """Whether the number and the mean size changed by at most STILL_RTOL from half the
    limit to the limit. The integrator's steady test asks the whole state to change by
    less than rtol per elapsed time; a slow, steady leak of mass off the grid (a tail
    beyond max_size that the grid cannot hold, at 1e-9 of the mass, say) makes the whole
    distribution decay uniformly and never passes it, though alpha_inf and tau_inf are
    reached: these are the observables of Eqs. 23-25."""
    N1, N2 = float(n_half.sum()), float(n_end.sum())
    if not (N1 > 0 and N2 > 0):
        return False
    a1, a2 = float(n_half @ x) / N1, float(n_end @ x) / N2
    return abs(N2 / N1 - 1.0) <= STILL_RTOL and abs(a2 / a1 - 1.0) <= STILL_RTOL


def solve_on_grid(scene, model, *, t_end, solver, snapshots, steady_limit, strict,
                  tolerance=None, reporter=None) -> xr.Dataset:
    """`solve` on the model's grid (no extension); `steady_state` marches with it too."""
    mf = scene.meanfield
    run = scene.run
    solver = mf.solver if solver is None else solver
    t_end = float(run.t_end if t_end is None else t_end)
    limit = 100.0 * t_end if steady_limit is None else max(float(steady_limit), t_end)
    n_out = int(math.floor(t_end / run.output_interval + 1e-9)) + 1
    t_obs = np.arange(n_out) * run.output_interval
    if t_obs[-1] < t_end * (1 - 1e-12):
        t_obs = np.append(t_obs, t_end)
    t_snap = np.linspace(0.0, t_end, max(int(snapshots), 2))
    # the state at half the limit as well (NDF): a run that reaches the limit unsteady by
    # the integrator's test may still be steady in its observables
    # (`steady_in_observables`)
    t_half = 0.5 * limit
    halves = t_half > t_end and solver not in DIFFRAX_SOLVERS
    t_states = np.union1d(t_snap, [t_half]) if halves else t_snap
    grid = model.grid
    K = grid.K
    y0 = np.concatenate([model.n0, [0.0, 0.0]])
    if solver in DIFFRAX_SOLVERS:
        t_all = np.union1d(t_obs, t_states)
        res = run_system(model.system, grid, y0, t_all, rtol=mf.rtol, atol=mf.atol,
                         solver=solver, t_end=limit, steady=True)
        ys = np.asarray(res.ys)
        obs = np.stack([ys[:, :K].sum(1), ys[:, :K] @ grid.x, ys[:, K],
                        (ys[:, :K] @ grid.x) / ys[:, :K].sum(1)], 1)
        obs = obs[np.searchsorted(t_all, t_obs)]
        states = ys[np.searchsorted(t_all, t_states)]
    else:
        report = None if reporter is None else reporter.for_grid(
            grid.x, model.total_mass, limit, grid.max_size)
        res = run_system(model.system, grid, y0, t_states, rtol=mf.rtol, atol=mf.atol,
                         solver=solver, t_end=limit, t_obs=t_obs, observe=_observe,
                         steady=True, progress=report)
        jax.block_until_ready(res.ys)
        obs = np.asarray(res.obs)
        states = np.asarray(res.ys)
    snaps = states[np.searchsorted(t_states, t_snap)]
    y_half = states[np.searchsorted(t_states, t_half)] if halves else None
    status = int(res.status)
    if status < 0:
        raise SolverError(f"integration of scene {scene.name!r} stopped: status {status} at "
                          f"t = {float(res.t):.6g}")
    checks = check_result(res, grid, model.total_mass, mf.atol, strict=strict,
                          tolerance=tolerance)
    y_end = np.asarray(res.y)
    n_end = y_end[:K]
    steady = status == 2
    still = (not steady and y_half is not None
             and steady_in_observables(y_half[:K], n_end, grid.x))
    if still:
        warnings.warn(f"scene {scene.name!r}: steady in <a> and N only (each changed by less "
                      f"than {STILL_RTOL:g} over the last half of t = {float(res.t):.6g}; "
                      f"the distribution drifts by the mass leaving the grid)",
                      RuntimeWarning, stacklevel=3)
        steady = True
    N_end = n_end.sum()
    t_final = float(res.t)
    a_final = float(np.dot(grid.x, n_end) / N_end) if N_end > 0 else float("nan")
    tau_final = float(t_final - y_end[K + 1] / a_final)
    if steady and N_end > 0:
        alpha, tau = a_final, tau_final
    else:
        alpha = tau = float("nan")
        warnings.warn(f"scene {scene.name!r}: no steady state by t = {t_final:.6g} "
                      f"(alpha_inf and tau_inf are nan)", RuntimeWarning, stacklevel=3)
    V = model.box_volume
    import xarray as xr

    var = names.variable
    ds = xr.Dataset(
        {names.SIZE_SNAPSHOTS: var(names.SIZE_SNAPSHOTS, snaps[:, :K] * V),
         names.STEADY_DISTRIBUTION: var(names.STEADY_DISTRIBUTION, n_end * V,
                                        comment="the last state (the steady state where "
                                                "attrs steady = 1)"),
         names.N_AGGREGATES: var(names.N_AGGREGATES, obs[:, 0] * V),
         names.MEAN_SIZE: var(names.MEAN_SIZE, obs[:, 3]),
         names.TOTAL_NUMBER: var(names.TOTAL_NUMBER, obs[:, 0]),
         names.TOTAL_MASS: var(names.TOTAL_MASS, obs[:, 1]),
         names.MASS_LOST: var(names.MASS_LOST, obs[:, 2])},
        coords=size_coords(grid) | {names.SNAPSHOT_TIME: var(names.SNAPSHOT_TIME, t_snap),
                                    names.TIME: var(names.TIME, t_obs)})
    attrs = model_attrs(model)
    attrs.update({"alpha_inf": alpha, "tau_inf": tau, "steady": int(steady),
                  "steady_time": t_final if steady else float("nan"),
                  "steady_by": "observables" if still else "state" if steady else "none",
                  "final_time": t_final, "final_mean_size": a_final, "final_tau": tau_final,
                  "solver": solver_name(solver),
                  **{k: int(v) for k, v in res.stats.items()}, **checks})
    ds.attrs = attrs
    return ds

