"""`integrate`: the general discrete (or sectional) solver for user kernels and rates."""

from __future__ import annotations

import warnings
from typing import TYPE_CHECKING

import jax
import numpy as np

from compare.base import names
from compare.base.errors import MassBeyondGrid, ProjectError
from compare.base.scene import SOLVERS

from .closures import check_fragments, fragmentation_operator
from .grid import Grid, discrete_grid
from .kernels import kernel_parts
from .lowrank import kernel_tolerance
from .ndf import STATUS, ndf_solve
from .operators import build_system
from .solvers import DIFFRAX_SOLVERS

if TYPE_CHECKING:
    import xarray as xr

__all__ = ["integrate", "run_system", "GridOverflowError", "SolverError", "SOLVERS",
           "DIFFRAX_SOLVERS", "mass_left_threshold", "kernel_rank"]


class GridOverflowError(MassBeyondGrid):
    """Mass left the grid beyond the tolerance and strict=True was asked for."""


class SolverError(ProjectError, RuntimeError):
    """The time integration stopped before the end time, or its answer is not to be
    trusted (the message says what to change: the solver or its tolerance)."""


NEGATIVE_MASS = 1e-4   # fraction of the mass in negative concentrations that is flagged


def mass_left_threshold(grid: Grid, atol: float) -> float:
    """Lost mass above which a result is flagged: an atol-level concentration at the
    largest pivot."""
    return float(atol) * grid.max_size


def run_system(system, grid: Grid, y0, t_out, *, rtol, atol, solver=None, t_end=None,
               t_obs=None, observe=None, steady=False, first_step=None, progress=None):
    """Integrate a `System` with the named solver; returns the `NDFResult`.
    progress(t, steps, y): called while the NDF integrator runs (`ndf.ndf_solve`)."""
    solver = "auto" if solver is None else solver
    if solver not in SOLVERS:
        raise ValueError(f"solver = {solver!r} is unknown: must be one of "
                         + ", ".join(repr(s) for s in SOLVERS))
    mask = None
    if steady:
        mask = np.zeros(system.size)
        mask[: grid.K] = 1.0
    if solver in DIFFRAX_SOLVERS:
        if observe is not None:
            raise ValueError("the diffrax reference solvers return full states only")
        from .reference import diffrax_solve

        return diffrax_solve(system, y0, t_out, name=solver, rtol=rtol, atol=atol,
                             t_end=t_end, steady=steady)
    return ndf_solve(system, y0, t_out, rtol=rtol, atol=atol, t_end=t_end, t_obs=t_obs,
                     observe=observe, steady_mask=mask, first_step=first_step,
                     progress=progress)


def solver_name(solver) -> str:
    """The integrator a `meanfield.solver` value runs: "auto" (or None) is "ndf"."""
    return "ndf" if solver in (None, "auto") else solver


def _stats_attrs(result, solver):
    out = {"solver": solver_name(solver),
           "status": STATUS.get(int(result.status), str(int(result.status)))}
    for k, v in result.stats.items():
        out[k] = int(v)
    return out


def check_result(result, grid: Grid, M0: float, atol: float, *, strict: bool,
                 tolerance: float | None = None):
    """Warnings (or errors) for failed integration, lost mass and negative values.

    Lost mass is flagged above `mass_left_threshold`, or above `tolerance` (absolute) where
    that is larger (the automatic grid accepts rtol of the mass). Returns attrs: mass_lost
    (final), mass_left_grid (0/1), mass_error (relative, grid + lost against the start),
    min_concentration (relative to the largest).
    """
    status = int(result.status)
    if status < 0:
        raise SolverError(f"integration stopped: {STATUS.get(status, status)} at "
                          f"t = {float(result.t):.6g}")
    y = np.asarray(result.y)
    n = y[: grid.K]
    lost = float(y[grid.K])
    M = float(np.dot(grid.x, n))
    mass_error = abs(M + lost - M0) / M0 if M0 > 0 else 0.0
    threshold = mass_left_threshold(grid, atol)
    if tolerance is not None:
        threshold = max(threshold, float(tolerance))
    flagged = lost > threshold
    if flagged:
        msg = (f"mass {lost:.3g} ({lost / M0:.2%} of the total) left the grid beyond size "
               f"{grid.max_size}: the grid is too small for this problem (raise max_size, "
               f"or expect runaway growth)")
        if strict:
            raise GridOverflowError(msg)
        warnings.warn(msg, RuntimeWarning, stacklevel=3)
    ys = np.asarray(result.ys)[:, : grid.K]
    top = np.nanmax(np.abs(ys)) if ys.size else 1.0
    low = float(np.nanmin(ys)) if ys.size else 0.0
    # mass in negative concentrations: a step over a steep front with a loose tolerance
    # leaves some, and with a wide kernel they can hold up a spurious steady state
    states = np.concatenate([ys, n[None, :]]) if ys.size else n[None, :]
    negative = float(np.max(-(np.minimum(states, 0.0) @ grid.x))) / M0 if M0 > 0 else 0.0
    if negative > NEGATIVE_MASS:
        msg = (f"negative concentrations hold {negative:.2g} of the mass: the tolerance is "
               f"too loose for this problem (tighten rtol); the result may be wrong")
        if strict:
            raise SolverError(msg)
        warnings.warn(msg, RuntimeWarning, stacklevel=3)
    return {"mass_lost": lost, "mass_left_grid": int(flagged), "mass_error": mass_error,
            "min_concentration": low / top if top > 0 else 0.0, "negative_mass": negative}


