"""Variable-order NDF/BDF integrator (orders 1-5) with an analytic Jacobian, in JAX.

The method is that of Shampine & Reichelt (1997), as in scipy's `BDF`: numerical
differentiation formulas in backward-difference form, quasi-constant step size, error
estimates for orders k-1, k, k+1 after k+1 equal steps, and a dense output of the
method's order. What makes it cheap for large systems is the reuse of linear algebra:

- the Jacobian is evaluated only when the simplified Newton iteration fails to converge
  (it is the analytic one of `operators.System.jac`, O(K^2) to form);
- the LU factors of I - c J (c = h / alpha_k) are kept while c stays within a factor
  `lu_reuse` of the value they were formed with; the Newton corrections are then scaled by
  2 / (1 + c / c_LU), which restores the contraction of the iteration for stiff modes
  (as in VODE, Brown, Byrne & Hindmarsh 1989). Each step then costs a few right-hand
  sides and triangular solves, O(K^2), and a new factorisation is needed only when the
  step size has drifted by the reuse factor.

Linear invariants c.f(y) = 0 (mass) are preserved to round-off: the predictor and the
Newton corrections stay on the invariant hyperplane because c.J = 0 for every Jacobian.

The whole integration is one `lax.while_loop`, compiled once per state size; with a
progress report it runs in chunks of the same compiled loop, the state carried between.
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

__all__ = ["NDFResult", "ndf_solve", "STATUS"]

MAX_ORDER = 5
NEWTON_MAXITER = 6
MIN_FACTOR = 0.2
MAX_FACTOR = 10.0
_KAPPA = np.array([0.0, -0.1850, -1.0 / 9.0, -0.0823, -0.0415, 0.0])
_GAMMA = np.hstack((0.0, np.cumsum(1.0 / np.arange(1, MAX_ORDER + 1))))
_ALPHA = (1.0 - _KAPPA) * _GAMMA
_ERROR_CONST = _KAPPA * _GAMMA + 1.0 / np.arange(1, MAX_ORDER + 2)
_EPS = float(np.finfo(float).eps)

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
    jac_current: jax.Array
    lu: tuple
    c_lu: jax.Array
    lu_valid: jax.Array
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


def _rms(v):
    return jnp.sqrt(jnp.mean(v * v))


def _change_D(D, order, factor):
    """Rescale the difference array for a step-size change by `factor` (orders <= order)."""
    i = jnp.arange(1, MAX_ORDER + 1)[:, None]
    j = jnp.arange(1, MAX_ORDER + 1)[None, :]

    def R(f):
        M = jnp.zeros((MAX_ORDER + 1, MAX_ORDER + 1))
        M = M.at[1:, 1:].set((i - 1.0 - f * j) / i).at[0].set(1.0)
        return jnp.cumprod(M, axis=0)

    RU = R(factor) @ R(1.0)
    k = jnp.arange(MAX_ORDER + 1)
    mask = (k[:, None] <= order) & (k[None, :] <= order)
    RU = jnp.where(mask, RU, jnp.eye(MAX_ORDER + 1))
    return D.at[: MAX_ORDER + 1].set(RU.T @ D[: MAX_ORDER + 1])


def _interpolate(tq, t, h, order, D):
    """Dense output of the last step (scipy's BdfDenseOutput)."""
    j = jnp.arange(MAX_ORDER)
    x = (tq - (t - h * j)) / (h * (1.0 + j))
    p = jnp.where(j < order, jnp.cumprod(x), 0.0)
    return D[0] + p @ D[1 : MAX_ORDER + 1]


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


def _obs_fn(system, observe):
    return (lambda y: observe(system, y)) if observe is not None else (lambda y: jnp.zeros(1))


@eqx.filter_jit
def _ndf_start(system, y0, t_out, t_obs, t0, t_end, rtol, atol, first_step, *, observe):
    """The integrator's state at t0: initial step, Jacobian, outputs at t0."""
    rhs, jac = system.rhs, system.jac
    n = y0.shape[0]
    eye = jnp.eye(n // _blocks(system))
    obs_fn = _obs_fn(system, observe)
    f0 = rhs(y0)

    # initial step (Hairer, Norsett & Wanner, as scipy's select_initial_step, order 1)
    scale0 = atol + rtol * jnp.abs(y0)
    d0, d1 = _rms(y0 / scale0), _rms(f0 / scale0)
    h0 = jnp.where((d0 < 1e-5) | (d1 < 1e-5), 1e-6, 0.01 * d0 / jnp.where(d1 > 0, d1, 1.0))
    h0 = jnp.minimum(h0, t_end - t0)
    f1 = rhs(y0 + h0 * f0)
    d2 = _rms((f1 - f0) / scale0) / h0
    h1 = jnp.where((d1 <= 1e-15) & (d2 <= 1e-15), jnp.maximum(1e-6, h0 * 1e-3),
                   (0.01 / jnp.maximum(d1, d2)) ** 0.5)
    h_init = jnp.minimum(jnp.minimum(100.0 * h0, h1), t_end - t0)
    h_init = jnp.where(first_step > 0, jnp.minimum(first_step, t_end - t0), h_init)

    D = jnp.zeros((MAX_ORDER + 3, n)).at[0].set(y0).at[1].set(f0 * h_init)
    J0 = jac(y0)
    lu0 = jax.tree.map(lambda a: jnp.zeros(a.shape, a.dtype), jax.eval_shape(lu_factor, eye))
    ys0 = jnp.full((t_out.shape[0], n), jnp.nan)
    ys0, i_out0 = _fill(ys0, 0, t_out, t0, lambda _: y0)
    ob0 = obs_fn(y0)
    obs0 = jnp.full((t_obs.shape[0], ob0.shape[0]), jnp.nan)
    obs0, i_obs0 = _fill(obs0, 0, t_obs, t0, lambda _: ob0)
    i32 = lambda v: jnp.asarray(v, jnp.int32)  # noqa: E731
    state = _State(t=jnp.asarray(t0, float), h=h_init, order=i32(1), D=D, n_equal=i32(0),
                   J=J0, jac_current=jnp.asarray(True), lu=lu0, c_lu=jnp.asarray(1.0),
                   lu_valid=jnp.asarray(False), ys=ys0, i_out=i_out0, obs=obs0, i_obs=i_obs0,
                   status=i32(0), y_last=y0, n_steps=i32(0), n_rej=i32(0), n_rhs=i32(2),
                   n_jac=i32(1), n_lu=i32(0))
    return state


@eqx.filter_jit
def _ndf(system, state, t_out, t_obs, t0, t_end, rtol, atol, lu_reuse, mask, stop_at, *,
         observe, steady, max_steps):
    """Steps from `state` until the integration ends or stop_at steps (accepted and
    rejected) are taken: the state, and the result as it stands."""
    rhs, jac = system.rhs, system.jac
    n = state.y_last.shape[0]
    blocks = _blocks(system)
    eye = jnp.eye(n // blocks)
    newton_tol = jnp.maximum(10.0 * _EPS / rtol, jnp.minimum(0.03, jnp.sqrt(rtol)))
    obs_fn = _obs_fn(system, observe)
    i32 = lambda v: jnp.asarray(v, jnp.int32)  # noqa: E731

    def newton(y_pred, c, psi, lu, rc, scale):
        shrink = 2.0 / (1.0 + rc)

        def cond(s):
            k, y, d, old, conv, stop, nf = s
            return (k < NEWTON_MAXITER) & ~conv & ~stop

        def body(s):
            k, y, d, old, conv, stop, nf = s
            f = rhs(y)
            finite = jnp.all(jnp.isfinite(f))
            dy = shrink * _solve_blocks(lu, c * f - psi - d, blocks)
            dy_norm = _rms(dy / scale)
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

    def step(s: _State) -> _State:
        order = s.order
        # do not step past t_end
        over = s.t + s.h > t_end
        h = jnp.where(over, t_end - s.t, s.h)
        D = jnp.where(over, _change_D(s.D, order, h / s.h), s.D)
        n_equal = jnp.where(over, 0, s.n_equal)
        t_new = jnp.where(over, t_end, s.t + h)
        k = jnp.arange(MAX_ORDER + 1)
        y_pred = jnp.where(k[:, None] <= order, D[: MAX_ORDER + 1], 0.0).sum(0)
        scale = atol + rtol * jnp.abs(y_pred)
        alpha = jnp.asarray(_ALPHA)[order]
        g = jnp.where((k >= 1) & (k <= order), jnp.asarray(_GAMMA), 0.0)
        psi = (g @ D[: MAX_ORDER + 1]) / alpha
        c = h / alpha
        rc = c / s.c_lu
        need_lu = ~s.lu_valid | (rc > lu_reuse) | (rc < 1.0 / lu_reuse)
        lu, c_lu = lax.cond(need_lu, lambda: (lu_factor(eye - c * s.J), c),
                            lambda: (s.lu, s.c_lu))
        n_lu = s.n_lu + need_lu.astype(jnp.int32)
        conv, n_iter, y_new, d, nf = newton(y_pred, c, psi, lu, c / c_lu, scale)
        n_rhs = s.n_rhs + nf

        # --- Newton failed: factors at the current c first, then a fresh Jacobian, then
        # halve the step
        stale_lu = c != c_lu
        refactor = ~conv & stale_lu
        refresh = ~conv & ~stale_lu & ~s.jac_current
        J = lax.cond(refresh, lambda: jac(y_pred), lambda: s.J)
        n_jac = s.n_jac + refresh.astype(jnp.int32)
        halve = ~conv & ~stale_lu & s.jac_current

        # --- converged: error test
        safety = 0.9 * (2 * NEWTON_MAXITER + 1) / (2 * NEWTON_MAXITER + n_iter)
        scale_new = atol + rtol * jnp.abs(y_new)
        err = _rms(jnp.asarray(_ERROR_CONST)[order] * d / scale_new)
        reject = conv & (err > 1.0)
        accept = conv & ~reject
        shrink = jnp.where(halve, 0.5,
                           jnp.maximum(MIN_FACTOR, safety * err ** (-1.0 / (order + 1))))
        D_fail = _change_D(D, order, shrink)

        # --- accepted: update differences (D^{j+1} y_n = D^j y_n - D^j y_{n-1})
        Da = D.at[order + 2].set(d - D[order + 1]).at[order + 1].set(d)
        for i in reversed(range(MAX_ORDER + 1)):
            Da = Da.at[i].set(jnp.where(i <= order, Da[i] + Da[i + 1], Da[i]))

        def outputs(args):
            ys, i_out, obs, i_obs = args
            interp = lambda tq: _interpolate(tq, t_new, h, order, Da)  # noqa: E731
            ys, i_out = _fill(ys, i_out, t_out, t_new, interp)
            obs, i_obs = _fill(obs, i_obs, t_obs, t_new, lambda tq: obs_fn(interp(tq)))
            return ys, i_out, obs, i_obs

        ys, i_out, obs, i_obs = lax.cond(accept, outputs, lambda a: a,
                                         (s.ys, s.i_out, s.obs, s.i_obs))

        # --- order and step-size selection after order + 1 equal steps
        n_eq_acc = n_equal + 1
        em = jnp.where(order > 1, _rms(jnp.asarray(_ERROR_CONST)[order - 1] * Da[order]
                                       / scale_new), jnp.inf)
        ep = jnp.where(order < MAX_ORDER,
                       _rms(jnp.asarray(_ERROR_CONST)[jnp.minimum(order + 1, MAX_ORDER)]
                            * Da[order + 2] / scale_new), jnp.inf)
        norms = jnp.stack([em, err, ep])
        expo = -1.0 / (order + jnp.arange(3.0))
        factors = jnp.where(norms > 0, norms ** expo, jnp.inf)
        delta = jnp.argmax(factors) - 1
        adapt = n_eq_acc >= order + 1
        new_order = jnp.where(adapt, order + delta, order)
        factor = jnp.minimum(MAX_FACTOR, safety * jnp.max(factors))
        D_acc = jnp.where(adapt, _change_D(Da, new_order, factor), Da)
        h_acc = jnp.where(adapt, h * factor, h)
        n_eq_acc = jnp.where(adapt, 0, n_eq_acc)

        # --- steady state (on the concentrations only)
        if steady:
            f_new = lax.cond(accept, lambda: rhs(y_new), lambda: jnp.zeros_like(y_new))
            # relative rate of change below rtol per elapsed time (scale-free: the change
            # still to come is then below rtol * tau_relax / t)
            elapsed = jnp.maximum(t_new - t0, 1.0)
            is_steady = accept & (_rms(mask * f_new) * elapsed
                                  <= atol + rtol * _rms(mask * y_new))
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
        return _State(t=new_t, h=new_h, order=new_order.astype(jnp.int32), D=new_D,
                      n_equal=new_neq.astype(jnp.int32), J=J,
                      jac_current=jnp.where(accept, False, s.jac_current | refresh),
                      lu=lu, c_lu=c_lu, lu_valid=~(refresh | refactor), ys=ys, i_out=i_out, obs=obs,
                      i_obs=i_obs, status=status.astype(jnp.int32),
                      y_last=jnp.where(accept, y_new, s.y_last), n_steps=n_steps,
                      n_rej=n_rej, n_rhs=n_rhs, n_jac=n_jac, n_lu=n_lu)

    s = lax.while_loop(lambda s: (s.status == 0) & (s.n_steps + s.n_rej < stop_at), step,
                       state)
    # after a steady state the solution no longer changes: fill the remaining outputs
    y_end = s.y_last
    ys = jnp.where((s.status == 2) & (jnp.arange(t_out.shape[0]) >= s.i_out)[:, None],
                   y_end[None, :], s.ys)
    ob_end = obs_fn(y_end)
    obs = jnp.where((s.status == 2) & (jnp.arange(t_obs.shape[0]) >= s.i_obs)[:, None],
                    ob_end[None, :], s.obs)
    stats = dict(n_steps=s.n_steps, n_rejected=s.n_rej, n_rhs=s.n_rhs, n_jac=s.n_jac,
                 n_lu=s.n_lu)
    return s, NDFResult(ys=ys, obs=obs, t=s.t, y=y_end, status=s.status, stats=stats)


def ndf_solve(system, y0, t_out, *, rtol=1e-8, atol=1e-12, t0=0.0, t_end=None, t_obs=None,
              observe: Callable | None = None, steady_mask=None, max_steps=1_000_000,
              first_step=None, lu_reuse=2.0, progress: Callable | None = None) -> NDFResult:
    """Integrate dy/dt = system.rhs(y) from y0 at t0 to t_end (default: last of t_out).

    t_out: sorted output times for the full state; t_obs / observe(system, y): a second,
    denser grid of small observables. steady_mask: if given, stop once
    rms(mask f) (t - t0) <= atol + rtol rms(mask y), i.e. the relative rate of change is
    below rtol per elapsed time (the outputs after that hold the final state).
    lu_reuse: keep LU factors while c / c_LU stays within [1/lu_reuse, lu_reuse].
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
    state = _ndf_start(system, y0, t_out, t_obs, t0, t_end, rtol, atol,
                       scalar(first_step or 0.0), observe=observe)
    max_steps = int(max_steps)

    def run(state, stop_at):
        return _ndf(system, state, t_out, t_obs, t0, t_end, rtol, atol, scalar(lu_reuse),
                    mask, jnp.asarray(stop_at, jnp.int32), observe=observe, steady=steady,
                    max_steps=max_steps)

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
