"""diffrax reference integrators (solver = "kvaerno5" or "kencarp4").

Kept to check the default integrator against a library one. The vector field carries the
analytic Jacobian as its JVP rule (`jax.custom_jvp`), so diffrax's Newton iteration
materialises J v products from `System.jac` instead of differentiating through the
right-hand side. KenCarp4 is used as an IMEX method: aggregation explicit, the linear
fragmentation operator implicit.

These are references, not the fast path: diffrax forms and factorises I - h gamma J at
every step (no reuse across steps), O(K^3) per step.
"""

from __future__ import annotations

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import optimistix as optx

from .ndf import NDFResult
from .solvers import DIFFRAX_SOLVERS

__all__ = ["diffrax_solve", "DIFFRAX_SOLVERS"]


@jax.custom_jvp
def _field(system, y):
    return system.rhs(y)


@_field.defjvp
def _field_jvp(primals, tangents):
    system, y = primals
    _, v = tangents
    return system.rhs(y), system.jac(y) @ v


def _aggregation_field(system, y):
    return system.rhs(y) - _fragmentation_field(system, y)


def _fragmentation_field(system, y):
    K = system.K
    if system.frag is None:
        return jnp.zeros_like(y)
    return jnp.zeros_like(y).at[:K].set(system.frag @ y[:K])


def _steady_condition(system, rtol, atol):
    """diffrax's steady-state event on the concentrations only (the extra components,
    such as int <a> dt, never stop changing), with the integrator's scale-free threshold:
    rms(dn/dt) t <= atol + rtol rms(n)."""
    K = system.K

    def cond(t, y, args, **kwargs):
        f = system.rhs(y)[:K]
        n = y[:K]
        rms = lambda v: jnp.sqrt(jnp.mean(v * v))  # noqa: E731
        return rms(f) * jnp.maximum(t, 1.0) <= atol + rtol * rms(n)

    return cond


@eqx.filter_jit
def _solve(system, y0, t_out, t_end, rtol, atol, *, name, steady, max_steps):
    controller = diffrax.PIDController(rtol=rtol, atol=atol, pcoeff=0.3, icoeff=0.4)
    root = optx.Chord(rtol=rtol, atol=atol) if name == "kencarp4" else None
    if name == "kvaerno5":
        terms = diffrax.ODETerm(lambda t, y, args: _field(args, y))
        solver = diffrax.Kvaerno5()
    else:
        terms = diffrax.MultiTerm(
            diffrax.ODETerm(lambda t, y, args: _aggregation_field(args, y)),
            diffrax.ODETerm(lambda t, y, args: _fragmentation_field(args, y)))
        solver = diffrax.KenCarp4(root_finder=root)
    event = diffrax.Event(_steady_condition(system, rtol, atol)) if steady else None
    sol = diffrax.diffeqsolve(terms, solver, 0.0, t_end, None, y0, args=system,
                              saveat=diffrax.SaveAt(ts=t_out, t1=True),
                              stepsize_controller=controller,
                              event=event, max_steps=max_steps, throw=False)
    return sol


def diffrax_solve(system, y0, t_out, *, name, rtol, atol, t_end=None, steady=False,
                  max_steps=200_000) -> NDFResult:
    """Integrate with diffrax `name`; same result layout as `ndf.ndf_solve`."""
    if name not in DIFFRAX_SOLVERS:
        raise ValueError(f"solver {name!r} is unknown: must be one of "
                         + ", ".join(repr(s) for s in DIFFRAX_SOLVERS))
    t_out = jnp.atleast_1d(jnp.asarray(t_out, dtype=float))
    t_end = float(t_out[-1]) if t_end is None else float(t_end)
    sol = _solve(system, jnp.asarray(y0, dtype=float), t_out, jnp.asarray(t_end),
                 jnp.asarray(rtol, dtype=float), jnp.asarray(atol, dtype=float), name=name,
                 steady=bool(steady), max_steps=int(max_steps))
    # the outputs at t_out, then the final state (at the steady-state event, or t_end)
    ys, y_end, t_final = sol.ys[:-1], sol.ys[-1], sol.ts[-1]
    ok = sol.result == diffrax.RESULTS.successful
    event = sol.result == diffrax.RESULTS.event_occurred
    status = jnp.where(event, 2, jnp.where(ok, 1, -2))
    finite = jnp.all(jnp.isfinite(ys), axis=1)
    # after a steady-state event diffrax leaves later outputs as inf: the state is steady
    ys = jnp.where(finite[:, None], ys, jnp.where(event, y_end[None, :], jnp.nan))
    stats = dict(n_steps=sol.stats["num_accepted_steps"],
                 n_rejected=sol.stats["num_rejected_steps"], n_rhs=jnp.asarray(-1),
                 n_jac=jnp.asarray(-1), n_lu=jnp.asarray(-1))
    return NDFResult(ys=ys, obs=jnp.zeros((0, 1)), t=t_final, y=y_end, status=status,
                     stats=stats)
