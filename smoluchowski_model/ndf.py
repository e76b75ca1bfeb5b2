"""Variable-order NDF/BDF integrator (orders 1-5) with an analytic Jacobian, in JAX.

The method is that of Shampine & Reichelt (1997), as in scipy's `BDF`: numerical
differentiation formulas in backward-difference form, quasi-constant step size, error
estimates for orders k-1, k, k+1 after k+1 equal steps, and a dense output of the
method's order. What makes it cheap for large systems is the reuse of linear algebra:

- the Jacobian is evaluated only when the simplified Newton iteration fails to converge
  (it is the analytic one of `operators.System.jac`, O(K^2) to form), at the predictor
  of the step that is tried again;
- the LU factors of I - c J (c = h / alpha_k) are kept while g = (1 + c rho) /
  (1 + c_LU rho) stays within a factor `lu_reuse` of 1, rho the largest row sum of J (a
  bound on its spectral radius); the Newton corrections are then scaled by 2 / (1 + g),
  which keeps the iteration contracting by about |g - 1| / (g + 1) over the whole
  spectrum. Where c rho >> 1 this is VODE's rule on c / c_LU (Brown, Byrne & Hindmarsh
  1989); where c rho is small, one factorisation serves the many early steps of a stiff
  problem whose step grows by orders of magnitude;
- mixed precision: for large systems the factors are kept in float32 (the solves and the
  factorisation move half the bytes; the residuals stay float64, so the converged step is
  as accurate); once a step fails with a fresh Jacobian and fresh float32 factors, the
  rest of the run factorises in float64.

Each step then costs a few right-hand sides and triangular solves, O(K^2), and a new
factorisation is needed only when the step size has drifted out of the reuse window.

Linear invariants c.f(y) = 0 (mass) are preserved to round-off: the predictor and the
Newton corrections stay on the invariant hyperplane because c.J = 0 for every Jacobian.
With float32 factors a correction leaves it by ~1e-7 of its size, but the next residual
carries that departure (c.r = -c.d) and the next correction takes it back: what is left
is the float32 round-off of the last, converged correction (measured: mass to 1e-14 at
K = 1000, as with float64 factors).

The integration is two nested `lax.while_loop`s, compiled once per state size: the outer
one forms the Jacobian and the factors, the inner one takes steps while they serve, with
the factors as loop-invariant operands (a conditional update inside the loop of steps
would copy them at every step). With a progress report it runs in chunks of the same
compiled loops, the state carried between.
"""

from __future__ import annotations

import time
from typing import Callable, NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from .linalg import lu_factor, lu_solve
from .ndf_formulas import ALPHA, ERROR_CONST, GAMMA, MAX_ORDER, change_D, interpolate, rms

__all__ = ["LU_REUSE", "NDFResult", "ndf_solve", "STATUS"]

LU_REUSE = 1.5      # the default reuse window of the LU factors (reports/benchmarks/README.md)
NEWTON_MAXITER = 6
MIN_FACTOR = 0.2
MAX_FACTOR = 10.0
_EPS = float(np.finfo(float).eps)
_SAME_C = 1.0 + 1e-12   # c within this factor of the factors' c is the same c
_FLOAT32_LIMIT = 1e30   # Newton matrices with larger entries are factorised in float64
MIXED_MIN = 128         # mixed precision (float32 factors) by default from this size

PROGRESS_CHUNK = 0.25   # seconds of integration between progress reports

STATUS = {0: "running", 1: "reached the end time", 2: "reached a steady state",
          -1: "step size too small", -2: "too many steps", -3: "non-finite state"}


class NDFResult(NamedTuple):
    ys: jax.Array         # [n_out, n] states at t_out
    obs: jax.Array        # [n_obs, m] observe(y) at t_obs
    t: jax.Array          # final time
    y: jax.Array          # final state
    status: jax.Array     # see STATUS
    stats: dict           # n_steps, n_rejected, n_rhs, n_jac, n_lu


