"""`solve_resolved(scene)`: the size x shear population balance (closure F4, first passage)
from N0 primaries to the steady state, as a Dataset like `solve`'s.

The state is N [M, K] (`shear_resolved`) and q = int_0^t <a> dt (for tau_inf, Eq. 24).
Integrated by scipy's variable-order BDF with the exact sparse Jacobian: the transport
matrix A plus one dense K x K block of the collisions per shear cell
(`shear_resolved.collision_jacobian`), plus the row of q. It stops at the steady state,
when the number and the mean size change by less than STEADY_RTOL per elapsed time
(|d ln N / dt| t and |d ln <a> / dt| t, the observables of Eqs. 23-25: the sum over cells
and sizes averages out the integrator's noise in single entries, which the norm of dN/dt
of `solve` would see), at most at 100 t_end.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import scipy.sparse as sp
from scipy.integrate import BDF, solve_ivp
from scipy.sparse.linalg import splu

from compare.base import names
from compare.physics import shear as shear_laws

from . import shear_resolved as sr
from .grid import Grid, grid_from_scene, is_auto
from .integrate import SolverError, size_coords
from .kernels import SETTLING, KernelParts, kernel_parts, scene_kernel
from .model import auto_grids, given_size, initial_state
from .version import version

__all__ = ["solve_resolved", "resolved_rhs", "active_states", "measured_parts"]

STEADY_RTOL = 1e-7      # |d ln N/dt| t and |d ln <a>/dt| t below this: steady
_CHECK_EVERY = 10       # steps between two steady-state checks
DIAG_PIVOT = 0.01       # SuperLU's diag_pivot_thresh (`BandedBDF`)
KEEP_GAMMA = 0.3        # factors kept while |c / c_LU - 1| is below this (`BandedBDF`)
KEEP_STEPS = 20         # ... and for at most this many steps


def resolved_rhs(model: sr.ResolvedModel, x):
    """(f(t, y), jac(t, y)) of the state y = [N.ravel(), q]."""
    M, K = model.M, model.K
    n = M * K
    A = model.A.tocsr()

    def f(t, y):
        N = y[:n].reshape(M, K)
        gain, loss, _ = sr.collisions(model, N)
        d = A @ y[:n] + (gain - loss * N).reshape(-1)
        return np.append(d, (N.sum(0) @ x) / N.sum())

    def jac(t, y):
        N = y[:n].reshape(M, K)
        blocks = sp.block_diag(list(sr.collision_jacobian(model, N)), format="csr")
        tot = N.sum()
        a = (N.sum(0) @ x) / tot
        row = sp.csr_matrix(np.tile((x - a) / tot, M)[None, :])
        return sp.bmat([[A + blocks, None], [row, sp.csr_matrix((1, 1))]], format="csc")

    return f, jac


class BandedBDF(BDF):
    """scipy's BDF with its sparse LU factors ordered by minimum degree on the structure of
    A^T + A, the diagonal preferred as pivot, and kept across changes of step size and
    order while they are close to the matrix the step needs.

    Ordering: the states run cell by cell, so I - c J is block banded (a dense block of the
    collisions per cell, the S transport and the fragments coupling cells at most two apart)
    and nearly symmetric in structure; SuperLU's default (COLAMD, strict partial pivoting)
    fills it in 2 to 6 times as much on the long steps near the steady state. A diagonal
    entry is taken as pivot down to DIAG_PIVOT of the largest in its column; the residual of
    a solve stays at 1e-10 relative (the Newton iteration corrects it in any case). Measured
    per factorization on the study's rows (one thread): 8.6 ms against 17 ms at the base
    point (96 pivots), 70 ms against 174 ms at erosion with zeta in Eq. 17, gamma 12 (176
    pivots).

    Reuse: scipy factors I - c J anew after every change of c = h / alpha_q (52 of the
    warm solve's 274 steps at the base point). The factors of I - c' J instead serve the
    Newton iteration of the steps after, while |c / c' - 1| < KEEP_GAMMA and for at most
    KEEP_STEPS steps (CVODE's rules, dgmax and msbp), each correction scaled by
    2 / (1 + c / c') (CVODE's, for a matrix whose c is stale). The iteration's fixed point
    is the BDF step whatever the matrix: what the stale factors change is how fast it
    converges; one that does not converge falls back on scipy's own path (a fresh Jacobian
    and factors, then a shorter step)."""

    def __init__(self, *args, **kwargs):
        self._lu = None
        self._c_lu = None           # c of the factors, set at their first solve
        self._age = 0               # steps since they were made
        self._t_seen = None         # the time of the last right-hand side
        super().__init__(*args, **kwargs)
        fun = self.fun

        def seen(t, y):
            self._t_seen = t
            return fun(t, y)

        def lu(A):
            self.nlu += 1
            self._c_lu, self._age = None, 0
            return splu(sp.csc_matrix(A), permc_spec="MMD_AT_PLUS_A",
                        diag_pivot_thresh=DIAG_PIVOT)

        def solve_lu(LU, b):
            # the Newton iteration has just evaluated f at t + h: c = h / alpha_q
            c = (self._t_seen - self.t) / self.alpha[self.order]
            if self._c_lu is None:
                self._c_lu = c
            dy = LU.solve(b)
            ratio = c / self._c_lu
            return dy if ratio == 1.0 else dy * (2.0 / (1.0 + ratio))

        self.fun, self.lu, self.solve_lu = seen, lu, solve_lu

    @property
    def LU(self):
        return self._lu

    @LU.setter
    def LU(self, value):
        # scipy drops the factors after each change of step size or order: kept while the
        # next step's c is close to theirs
        if value is None and self._lu is not None and self._c_lu is not None:
            c_next = self.direction * self.h_abs / self.alpha[self.order]
            if abs(c_next / self._c_lu - 1.0) < KEEP_GAMMA and self._age < KEEP_STEPS:
                return
        self._lu = value

    def _step_impl(self):
        self._age += 1
        return super()._step_impl()


def active_states(model: sr.ResolvedModel) -> np.ndarray:
    """The indices into [N.ravel(), q] of the states the balance evolves: the cells of each
    size up to its barrier's cell, and q. A cell above a size's barrier holds none of it at
    any time (first passage absorbs there; no transport, fragment or collision product
    enters it), and its rows and columns of the Jacobian are empty: left out, the linear
    systems of the integrator are 2.4 times smaller at the paper's base point."""
    on = np.arange(model.M)[:, None] <= model.last[None, :]
    return np.append(np.flatnonzero(on.ravel()), model.M * model.K)


def full_states(Y, sel, n):
    """Rows `sel` of [N.ravel(), q] (states x any further axes) on all n + 1 states, the
    cells above each size's barrier 0."""
    out = np.zeros((n + 1,) + np.shape(Y)[1:])
    out[sel] = Y
    return out


def _integrate(scene, model: sr.ResolvedModel, n0, limit, rtol):
    """scipy BDF on the active states (`active_states`); returns (sol, steady, sel), the
    solution's rows being the states `sel` of [N.ravel(), q]."""
    x = model.x
    M, K = model.M, model.K
    n = M * K
    sel = active_states(model)
    full = np.append(sr.initial_cells(model, n0).reshape(-1), 0.0)
    y0 = full[sel]
    f_full, jac_full = resolved_rhs(model, x)

    def f(t, y):
        return f_full(t, full_states(y, sel, n))[sel]

    def jac(t, y):
        return jac_full(t, full_states(y, sel, n))[sel][:, sel]

    state = {"calls": 0, "steady": None, "near": False, "last": None}

    def steady(t, y):
        # positive until the check finds the state steady at t_s, then t_s - t: the root
        # is t_s itself (checked every _CHECK_EVERY steps, every step once near steady)
        if state["steady"] is not None:
            return state["steady"] - t
        state["calls"] += 1
        if state["calls"] % _CHECK_EVERY and not state["near"]:
            return 1.0
        full = full_states(y, sel, n)
        d = f_full(t, full)[:n].reshape(M, K).sum(0)
        N = full[:n].reshape(M, K).sum(0)
        tot = N.sum()
        a = (N @ x) / tot
        da = ((x - a) @ d) / tot          # d<a>/dt
        level = max(abs(da) / a, abs(d.sum()) / tot) * max(t, 1.0)
        state["near"] = level < 1e3 * STEADY_RTOL
        # or: over the last half of the elapsed time neither moved by more than the
        # integrator's tolerance (where the rate itself is below the solver's noise)
        last = state["last"]
        still = (last is not None and t - last[0] >= 0.5 * t
                 and abs(a / last[1] - 1) <= rtol and abs(tot / last[2] - 1) <= rtol)
        if last is None or t - last[0] >= 0.5 * t:
            state["last"] = (t, a, tot)
        if level <= STEADY_RTOL or (state["near"] and still):
            state["steady"] = t
            return 0.0
        return 1.0

    steady.terminal = True
    atol = 1e-12 * float(np.abs(y0[:-1]).max())
    sol = solve_ivp(f, (0.0, limit), y0, method=BandedBDF, jac=jac, rtol=rtol,
                    atol=atol, events=steady, dense_output=True)
    if sol.status < 0:
        raise SolverError(f"first-passage mean field of scene {scene.name!r}: {sol.message}")
    return sol, state["steady"] is not None, sel


def solve_resolved(scene, *, t_end=None, grid: Grid | None = None, law=None, dt=None,
                   kernel=None, n_cells=None, snapshots=101, steady_limit=None, rtol=1e-6,
                   sweeping=None):
    """The first-passage mean field of `scene` (meanfield.closure = "first_passage").

    dt: the break-up check interval (default run.dt; 0: the continuous limit);
    n_cells: shear cells (default meanfield.shear_cells); kernel: `KernelParts` on the
    grid's pivots (a measured kernel; default meanfield.kernel); sweeping: how each size's
    S process speeds up with its settling (default meanfield.sweeping,
    `shear_resolved.build_resolved`, docs/meanfield.md). The grid is `grid`, or the
    automatic one of `solve`, made AUTO_GROWTH times longer while more than rtol of the
    mass leaves it. Returns the Dataset of `solve` (alpha_inf, tau_inf, steady, ... in
    attrs), with the steady distribution over
    S per size as well (`steady_shear_distribution`).
    """
    import xarray as xr

    if law is None:
        law = shear_laws.shear_law(scene)
    mf = scene.meanfield
    run = scene.run
    n_cells = int(mf.shear_cells if n_cells is None else n_cells)
    t_end = float(run.t_end if t_end is None else t_end)
    limit = 100.0 * t_end if steady_limit is None else max(float(steady_limit), t_end)
    grids = [grid] if grid is not None else _auto_grids(scene, law)
    total = float(scene.particles.N0) / float(scene.flow.L) ** 3
    for k, g in enumerate(grids):
        model = sr.build_resolved(scene, g, law=law, n_cells=n_cells, dt=dt, sweeping=sweeping,
                                  kernel=mf.kernel if kernel is None else kernel)
        n0 = initial_state(scene, g)
        sol, steady, sel = _integrate(scene, model, n0, limit, rtol)
        M, K = model.M, model.K
        n = M * K

        y_end = full_states(sol.y[:, -1], sel, n)
        N_end = y_end[:n].reshape(M, K)
        lost = total - float(N_end.sum(0) @ g.x)
        if lost <= mf.rtol * total * 10 or k == len(grids) - 1:
            break
    if lost > 10 * mf.rtol * total:
        warnings.warn(f"scene {scene.name!r}: {lost / total:.3g} of the mass left the grid "
                      f"(max_size {g.max_size})", RuntimeWarning, stacklevel=2)
        steady = False
    t_final = float(sol.t[-1])
    n_end = N_end.sum(0)
    a_final = float(n_end @ g.x / n_end.sum())
    tau_final = float(t_final - y_end[n] / a_final)
    if steady:
        alpha, tau = a_final, tau_final
    else:
        alpha = tau = float("nan")
        warnings.warn(f"scene {scene.name!r}: no steady state by t = {t_final:.6g} "
                      f"(alpha_inf and tau_inf are nan)", RuntimeWarning, stacklevel=2)
    n_out = int(math.floor(t_end / run.output_interval + 1e-9)) + 1
    t_obs = np.arange(n_out) * run.output_interval
    t_snap = np.linspace(0.0, t_end, max(int(snapshots), 2))
    number, mass = [], []
    x_row = g.x[sel[:-1] % K]          # the size of each active state
    for chunk in np.array_split(t_obs, max(1, t_obs.size // 500)):
        Y = np.clip(sol.sol(np.minimum(chunk, t_final))[:-1], 0.0, None)
        number.append(Y.sum(0))
        mass.append(x_row @ Y)
    number, mass = np.concatenate(number), np.concatenate(mass)
    snaps = np.clip(full_states(sol.sol(np.minimum(t_snap, t_final)), sel, n)[:n], 0.0, None)
    snaps = snaps.reshape(M, K, -1).sum(0).T
    V = float(scene.flow.L) ** 3
    var = names.variable
    ds = xr.Dataset(
        {names.SIZE_SNAPSHOTS: var(names.SIZE_SNAPSHOTS, snaps * V),
         names.STEADY_DISTRIBUTION: var(names.STEADY_DISTRIBUTION, n_end * V,
                                        comment="the last state (the steady state where "
                                                "attrs steady = 1)"),
         names.N_AGGREGATES: var(names.N_AGGREGATES, number * V),
         names.MEAN_SIZE: var(names.MEAN_SIZE, mass / number),
         names.TOTAL_NUMBER: var(names.TOTAL_NUMBER, number),
         names.TOTAL_MASS: var(names.TOTAL_MASS, mass),
         names.MASS_LOST: var(names.MASS_LOST, total - mass)},
        coords=size_coords(g) | {names.SNAPSHOT_TIME: var(names.SNAPSHOT_TIME, t_snap),
                                 names.TIME: var(names.TIME, t_obs)})
    ds["steady_shear_distribution"] = (("shear_cell", names.SIZE), N_end * V,
                                       {"units": "1", "long_name": "aggregates per box in "
                                        "each shear cell at the last state"})
    ds = ds.assign_coords(shear_cell_mean=("shear_cell", model.cells.s_mean,
                                           {"units": "1/tau_f",
                                            "long_name": "mean S of the shear cell"}))
    ds.attrs = {
        names.ATTR_MODEL: "smoluchowski", names.ATTR_VERSION: version(),
        names.ATTR_SCENE: scene.to_json(), names.ATTR_SCENE_HASH: scene.content_hash(),
        "kernel": str(mf.kernel) if kernel is None else "measured",
        "closure": "first_passage", "grid": g.kind,
        "n_pivots": int(g.K), "max_size": int(g.max_size),
        "max_size_setting": str(mf.max_size), "grid_extensions": int(k),
        "rtol": float(rtol), "atol": float(mf.atol), "shear_cells": int(n_cells),
        "sweeping": sr.sweeping_mode(scene, sweeping),
        "check_interval": float(run.dt if dt is None else dt),
        "alpha_inf": alpha, "tau_inf": tau, "steady": int(steady),
        "steady_time": t_final if steady else float("nan"), "final_time": t_final,
        "final_mean_size": a_final, "final_tau": tau_final, "solver": "scipy BDF (sparse)",
        "mass_lost": float(lost), "rhs_evaluations": int(sol.nfev),
        "jacobian_evaluations": int(sol.njev), "lu_decompositions": int(sol.nlu),
    }
    return ds


def measured_parts(scene, kernel, *, law=None):
    """(KernelParts, grid) of a kernel given per size (a measured one) for the size x shear
    balance: the discrete grid of its size, each pair's collisions attributed to shear and
    settling in the proportion of the scene's theoretical kernel (meanfield.kernel, its
    settling part if it is "measured"), since a tally per size pair does not say at which S
    the collisions happened."""
    size = given_size(kernel)
    grid = grid_from_scene(scene.updated({"meanfield.grid": "discrete"}), size)
    total = kernel_parts(kernel, grid.x).matrix
    name = scene.meanfield.kernel if scene.meanfield.kernel != "measured" else "ghost"
    theory = scene_kernel(name, scene, grid.x, law=law)
    shear = sum((m for d, m in theory.parts if d != SETTLING), np.zeros_like(total))
    with np.errstate(invalid="ignore", divide="ignore"):
        frac = np.where(theory.matrix > 0, shear / theory.matrix, 1.0)
    return KernelParts(total, ((sr.SHEAR, total * frac), (SETTLING, total * (1 - frac)))), grid


def _auto_grids(scene, law):
    """The grids of `solve`: `model.auto_grids` for meanfield.max_size = "auto", else the
    scene's one grid."""
    if not is_auto(scene):
        return [grid_from_scene(scene)]
    return list(auto_grids(scene, law=law))