def integrate(n0, kernel=None, *, rate=None, daughters=None, t_eval, rtol=1e-8, atol=None,
              solver=None, strict=False, grid=None) -> xr.Dataset:
    """Solve the Smoluchowski equation with fragmentation from n0 and return a Dataset.

    n0[k-1]: concentration of size k, k = 1..K (or of pivot k of `grid`). kernel: a (K, K)
    array, a function k(i, j) of size arrays, an analytic kernel of `kernels`, or None (no
    aggregation); an array or function is compressed on the discrete grid to separable
    factors within 1e-2 rtol of every entry, where it has a low rank (`lowrank.compress`;
    attrs kernel_rank, 0 where it stays dense). rate[k-1]: break-up rate of size k;
    daughters[k-1, n-1]: expected fragments of size k from one break-up of size n.
    t_eval: output times (from t = 0). atol: absolute tolerance (default 1e-12 max(n0)).
    solver: "auto"/"ndf" (the NDF integrator with analytic Jacobian and LU reuse),
    "kvaerno5" or "kencarp4" (diffrax). strict: raise `GridOverflowError` when mass leaves
    the grid (aggregates beyond the largest size) beyond atol level; otherwise the Dataset
    says so and a warning is given.
    """
    n0 = np.asarray(n0, dtype=float)
    if n0.ndim != 1 or n0.size < 1 or not np.all(np.isfinite(n0)) or np.any(n0 < 0):
        raise ValueError("n0 must be a 1-d array of finite, non-negative concentrations")
    grid = discrete_grid(n0.size) if grid is None else grid
    if grid.K != n0.size:
        raise ValueError(f"n0 has {n0.size} entries but the grid has {grid.K} pivots")
    t_eval = np.atleast_1d(np.asarray(t_eval, dtype=float))
    if t_eval.ndim != 1 or np.any(np.diff(t_eval) < 0) or t_eval[0] < 0:
        raise ValueError("t_eval must be non-decreasing times >= 0")
    atol = 1e-12 * float(n0.max()) if atol is None else float(atol)
    if atol <= 0:
        atol = 1e-300
    # an array or callable kernel is compressed to separable factors (well within rtol) on
    # the discrete grid, whose gain then takes O(r K log K); the sectional gain is a pair
    # list whatever the rank, so there the kernel stays as given
    tol = kernel_tolerance(rtol) if grid.is_discrete else None
    parts = None if kernel is None else kernel_parts(kernel, grid.x, tol=tol)
    F = None
    if rate is not None or daughters is not None:
        if rate is None or daughters is None:
            raise ValueError("fragmentation needs both rate and daughters")
        rate = np.asarray(rate, dtype=float)
        daughters = np.asarray(daughters, dtype=float)
        if rate.shape != (grid.K,) or daughters.shape != (grid.K, grid.K):
            raise ValueError(f"rate must be [{grid.K}] and daughters [{grid.K}, {grid.K}]")
        if np.any(rate < 0) or np.any(daughters < 0):
            raise ValueError("rates and daughters must be non-negative")
        check_fragments(rate, daughters, grid.x)
        F = fragmentation_operator(rate, daughters)
    system = build_system(grid, parts, fragmentation=F)
    y0 = np.concatenate([n0, [0.0]])
    result = run_system(system, grid, y0, t_eval, rtol=rtol, atol=atol, solver=solver)
    jax.block_until_ready(result.ys)
    M0 = float(np.dot(grid.x, n0))
    checks = check_result(result, grid, M0, atol, strict=strict)
    attrs = {names.ATTR_MODEL: "smoluchowski", "grid": grid.kind, "rtol": float(rtol),
             "atol": atol, "kernel_rank": kernel_rank(system), **_stats_attrs(result, solver),
             **checks}
    return concentration_dataset(grid, t_eval, np.asarray(result.ys), attrs)


def kernel_rank(system) -> int:
    """The number of separable terms the system's aggregation runs on: 0 where its
    kernel is dense (or there is no aggregation)."""
    agg = system.agg
    if agg is None or agg.sectional or agg.fft[0] is None:
        return 0
    return int(agg.fft[0][0].shape[0])


def concentration_dataset(grid: Grid, t, ys, attrs) -> xr.Dataset:
    """Dataset of n(time, size) and its moments from states ys [time, K + extra]."""
    import xarray as xr

    n = ys[:, : grid.K]
    lost = ys[:, grid.K]
    number = n.sum(1)
    mass = n @ grid.x
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.where(number > 0, mass / number, np.nan)
    var = names.variable
    ds = xr.Dataset(
        {
            names.CONCENTRATION: var(names.CONCENTRATION, n),
            names.MEAN_SIZE: var(names.MEAN_SIZE, mean),
            names.TOTAL_NUMBER: var(names.TOTAL_NUMBER, number),
            names.TOTAL_MASS: var(names.TOTAL_MASS, mass),
            names.MASS_LOST: var(names.MASS_LOST, lost),
        },
        coords=size_coords(grid) | {names.TIME: var(names.TIME, np.asarray(t, dtype=float))},
        attrs=attrs,
    )
    return ds


def size_coords(grid: Grid) -> dict:
    """The size coordinates of a grid's Dataset: the pivots and the sizes each stands for."""
    return {names.SIZE: names.variable(names.SIZE, grid.x.astype(np.int64),
                                       comment="grid pivot; size_width: the sizes it stands for"),
            names.SIZE_WIDTH: names.variable(names.SIZE_WIDTH, grid.widths)}