class _State(NamedTuple):
    t: jax.Array
    h: jax.Array
    order: jax.Array
    D: jax.Array
    n_equal: jax.Array
    J: jax.Array
    rho: jax.Array           # bound on the spectral radius of J (its largest row sum)
    jac_current: jax.Array   # J was evaluated since the last accepted step
    jac_stale: jax.Array     # evaluate J at the next step's predictor
    lu: tuple                # factors of I - c_LU J in float64
    lu32: tuple | None       # the same in float32 (mixed precision), or None
    lu_exact: jax.Array      # the current factors are the float64 ones
    exact: jax.Array         # factorise in float64 from now on
    c_lu: jax.Array
    lu_valid: jax.Array
    lu_fresh: jax.Array      # factors formed for the next step (its c, to the bit)
    ys: jax.Array
    i_out: jax.Array
    obs: jax.Array
    i_obs: jax.Array
    status: jax.Array
    y_last: jax.Array
    n_steps: jax.Array
    n_rej: jax.Array
    n_rhs: jax.Array
    n_jac: jax.Array
    n_lu: jax.Array
    n_lu_f64: jax.Array


def _fill(buf, i0, t_grid, t_until, value_fn):
    """Write value_fn(t_grid[i]) into buf[i] for i >= i0 while t_grid[i] <= t_until."""
    n = t_grid.shape[0]
    if n == 0:
        return buf, i0

    def cond(c):
        i, _ = c
        return (i < n) & (t_grid[jnp.minimum(i, n - 1)] <= t_until)

    def body(c):
        i, b = c
        return i + 1, b.at[i].set(value_fn(t_grid[i]))

    i, buf = lax.while_loop(cond, body, (jnp.asarray(i0, jnp.int32), buf))
    return buf, i


def _blocks(system) -> int:
    """Equal diagonal blocks of the Newton matrix: a system with attribute `jac_blocks` = b
    returns from `jac` the one block [n / b, n / b] of a block-diagonal Jacobian (the
    forward sensitivities of `sensitivity.sensitivity`: the state and its tangents share the
    Jacobian J); factors and solves then work on that block."""
    return int(getattr(system, "jac_blocks", 1))


def _solve_blocks(lu, r, blocks):
    if blocks == 1:
        return lu_solve(lu, r)
    return jax.vmap(lambda v: lu_solve(lu, v))(r.reshape(blocks, -1)).reshape(-1)


def _jac_bound(J):
    """J and the largest absolute row sum of J, a bound on its spectral radius."""
    return J, jnp.max(jnp.sum(jnp.abs(J), axis=1))


def _gain_ratio(c, c_lu, rho):
    """g = (1 + c rho) / (1 + c_LU rho): over the eigenvalues lam of J (|lam| <= rho,
    Re lam <= 0), (1 - c lam) / (1 - c_LU lam) runs from 1 (lam = 0) to about g; the
    simplified Newton iteration with the factors of I - c_LU J, its corrections scaled by
    2 / (1 + g), then contracts by about |g - 1| / (g + 1) at each iteration. Where c rho is
    large this is c / c_LU (VODE's rule); where it is small the factors serve a wide range
    of c (early steps of a stiff problem)."""
    inv = 1.0 / jnp.where(jnp.isnan(rho), jnp.inf, jnp.maximum(rho, 1e-300))
    return (inv + c) / (inv + c_lu)


def _obs_fn(system, observe):
    return (lambda y: observe(system, y)) if observe is not None else (lambda y: jnp.zeros(1))


