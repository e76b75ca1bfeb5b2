"""`steady_state(scene)`: the steady size distribution by a direct solve.

The steady state solves f(n) = 0 with the total mass fixed. The equations are dependent
(sum_k x_k f_k = -outflow, zero up to the mass leaving the grid), so the first equation is
replaced by the mass constraint x . n = M. Newton's method from the initial state would
not converge (the monodisperse start is far from the steady state), so the iteration is
pseudo-transient continuation (Kelley & Keyes 1998): implicit-Euler-like steps

    (I / delta - J~) dn = f~(n),    f~, J~: f, J with the first row replaced by the constraint,

with the pseudo time step delta grown by "switched evolution relaxation",
delta <- delta ||f~_old|| / ||f~_new||, until it is effectively infinite (Newton's method,
quadratic convergence). Steps that would make a concentration negative are retried with a
smaller delta. Everything runs in one `lax.while_loop` with the analytic Jacobian.
"""

from __future__ import annotations

import warnings
from typing import TYPE_CHECKING, NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from compare.base import names
from compare.physics import shear as shear_laws

from .grid import is_auto
from .integrate import SolverError, size_coords
from .linalg import lu_factor, lu_solve
from .model import build_model
from .solve import model_attrs

if TYPE_CHECKING:
    import xarray as xr

__all__ = ["steady_state", "solve_steady", "SteadyResult"]

_DELTA_NEWTON = 1e14     # pseudo time step treated as infinite (Newton)


class SteadyResult(NamedTuple):
    n: jax.Array
    converged: jax.Array
    iterations: jax.Array
    residual: jax.Array     # rms of f(n) (the unmodified equations) at the solution
    outflow: jax.Array      # rate of mass leaving the grid at the solution


@eqx.filter_jit
def _ptc(system, n0, mass, rtol, atol, delta0, max_iter):
    K = system.K
    x = system.x
    extra = system.size - K

    def parts(n):
        y = jnp.concatenate([n, jnp.zeros(extra)])
        f = system.rhs(y)
        J = system.jac(y)
        return f[:K], J[:K, :K], f[K]

    def modified(n, f, J):
        ft = f.at[0].set(mass - jnp.dot(x, n))
        Jt = J.at[0].set(-x)
        return ft, Jt

    def cond(s):
        n, delta, rnorm, it, done, fails = s
        return ~done & (it < max_iter)

    def body(s):
        n, delta, rnorm, it, done, fails = s
        f, J, _ = parts(n)
        ft, Jt = modified(n, f, J)
        inv = jnp.where(delta >= _DELTA_NEWTON, 0.0, 1.0 / delta)
        A = inv * jnp.eye(K) - Jt
        dn = lu_solve(lu_factor(A), ft)
        n_new = n + dn
        scale = atol + rtol * jnp.abs(n_new)
        ok = jnp.all(n_new >= -10.0 * atol) & jnp.all(jnp.isfinite(n_new))
        f_new, _, _ = parts(n_new)
        ft_new = f_new.at[0].set(mass - jnp.dot(x, n_new))
        r_new = jnp.sqrt(jnp.mean((ft_new / scale) ** 2))
        small = jnp.sqrt(jnp.mean((dn / scale) ** 2)) < 1e-6
        newton = delta >= _DELTA_NEWTON
        converged = ok & newton & small & (r_new < 1e-3)
        grow = jnp.clip(rnorm / jnp.where(r_new > 0, r_new, 1e-300), 0.5, 10.0)
        delta_ok = jnp.where(r_new < 1e-2, _DELTA_NEWTON, jnp.minimum(delta * grow,
                                                                       _DELTA_NEWTON))
        return (jnp.where(ok, n_new, n), jnp.where(ok, delta_ok, delta * 0.25),
                jnp.where(ok, r_new, rnorm), it + 1, converged,
                fails + (~ok).astype(jnp.int32))

    init = (n0, delta0, jnp.asarray(jnp.inf), jnp.asarray(0), jnp.asarray(False),
            jnp.asarray(0, jnp.int32))
    n, delta, rnorm, it, done, fails = jax.lax.while_loop(cond, body, init)
    f, _, out = parts(n)
    return SteadyResult(n=n, converged=done, iterations=it, residual=jnp.sqrt(jnp.mean(f * f)),
                        outflow=out)


def solve_steady(system, n_start, mass, *, rtol=1e-8, atol=1e-14, delta0=None,
                 max_iter=1000) -> SteadyResult:
    """Steady state of a `System` with total mass `mass`, from n_start (pseudo-transient
    continuation, then Newton). delta0: first pseudo time step (default 1e-2 / max rate)."""
    n_start = jnp.asarray(n_start, dtype=float)
    if delta0 is None:
        y = jnp.concatenate([n_start, jnp.zeros(system.size - system.K)])
        J = np.asarray(system.jac(y))[: system.K, : system.K]
        delta0 = 1e-2 / max(float(np.max(np.abs(np.diag(J)))), 1e-300)
    return _ptc(system, n_start, jnp.asarray(float(mass)), jnp.asarray(float(rtol)),
                jnp.asarray(float(atol)), jnp.asarray(float(delta0)), int(max_iter))