@eqx.filter_jit
def _ndf_start(system, y0, t_out, t_obs, t0, t_end, rtol, atol, first_step, *, observe,
               mixed):
    """The integrator's state at t0: initial step, Jacobian, outputs at t0."""
    rhs, jac = system.rhs, system.jac
    n = y0.shape[0]
    eye = jnp.eye(n // _blocks(system))
    obs_fn = _obs_fn(system, observe)
    f0 = rhs(y0)

    # initial step (Hairer, Norsett & Wanner, as scipy's select_initial_step, order 1)
    scale0 = atol + rtol * jnp.abs(y0)
    d0, d1 = rms(y0 / scale0), rms(f0 / scale0)
    h0 = jnp.where((d0 < 1e-5) | (d1 < 1e-5), 1e-6, 0.01 * d0 / jnp.where(d1 > 0, d1, 1.0))
    h0 = jnp.minimum(h0, t_end - t0)
    f1 = rhs(y0 + h0 * f0)
    d2 = rms((f1 - f0) / scale0) / h0
    h1 = jnp.where((d1 <= 1e-15) & (d2 <= 1e-15), jnp.maximum(1e-6, h0 * 1e-3),
                   (0.01 / jnp.maximum(d1, d2)) ** 0.5)
    h_init = jnp.minimum(jnp.minimum(100.0 * h0, h1), t_end - t0)
    h_init = jnp.where(first_step > 0, jnp.minimum(first_step, t_end - t0), h_init)

    D = jnp.zeros((MAX_ORDER + 3, n)).at[0].set(y0).at[1].set(f0 * h_init)
    J0, rho0 = _jac_bound(jac(y0))
    zeros = lambda tree: jax.tree.map(lambda a: jnp.zeros(a.shape, a.dtype), tree)  # noqa: E731
    lu0 = zeros(jax.eval_shape(lu_factor, eye))
    lu32 = zeros(jax.eval_shape(lambda a: lu_factor(a, jnp.float32), eye)) if mixed else None
    ys0 = jnp.full((t_out.shape[0], n), jnp.nan)
    ys0, i_out0 = _fill(ys0, 0, t_out, t0, lambda _: y0)
    ob0 = obs_fn(y0)
    obs0 = jnp.full((t_obs.shape[0], ob0.shape[0]), jnp.nan)
    obs0, i_obs0 = _fill(obs0, 0, t_obs, t0, lambda _: ob0)
    i32 = lambda v: jnp.asarray(v, jnp.int32)  # noqa: E731
    state = _State(t=jnp.asarray(t0, float), h=h_init, order=i32(1), D=D, n_equal=i32(0),
                   J=J0, rho=rho0, jac_current=jnp.asarray(True), jac_stale=jnp.asarray(False),
                   lu=lu0, lu32=lu32, lu_exact=jnp.asarray(not mixed),
                   exact=jnp.asarray(not mixed), c_lu=jnp.asarray(1.0),
                   lu_valid=jnp.asarray(False),
                   lu_fresh=jnp.asarray(False), ys=ys0,
                   i_out=i_out0, obs=obs0, i_obs=i_obs0,
                   status=i32(0), y_last=y0, n_steps=i32(0), n_rej=i32(0), n_rhs=i32(2),
                   n_jac=i32(1), n_lu=i32(0), n_lu_f64=i32(0))
    return state


@eqx.filter_jit
def _ndf(system, state, t_out, t_obs, t0, t_end, rtol, atol, lu_reuse, mask, stop_at, *,
         observe, steady, max_steps, mixed):
    """Steps from `state` until the integration ends or stop_at steps (accepted and
    rejected) are taken: the state, and the result as it stands.

    Two nested loops: the outer one evaluates the Jacobian (when asked) and factorises
    I - c J; the inner one takes steps with those factors until they no longer serve (c
    left the reuse window, or the Newton iteration failed). The factors and the Jacobian
    are loop-invariant operands of the inner loop, so no step copies them.
    """
    rhs, jac = system.rhs, system.jac
    n = state.y_last.shape[0]
    blocks = _blocks(system)
    newton_tol = jnp.maximum(10.0 * _EPS / rtol, jnp.minimum(0.03, jnp.sqrt(rtol)))
    obs_fn = _obs_fn(system, observe)
    i32 = lambda v: jnp.asarray(v, jnp.int32)  # noqa: E731
    k_all = jnp.arange(MAX_ORDER + 1)
    def solve(factors, r):
        """(I - c_LU J)^-1 r with the factors (lu, lu32, lu_exact) of the outer loop."""
        lu, lu32, lu_exact = factors
        if not mixed:
            return _solve_blocks(lu, r, blocks)
        return lax.cond(lu_exact, lambda: _solve_blocks(lu, r, blocks),
                        lambda: _solve_blocks(lu32, r, blocks))

    def upcoming(s):
        """The next step from s: its size (clipped at t_end), differences, equal-step
        count, end time, predictor and c = h / alpha_k."""
        over = s.t + s.h > t_end
        h = jnp.where(over, t_end - s.t, s.h)
        D = jnp.where(over, change_D(s.D, s.order, h / s.h), s.D)
        n_equal = jnp.where(over, 0, s.n_equal)
        t_new = jnp.where(over, t_end, s.t + h)
        y_pred = jnp.where(k_all[:, None] <= s.order, D[: MAX_ORDER + 1], 0.0).sum(0)
        c = h / jnp.asarray(ALPHA)[s.order]
        return h, D, n_equal, t_new, y_pred, c

    def factors_serve(s, c):
        # c is recomputed in each loop, and may differ from the factors' c in the last bit
        g = _gain_ratio(c, s.c_lu, s.rho)
        return s.lu_valid & (g <= lu_reuse * _SAME_C) & (g * lu_reuse * _SAME_C >= 1.0)

    def running(s):
        return (s.status == 0) & (s.n_steps + s.n_rej < stop_at)

    def newton(y_pred, c, psi, factors, g, scale):
        shrink = 2.0 / (1.0 + g)

        def cond(s):
            k, y, d, old, conv, stop, nf = s
            return (k < NEWTON_MAXITER) & ~conv & ~stop

        def body(s):
            k, y, d, old, conv, stop, nf = s
            f = rhs(y)
            finite = jnp.all(jnp.isfinite(f))
            dy = shrink * solve(factors, c * f - psi - d)
            dy_norm = rms(dy / scale)
            rate = jnp.where(k > 0, dy_norm / jnp.where(old > 0, old, 1.0), 0.0)
            diverge = (k > 0) & ((rate >= 1.0) | (
                rate ** (NEWTON_MAXITER - k) / (1.0 - rate) * dy_norm > newton_tol))
            stop = ~finite | diverge
            y = jnp.where(stop, y, y + dy)
            d = jnp.where(stop, d, d + dy)
            conv = ~stop & ((dy_norm == 0) | ((k > 0) & (rate / (1.0 - rate) * dy_norm
                                                        < newton_tol)))
            return k + 1, y, d, dy_norm, conv, stop, nf + 1

        init = (i32(0), y_pred, jnp.zeros_like(y_pred), jnp.asarray(0.0), jnp.asarray(False),
                jnp.asarray(False), i32(0))
        k, y, d, _, conv, _, nf = lax.while_loop(cond, body, init)
        return conv, k, y, d, nf

    def step(s: _State, factors) -> _State:
        """One step attempt with the factors of I - c_LU J; s.J, s.lu, s.lu32 are None."""
        order = s.order
        h, D, n_equal, t_new, y_pred, c = upcoming(s)
        k = k_all
        scale = atol + rtol * jnp.abs(y_pred)
        alpha = jnp.asarray(ALPHA)[order]
        g = jnp.where((k >= 1) & (k <= order), jnp.asarray(GAMMA), 0.0)
        psi = (g @ D[: MAX_ORDER + 1]) / alpha
        g_lu = _gain_ratio(c, s.c_lu, s.rho)
        conv, n_iter, y_new, d, nf = newton(y_pred, c, psi, factors, g_lu, scale)
        n_rhs = s.n_rhs + nf

        # --- Newton failed: factors at the current c first, then a fresh Jacobian (both
        # in the outer loop, at this step's predictor), then halve the step
        stale_lu = ~s.lu_fresh & (jnp.abs(c / s.c_lu - 1.0) > _SAME_C - 1.0)
        refactor = ~conv & stale_lu
        refresh = ~conv & ~stale_lu & ~s.jac_current
        halve = ~conv & ~stale_lu & s.jac_current
        # with float32 factors, float64 ones (for the rest of the run) before halving
        escalate = halve & ~s.lu_exact
        halve = halve & s.lu_exact

        # --- converged: error test
        safety = 0.9 * (2 * NEWTON_MAXITER + 1) / (2 * NEWTON_MAXITER + n_iter)
        scale_new = atol + rtol * jnp.abs(y_new)
        err = rms(jnp.asarray(ERROR_CONST)[order] * d / scale_new)
        reject = conv & (err > 1.0)
        accept = conv & ~reject
        shrink = jnp.where(halve, 0.5,
                           jnp.maximum(MIN_FACTOR, safety * err ** (-1.0 / (order + 1))))
        D_fail = change_D(D, order, shrink)

        # --- accepted: update differences (D^{j+1} y_n = D^j y_n - D^j y_{n-1})
        Da = D.at[order + 2].set(d - D[order + 1]).at[order + 1].set(d)
        for i in reversed(range(MAX_ORDER + 1)):
            Da = Da.at[i].set(jnp.where(i <= order, Da[i] + Da[i + 1], Da[i]))

        def outputs(args):
            ys, i_out, obs, i_obs = args
            interp = lambda tq: interpolate(tq, t_new, h, order, Da)  # noqa: E731
            ys, i_out = _fill(ys, i_out, t_out, t_new, interp)
            obs, i_obs = _fill(obs, i_obs, t_obs, t_new, lambda tq: obs_fn(interp(tq)))
            return ys, i_out, obs, i_obs

        ys, i_out, obs, i_obs = lax.cond(accept, outputs, lambda a: a,
                                         (s.ys, s.i_out, s.obs, s.i_obs))

        # --- order and step-size selection after order + 1 equal steps
        n_eq_acc = n_equal + 1
        em = jnp.where(order > 1, rms(jnp.asarray(ERROR_CONST)[order - 1] * Da[order]
                                       / scale_new), jnp.inf)
        ep = jnp.where(order < MAX_ORDER,
                       rms(jnp.asarray(ERROR_CONST)[jnp.minimum(order + 1, MAX_ORDER)]
                            * Da[order + 2] / scale_new), jnp.inf)
        norms = jnp.stack([em, err, ep])
        expo = -1.0 / (order + jnp.arange(3.0))
        factors = jnp.where(norms > 0, norms ** expo, jnp.inf)
        delta = jnp.argmax(factors) - 1
        adapt = n_eq_acc >= order + 1
        new_order = jnp.where(adapt, order + delta, order)
        factor = jnp.minimum(MAX_FACTOR, safety * jnp.max(factors))
        D_acc = jnp.where(adapt, change_D(Da, new_order, factor), Da)
        h_acc = jnp.where(adapt, h * factor, h)
        n_eq_acc = jnp.where(adapt, 0, n_eq_acc)

        # --- steady state (on the concentrations only)
        if steady:
            f_new = lax.cond(accept, lambda: rhs(y_new), lambda: jnp.zeros_like(y_new))
            # relative rate of change below rtol per elapsed time (scale-free: the change
            # still to come is then below rtol * tau_relax / t)
            elapsed = jnp.maximum(t_new - t0, 1.0)
            is_steady = accept & (rms(mask * f_new) * elapsed
                                  <= atol + rtol * rms(mask * y_new))
            n_rhs = n_rhs + accept.astype(jnp.int32)
        else:
            is_steady = jnp.asarray(False)

        # --- assemble
        new_t = jnp.where(accept, t_new, s.t)
        new_h = jnp.where(accept, h_acc, jnp.where(conv | halve, h * shrink, h))
        new_D = jnp.where(accept, D_acc, jnp.where(reject | halve, D_fail, D))
        new_order = jnp.where(accept, new_order, order)
        new_neq = jnp.where(accept, n_eq_acc, jnp.where(reject | halve, 0, n_equal))
        finite = jnp.all(jnp.isfinite(y_new)) | ~accept
        n_steps = s.n_steps + accept.astype(jnp.int32)
        n_rej = s.n_rej + (~accept).astype(jnp.int32)
        # relative to t (as scipy's BDF): fast kernels take steps far below 1
        too_small = new_h < jnp.maximum(10.0 * _EPS * jnp.abs(new_t), 1e-300)
        status = jnp.where(~finite, -3, jnp.where(
            is_steady, 2, jnp.where(accept & (new_t >= t_end), 1, jnp.where(
                too_small, -1, jnp.where(n_steps + n_rej >= max_steps, -2, 0)))))
        return s._replace(
            t=new_t, h=new_h, order=new_order.astype(jnp.int32), D=new_D,
            n_equal=new_neq.astype(jnp.int32), jac_current=jnp.where(accept, False,
                                                                     s.jac_current),
            jac_stale=refresh, lu_valid=~(refresh | refactor | escalate),
            exact=s.exact | escalate, lu_fresh=jnp.asarray(False),
            ys=ys, i_out=i_out, obs=obs,
            i_obs=i_obs, status=status.astype(jnp.int32),
            y_last=jnp.where(accept, y_new, s.y_last), n_steps=n_steps, n_rej=n_rej,
            n_rhs=n_rhs)

    def linear_algebra(s: _State) -> _State:
        """The Jacobian at the next step's predictor (when asked), and factors of
        I - c J at its c (unless the current ones serve)."""
        *_, y_pred, c = upcoming(s)
        J, rho = lax.cond(s.jac_stale, lambda: _jac_bound(jac(y_pred)), lambda: (s.J, s.rho))
        need_lu = ~factors_serve(s, c)

        def factorise():
            M = jnp.eye(n // blocks) - c * J
            if not mixed:
                return lu_factor(M), s.lu32, jnp.asarray(True), c
            # float64 where asked for, or where float32 would overflow
            exact = s.exact | (jnp.max(jnp.abs(M)) > _FLOAT32_LIMIT)
            return lax.cond(exact, lambda: (lu_factor(M), s.lu32, jnp.asarray(True), c),
                            lambda: (s.lu, lu_factor(M, jnp.float32), jnp.asarray(False), c))

        lu, lu32, lu_exact, c_lu = lax.cond(need_lu, factorise,
                                            lambda: (s.lu, s.lu32, s.lu_exact, s.c_lu))
        return s._replace(J=J, rho=rho, jac_current=s.jac_current | s.jac_stale,
                          jac_stale=jnp.asarray(False),
                          n_jac=s.n_jac + s.jac_stale.astype(jnp.int32),
                          lu=lu, lu32=lu32, lu_exact=lu_exact, c_lu=c_lu,
                          lu_valid=jnp.asarray(True),
                          n_lu_f64=s.n_lu_f64 + (need_lu & lu_exact).astype(jnp.int32),
                          lu_fresh=s.lu_fresh | need_lu,
                          n_lu=s.n_lu + need_lu.astype(jnp.int32))

    def outer(s: _State) -> _State:
        s = linear_algebra(s)
        J, lu, lu32 = s.J, s.lu, s.lu32
        factors = (lu, lu32, s.lu_exact)

        def inner_cond(si):
            return running(si) & (si.lu_fresh | factors_serve(si, upcoming(si)[-1]))

        si = lax.while_loop(inner_cond, lambda si: step(si, factors),
                            s._replace(J=None, lu=None, lu32=None))
        return si._replace(J=J, lu=lu, lu32=lu32)

    s = lax.while_loop(running, outer, state)
    # after a steady state the solution no longer changes: fill the remaining outputs
    y_end = s.y_last
    ys = jnp.where((s.status == 2) & (jnp.arange(t_out.shape[0]) >= s.i_out)[:, None],
                   y_end[None, :], s.ys)
    ob_end = obs_fn(y_end)
    obs = jnp.where((s.status == 2) & (jnp.arange(t_obs.shape[0]) >= s.i_obs)[:, None],
                    ob_end[None, :], s.obs)
    stats = dict(n_steps=s.n_steps, n_rejected=s.n_rej, n_rhs=s.n_rhs, n_jac=s.n_jac,
                 n_lu=s.n_lu, n_lu_f64=s.n_lu_f64)
    return s, NDFResult(ys=ys, obs=obs, t=s.t, y=y_end, status=s.status, stats=stats)


def ndf_solve(system, y0, t_out, *, rtol=1e-8, atol=1e-12, t0=0.0, t_end=None, t_obs=None,
              observe: Callable | None = None, steady_mask=None, max_steps=1_000_000,
              first_step=None, lu_reuse=LU_REUSE, mixed: bool | None = None,
              progress: Callable | None = None) -> NDFResult:
    """Integrate dy/dt = system.rhs(y) from y0 at t0 to t_end (default: last of t_out).

    t_out: sorted output times for the full state; t_obs / observe(system, y): a second,
    denser grid of small observables. steady_mask: if given, stop once
    rms(mask f) (t - t0) <= atol + rtol rms(mask y), i.e. the relative rate of change is
    below rtol per elapsed time (the outputs after that hold the final state).
    lu_reuse: keep LU factors while (1 + c rho) / (1 + c_LU rho) stays within
    [1/lu_reuse, lu_reuse] (rho: the largest row sum of J; c / c_LU where c rho >> 1).
    The default 1.5 is measured (reports/benchmarks/README.md): from 128 equations it is
    2x faster than 1 (new factors whenever c changes) and as fast as 2 or 3; below, 1 is
    up to 1.3x faster, but its Newton iterations then rarely fail, so the Jacobian is
    rarely refreshed, and on a stiff kernel spanning 1e14 that leaves 0.7 % of the mass in
    negative concentrations where 1.5 and 2 leave 1e-6.
    mixed: float32 factors (float64 ones for the rest of the run once a step fails with a
    fresh Jacobian and fresh float32 factors); default: where a Newton block has at least
    MIXED_MIN rows.
    progress: if given, the loop runs in chunks of about PROGRESS_CHUNK seconds and
    progress(t, steps, y) is called between them (the same compiled code, so the same
    result to the bit).
    """
    t_out = jnp.atleast_1d(jnp.asarray(t_out, dtype=float))
    t_obs = jnp.zeros(0) if t_obs is None else jnp.atleast_1d(jnp.asarray(t_obs, dtype=float))
    t_end = float(t_out[-1]) if t_end is None else float(t_end)
    if float(t_out[-1]) > t_end or (t_obs.shape[0] and float(t_obs[-1]) > t_end):
        raise ValueError("output times must not exceed t_end")
    y0 = jnp.asarray(y0, dtype=float)
    steady = steady_mask is not None
    mask = jnp.asarray(steady_mask if steady else np.ones(y0.shape[0]), dtype=float)
    scalar = lambda v: jnp.asarray(v, dtype=float)  # noqa: E731  (traced, not static)
    t0, t_end, rtol, atol = scalar(t0), scalar(t_end), scalar(rtol), scalar(atol)
    if mixed is None:
        mixed = y0.shape[0] // _blocks(system) >= MIXED_MIN
    mixed = bool(mixed)
    state = _ndf_start(system, y0, t_out, t_obs, t0, t_end, rtol, atol,
                       scalar(first_step or 0.0), observe=observe, mixed=mixed)
    max_steps = int(max_steps)

    def run(state, stop_at):
        return _ndf(system, state, t_out, t_obs, t0, t_end, rtol, atol, scalar(lu_reuse),
                    mask, jnp.asarray(stop_at, jnp.int32), observe=observe, steady=steady,
                    max_steps=max_steps, mixed=mixed)

    if progress is None:
        return run(state, max_steps)[1]
    chunk, taken = 8, 0
    while True:
        start = time.perf_counter()
        taken = min(taken + chunk, max_steps)
        state, result = run(state, taken)
        if int(state.status) != 0:
            return result
        progress(float(state.t), int(state.n_steps), state.y_last)
        # the next chunk about PROGRESS_CHUNK seconds long (the first one compiles)
        spent = max(time.perf_counter() - start, 1e-4)
        chunk = int(min(8 * chunk, max(1, chunk * PROGRESS_CHUNK / spent)))