def steady_state(scene, *, closure=None, kernel=None, grid=None, law=None, initial=None,
                 max_iter=1000) -> xr.Dataset:
    """The scene's steady distribution by a direct solve (no time integration).

    Returns a Dataset with STEADY_DISTRIBUTION (aggregates per box at each pivot),
    STEADY_CONCENTRATION (per l_f^3) and attrs alpha_inf (mean size), residual, outflow (mass
    leaving the grid per tau_f at the solution; steady = 0 and a warning when it would
    move more than rtol of the mass within run.t_end), iterations and the scene.
    initial: starting concentrations (default: the scene's initial state).

    Grid as in `solve`: with meanfield.max_size = "auto" (and no `grid`, `initial` or
    per-size kernel or closure, which fix it) a grid that leaks more than the above is
    extended by `grid.AUTO_GROWTH` and the problem solved again, up to `grid.max_size_cap`.
    """
    if grid is not None or initial is not None or not is_auto(scene):
        model = build_model(scene, kernel=kernel, closure=closure, grid=grid, law=law,
                            track_mean=False)
        return _steady_on(scene, model, closure=closure, kernel=kernel, law=law,
                          initial=initial, max_iter=max_iter)
    from .solve import on_auto_grids

    if law is None:
        law = shear_laws.shear_law(scene)

    def attempt(g, tolerance):
        model = build_model(scene, kernel=kernel, closure=closure, grid=g, law=law,
                            track_mean=False)
        return _steady_on(scene, model, closure=closure, kernel=kernel, law=law,
                          initial=None, max_iter=max_iter, tolerance=tolerance)

    return on_auto_grids(attempt, scene, kernel=kernel, closure=closure, law=law)


def _steady_on(scene, model, *, closure, kernel, law, initial, max_iter,
               tolerance=None) -> xr.Dataset:
    """`steady_state` on the model's grid (no extension); attrs mass_left_grid = 1 where
    the solution leaks mass off the grid (steady = 0), or where the time integration that
    replaces a stagnating direct solve lost more than `solve` flags (above `tolerance`,
    absolute, where given)."""
    if model.closure.operator is None and not model.closure.maps:
        raise ValueError(f"scene {scene.name!r} has no fragmentation (closure "
                         f"{model.closure.name!r}): aggregation alone has no steady state")
    mf = scene.meanfield
    start = model.n0 if initial is None else np.asarray(initial, dtype=float)
    res = solve_steady(model.system, start, model.total_mass, rtol=mf.rtol, atol=mf.atol,
                       max_iter=max_iter)
    jax.block_until_ready(res.n)
    grid = model.grid
    method = "pseudo-transient continuation"
    marched_leak = False
    if bool(res.converged):
        n = np.asarray(res.n)
    else:
        # the direct solve stagnates on some scenes (almost all monomers; rtol <= 1e-10):
        # march in time to the steady state instead, which always gets there or says not
        from .solve import solve_on_grid

        if initial is not None:
            raise SolverError(f"steady state of scene {scene.name!r} did not converge in "
                              f"{int(res.iterations)} iterations from the given initial "
                              f"state")
        warnings.warn(f"scene {scene.name!r}: the direct steady-state solve did not converge "
                      f"in {int(res.iterations)} iterations: integrating in time instead",
                      RuntimeWarning, stacklevel=3)
        marched = solve_on_grid(scene, build_model(scene, kernel=kernel, closure=closure,
                                                   grid=grid, law=law),
                                t_end=None, solver=None, snapshots=2, steady_limit=None,
                                strict=False, tolerance=tolerance)
        if not marched.attrs["steady"]:
            raise SolverError(f"steady state of scene {scene.name!r}: neither the direct "
                              f"solve nor time integration reached one")
        marched_leak = bool(marched.attrs["mass_left_grid"])
        n = marched[names.STEADY_DISTRIBUTION].values / model.box_volume
        method = "time integration (the direct solve did not converge)"
        y = jnp.concatenate([jnp.asarray(n), jnp.zeros(model.system.size - grid.K)])
        res = res._replace(residual=jnp.sqrt(jnp.mean(model.system.rhs(y)[: grid.K] ** 2)),
                           outflow=jnp.asarray(0.0))      # steady: nothing leaves the grid
    # a state that leaks mass off the grid is no steady state of the full model
    leak = float(res.outflow) * scene.run.t_end > mf.rtol * model.total_mass
    if leak:
        warnings.warn(f"scene {scene.name!r}: at the direct solution mass leaves the grid at "
                      f"rate {float(res.outflow):.3g} per tau_f (total {model.total_mass:.3g}):"
                      f" no true steady state on this grid (too small, or runaway growth)",
                      RuntimeWarning, stacklevel=3)
    V = model.box_volume
    attrs = model_attrs(model)
    N = n.sum()
    attrs.update({"alpha_inf": float(np.dot(grid.x, n) / N) if N > 0 else float("nan"),
                  "iterations": int(res.iterations), "residual": float(res.residual),
                  "outflow": float(res.outflow), "steady": int(not leak),
                  "method": method, "mass_left_grid": int(leak or marched_leak)})
    import xarray as xr

    return xr.Dataset(
        {
            names.STEADY_DISTRIBUTION: names.variable(names.STEADY_DISTRIBUTION, n * V),
            names.STEADY_CONCENTRATION: names.variable(names.STEADY_CONCENTRATION, n),
        },
        coords=size_coords(grid), attrs=attrs)
