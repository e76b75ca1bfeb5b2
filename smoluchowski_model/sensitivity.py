"""`sensitivity(scene, fields)`: derivatives of alpha_inf, tau_inf and the steady
distribution with respect to scene fields, by differentiation (docs/meanfield.md#sensitivities).

The right-hand side f(n; T) depends on the scene only through its tables T: the collision
kernel (and its split into shear- and settling-driven parts), the formation maps of F1 and
the fragmentation operator F. A field p moves the tables by dT/dp, and f is (bi)linear in
them, so df/dp = jvp of f along dT/dp, evaluated by JAX on the solver's own operators.

- The kernel tables are ported to JAX (`kernel_tables`: Eqs. 7 and 12, the shear, settling
  and ghost kernels, the ghost flux factor's spline evaluated in jnp) and differentiated by
  forward-mode AD; the primal equals `kernels.scene_kernel` to round-off (tested).
- The closure tables stay in NumPy and are differentiated explicitly: S_crit (Eq. 17) by
  hand; the law of S is a scale family in flow.mean_shear (S = <S> S_1), so a probability
  P(S <= s) moves by pdf(s) (ds - s d ln<S>); the cascade average (`closures.cascade_at_shear`)
  is linear in the threshold probabilities, so its derivative is the same triangular solve
  applied to their derivatives; the F3 rate's derivative is that of the flow's crossing table
  (`closures.crossing_rate_slope`).

Steady state (implicit-function theorem): the steady n* solves G(n, p) = 0, G = f with its
first row replaced by the mass constraint M - x.n (as in `steady.solve_steady`); then
dn*/dp = -G_n^-1 G_p, one linear solve with the analytic Jacobian for all fields at once.

tau_inf (Eq. 24, `tau = T - q(T) / <a>(T)` with q = int <a> dt) by forward sensitivity: the
state is integrated together with s_p = dy/dp, ds_p/dt = J(y) s_p + df/dp, by the same NDF
integrator (a block-diagonal Jacobian for the Newton iteration, exact for the s_p blocks),
until both are steady; then d tau = -dq/<a> + q d<a>/<a>^2 (T's own variation drops out:
d tau / dT = 1 - <a>(T)/alpha_inf = 0 at the steady state).
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from typing import TYPE_CHECKING

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from compare.base import names
from compare.base.errors import NotSteady
from compare.physics import aggregates as agg_laws
from compare.physics import fragments as frag_laws
from compare.physics import shear as shear_laws
from compare.physics.crossings import check_correlation

from .closures import (
    cascade_at_shear,
    crossing_rate_slope,
    daughters_on_grid,
    fragmentation_operator,
    threshold_probabilities,
)
from .grid import is_auto
from .integrate import size_coords
from .kernels import SETTLING, SHEAR, KernelParts, ghost_flux_factor
from .model import auto_grids, build_model
from .ndf import ndf_solve
from .operators import build_system
from .solve import solve

if TYPE_CHECKING:
    import xarray as xr

__all__ = ["sensitivity", "SENSITIVITY_FIELDS", "kernel_tables"]

# the dotted fields `sensitivity` differentiates, and what each one moves
SENSITIVITY_FIELDS = {
    "aggregates.gamma": "S_crit (Eq. 17): the closure",
    "aggregates.df": "r_a, W_a (Eqs. 7, 12): the kernel; S_crit (Eq. 17): the closure",
    "particles.W1": "W_a (Eq. 12): the settling part of the kernel",
    "particles.r1": "r_a (Eq. 7): the kernel",
    "particles.N0": "the total mass N0 / L^3 (the grid held fixed)",
    "flow.mean_shear": "the law of S (a scale family): the kernel and the closure",
    "meanfield.collision_efficiency": "the kernel, linearly",
    "meanfield.breakup_rate_factor": "the break-up rate of existing aggregates, linearly",
}


@dataclass(frozen=True)
class _Direction:
    """The derivative of the model's primitive parameters with respect to one field."""

    r1: float = 0.0
    W1: float = 0.0
    df: float = 0.0
    gamma: float = 0.0
    log_shear: float = 0.0       # d ln <S>
    log_efficiency: float = 0.0  # d ln collision_efficiency
    log_breakup: float = 0.0     # d ln breakup_rate_factor
    log_mass: float = 0.0        # d ln N0


def _field_value(scene, dotted: str) -> float:
    section, _, key = dotted.partition(".")
    return float(getattr(getattr(scene, section), key))


def _direction(scene, dotted: str) -> _Direction:
    if dotted not in SENSITIVITY_FIELDS:
        raise ValueError(f"field {dotted!r} is not differentiable here: must be one of "
                         + ", ".join(repr(f) for f in SENSITIVITY_FIELDS))
    v = _field_value(scene, dotted)
    return {
        "aggregates.gamma": lambda: _Direction(gamma=1.0),
        "aggregates.df": lambda: _Direction(df=1.0),
        "particles.W1": lambda: _Direction(W1=1.0),
        "particles.r1": lambda: _Direction(r1=1.0),
        "particles.N0": lambda: _Direction(log_mass=1.0 / v),
        "flow.mean_shear": lambda: _Direction(log_shear=1.0 / v),
        "meanfield.collision_efficiency": lambda: _Direction(log_efficiency=1.0 / v),
        "meanfield.breakup_rate_factor": lambda: _Direction(log_breakup=1.0 / v),
    }[dotted]()


# ------------------------------------------------------------------------ kernel (JAX)
def _ghost_jnp(F):
    """F(w) of `kernels.ghost_flux_factor` in jnp: the cubic spline of F(w) / (F0 + pi w)
    in log w evaluated piece by piece (scipy's PPoly coefficients), 1 outside its nodes."""
    sp = F.spline
    xk = jnp.asarray(sp.x)
    c = jnp.asarray(sp.c)
    lo, hi = F.nodes
    F0 = F.F0

    def f(w):
        lw = jnp.log(jnp.clip(w, lo, hi))
        i = jnp.clip(jnp.searchsorted(xk, lw, side="right") - 1, 0, xk.shape[0] - 2)
        d = lw - xk[i]
        ratio = ((c[0, i] * d + c[1, i]) * d + c[2, i]) * d + c[3, i]
        ratio = jnp.where((w <= lo) | (w >= hi), 1.0, ratio)
        return ratio * (F0 + math.pi * w)

    return f


def kernel_tables(name: str, x, *, r1, W1, df, shear_scale, law):
    """The scene kernel `name` on pivots x as jnp arrays: (matrix, ((driver, part), ...)),
    the same as `kernels.scene_kernel` (to round-off) at shear_scale = 1; shear_scale c
    stands for the flow with c <S> (the strain scales by c: S_rms by c, the ghost flux factor
    F_c(w) = c F(w / c)). Differentiable in r1, W1, df and shear_scale."""
    x = jnp.asarray(x, dtype=float)
    r = agg_laws.radius(x, r1, df)
    W = agg_laws.settling_velocity(x, W1, df)
    R = r[:, None] + r[None, :]
    dW = jnp.abs(W[:, None] - W[None, :])
    sh = math.sqrt(8.0 * math.pi / 15.0) * law.rms * shear_scale * R**3
    st = math.pi * R**2 * dW
    if name == "shear":
        return sh, ((SHEAR, sh),)
    if name == "settling":
        return st, ((SETTLING, st),)
    if name == "additive":
        return sh + st, ((SHEAR, sh), (SETTLING, st))
    if name == "quadrature":
        total = jnp.sqrt(sh**2 + st**2)
    elif name == "ghost":
        F = _ghost_jnp(ghost_flux_factor(law.strain_covariance))
        total = R**3 * shear_scale * F(dW / (R * shear_scale))
    else:
        raise ValueError(f"kernel {name!r} is not a scene kernel: must be one of 'shear', "
                         f"'settling', 'additive', 'quadrature', 'ghost'")
    frac = jnp.where(sh + st > 0, sh / (sh + st), 1.0)
    return total, ((SHEAR, total * frac), (SETTLING, total * (1.0 - frac)))


def _kernel_tangent(scene, model, name, law, d: _Direction):
    """d(kernel parts)/d(field) of the model's kernel (efficiency included), per part."""
    eff = float(scene.meanfield.collision_efficiency)
    parts = [m for _, m in model.kernel.parts]
    tangent = [d.log_efficiency * np.asarray(m) for m in parts]
    if name is not None and (d.r1 or d.W1 or d.df or d.log_shear):
        p, g = scene.particles, scene.aggregates

        def fn(r1, W1, df, c):
            return [m for _, m in kernel_tables(name, model.grid.x, r1=r1, W1=W1, df=df,
                                                shear_scale=c, law=law)[1]]

        primal = (p.r1, p.W1, g.df, 1.0)
        _, dt = jax.jvp(fn, tuple(jnp.asarray(v, dtype=float) for v in primal),
                        tuple(jnp.asarray(v, dtype=float)
                              for v in (d.r1, d.W1, d.df, d.log_shear)))
        tangent = [t + eff * np.asarray(v) for t, v in zip(tangent, dt)]
    return tangent


# ------------------------------------------------------------------------ closure (explicit)
def _closure_tangent(scene, model, law, d: _Direction):
    """(d maps {driver: [K, K]}, d operator [K, K] or None) of the model's closure (a
    measured one does not depend on the scene's fields but through its factor)."""
    clo = model.closure
    name = clo.name
    K = model.grid.K
    dmaps = {drv: np.zeros((K, K)) for drv in clo.maps}
    dop = None if clo.operator is None else d.log_breakup * np.asarray(clo.operator)
    moves = d.gamma or d.df or d.log_shear
    if name in ("none", "measured") or not moves:
        return dmaps, dop
    g = scene.aggregates
    x = model.grid.x
    zeta = g.zeta_break
    big = x >= 2
    s = agg_laws.AggregateLaws.from_scene(scene).critical_shear_on(x)
    dlog_s = (d.gamma / g.gamma
              + d.df * (math.log1p(-zeta * zeta) / 3.0 + 2.0 * np.log(x) / g.df**2))
    # d s / d field at fixed <S>, minus the shift of the law: dP(S <= s) = pdf(s) * ds_eff
    ds_eff = np.where(big, np.where(big, s, 0.0) * (dlog_s - d.log_shear), 0.0)
    s_fin = np.where(big, s, 1.0)
    B = daughters_on_grid(model.grid, frag_laws.law_kwargs_from_scene(scene))

    def cdf_tangent(lw):
        u = np.where(big, lw.pdf(s_fin), 0.0) * ds_eff
        _, between = threshold_probabilities(lw, s)
        dbetween = np.where(between > 0, u[:, None] - u[None, :], 0.0)
        return u, dbetween

    for drv in clo.maps:
        u, dbetween = cdf_tangent(law.collision_weighted if drv == SHEAR else law)
        dmaps[drv] = np.diag(u) + cascade_at_shear(B, dbetween)
    factor = float(scene.meanfield.breakup_rate_factor)
    if name.endswith("renewal") and dop is not None:
        tau = clo.info["renewal_time"]
        u, dbetween = cdf_tangent(law)
        dop = dop + factor * (cascade_at_shear(B, dbetween) + np.diag(u)) / tau
    elif name.endswith("crossing") and dop is not None:
        dt = scene.run.dt
        rho = check_correlation(dt, scene.flow.tau_f)
        drate = crossing_rate_slope(s, dt, rho, scene=scene) * ds_eff
        dop = dop + factor * fragmentation_operator(drate, B)
    return dmaps, dop


# ------------------------------------------------------------------------ the operators
def _tables(system):
    """The system's arrays that depend on the scene (kernel, maps, operator)."""
    out = []
    if system.agg is not None:
        a = system.agg
        out += [a.kmat, a.kout, *a.parts]
        if a.part_pairs is not None:
            out += list(a.part_pairs)
        out += [m for m in a.maps if m is not None]
    if system.frag is not None:
        out.append(system.frag)
    return out


def _systems(scene, model, name_k, law, directions):
    """(the system, its tables, the tables' tangents stacked over the fields)."""
    grid = model.grid
    drivers = [] if model.kernel is None else [dr for dr, _ in model.kernel.parts]
    maps = None if model.kernel is None else [model.closure.maps.get(dr) for dr in drivers]
    system = build_system(grid, model.kernel, maps=maps, fragmentation=model.closure.operator,
                          track_mean=True, fft=False)
    tangents = []
    for d in directions:
        kern = None
        dmap_list = None
        if model.kernel is not None:
            dparts = _kernel_tangent(scene, model, name_k, law, d)
            total = np.sum(dparts, axis=0)
            kern = KernelParts(total, tuple(zip(drivers, dparts)))
        dmaps, dop = _closure_tangent(scene, model, law, d)
        if maps is not None:
            dmap_list = [None if m is None else dmaps[dr] for m, dr in zip(maps, drivers)]
        tsys = build_system(grid, kern, maps=dmap_list, fragmentation=dop, track_mean=True,
                            fft=False)
        tangents.append(_tables(tsys))
    stacked = jax.tree.map(lambda *a: jnp.stack(a), *tangents) if tangents else []
    return system, _tables(system), stacked


def _rhs_with(system, tables, y):
    return eqx.tree_at(_tables, system, tables).rhs(y)


class _Forward(eqx.Module):
    """The state y and its sensitivities s_p = dy/dp: d/dt [y, s] = [f, J s_p + df/dp]."""

    system: object
    tables: list
    tangents: list
    p: int = eqx.field(static=True)

    @property
    def n(self) -> int:
        return self.system.size

    def rhs(self, Y):
        n = self.n
        y = Y[:n]
        S = Y[n:].reshape(self.p, n)

        def one(s, dT):
            return jax.jvp(lambda yy, T: _rhs_with(self.system, T, yy), (y, self.tables),
                           (s, dT))[1]

        dS = jax.vmap(one)(S, self.tangents)
        return jnp.concatenate([self.system.rhs(y), dS.reshape(-1)])

    @property
    def jac_blocks(self) -> int:
        return self.p + 1

    def jac(self, Y):
        """The diagonal block J of the Newton matrix (`ndf`: one block per state and
        tangent); the coupling d(J s)/dy is left out, which costs the Newton iteration
        nothing it needs (it converges on the tangents one iteration behind the state)."""
        return self.system.jac(Y[: self.n])


def _grid_of(scene, ds, kernel, closure):
    """The grid `solve` ended on."""
    if not is_auto(scene):
        return None
    for g in auto_grids(scene, kernel=kernel, closure=closure):
        if g.max_size == int(ds.attrs["max_size"]):
            return g
    raise RuntimeError(f"scene {scene.name!r}: the grid of the solve (max_size "
                       f"{ds.attrs['max_size']}) is not among its automatic grids")


def sensitivity(scene, fields, *, kernel=None, closure=None) -> xr.Dataset:
    """alpha_inf, tau_inf and their derivatives with respect to `fields` (dotted scene
    fields, `SENSITIVITY_FIELDS`) at the scene's steady state, by differentiation.

    Returns a Dataset with alpha_inf, tau_inf (those of `solve(scene)`), d_alpha_inf and
    d_tau_inf (dim field), d_concentration (field, size: d steady_concentration / d field,
    per l_f^3), field_value (the scene's values). kernel / closure as in `solve`; a kernel
    or closure given as arrays does not depend on scene fields (only collision_efficiency,
    breakup_rate_factor and N0 then move it). The grid is the one `solve` used, held fixed.
    Raises ValueError for an unknown field and `NotSteady` when the scene has no steady
    state.
    """
    fields = [fields] if isinstance(fields, str) else list(fields)
    if not fields:
        raise ValueError("fields is empty: give at least one of "
                         + ", ".join(repr(f) for f in SENSITIVITY_FIELDS))
    if len(set(fields)) != len(fields):
        raise ValueError(f"fields {fields} repeat a field: give each once")
    directions = [_direction(scene, f) for f in fields]
    values = np.array([_field_value(scene, f) for f in fields])
    # the forward sensitivities are integrated for p d/dp (state-sized), divided back below
    scales = np.where(values != 0.0, np.abs(values), 1.0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        ds = solve(scene, kernel=kernel, closure=closure, snapshots=2)
    if not ds.attrs["steady"]:
        raise NotSteady(f"scene {scene.name!r} reaches no steady state: alpha_inf and "
                         f"tau_inf have no derivatives")
    law = shear_laws.shear_law(scene)
    model = build_model(scene, kernel=kernel, closure=closure,
                        grid=_grid_of(scene, ds, kernel, closure), law=law)
    name_k = scene.meanfield.kernel if kernel is None else kernel
    name_k = name_k if isinstance(name_k, str) else None
    system, tables, tangents = _systems(scene, model, name_k, law, directions)
    grid = model.grid
    K = grid.K
    x = jnp.asarray(grid.x)
    mass = model.total_mass
    dmass = np.array([d.log_mass for d in directions]) * mass          # d M / d field
    n = jnp.asarray(ds[names.STEADY_DISTRIBUTION].values / model.box_volume)
    extra = jnp.zeros(system.size - K)

    def G(nn):
        y = jnp.concatenate([nn, extra])
        f = system.rhs(y)[:K]
        return f.at[0].set(mass - jnp.dot(x, nn)), system.jac(y)[:K, :K].at[0].set(-x)

    for _ in range(3):              # Newton polish of the steady state solve() reached
        g, Jt = G(n)
        n = n - jnp.linalg.solve(Jt, g)
    y = jnp.concatenate([n, extra])
    _, Jt = G(n)
    fp = jax.vmap(lambda dT: jax.jvp(lambda T: _rhs_with(system, T, y), (tables,),
                                     (dT,))[1])(tangents)[:, :K]
    Gp = fp.at[:, 0].set(jnp.asarray(dmass))
    dn = -jnp.linalg.solve(Jt, Gp.T).T                                  # [field, K]
    N = float(n.sum())
    alpha_ss = float(jnp.dot(x, n)) / N
    d_alpha = np.asarray((x[None, :] - alpha_ss) @ dn.T / N).reshape(-1)
    d_tau, d_alpha_t = _tau_sensitivity(scene, model, system, tables, tangents, scales,
                                        dmass / mass)
    import xarray as xr

    var = names.variable
    coords = size_coords(grid) | {names.FIELD: var(names.FIELD, np.array(fields, dtype=str))}
    out = xr.Dataset(
        {names.ALPHA_INF: var(names.ALPHA_INF, float(ds.attrs["alpha_inf"])),
         names.TAU_INF: var(names.TAU_INF, float(ds.attrs["tau_inf"])),
         names.FIELD_VALUE: var(names.FIELD_VALUE, values),
         names.D_ALPHA_INF: var(names.D_ALPHA_INF, d_alpha,
                                comment="implicit-function theorem at the steady state"),
         names.D_TAU_INF: var(names.D_TAU_INF, d_tau,
                              comment="forward sensitivity of the transient"),
         names.D_CONCENTRATION: var(names.D_CONCENTRATION, np.asarray(dn))},
        coords=coords)
    rel = np.abs(d_alpha_t - d_alpha) / np.maximum(np.abs(d_alpha), 1e-300)
    out.attrs = {**{k: v for k, v in ds.attrs.items()},
                 "alpha_inf_direct": alpha_ss,
                 "d_alpha_inf_transient_rdiff": float(np.max(rel)) if rel.size else 0.0,
                 "method": "implicit-function theorem (steady state), forward sensitivity "
                           "(tau_inf)"}
    return out


def _tau_sensitivity(scene, model, system, tables, tangents, scales, dlog_mass):
    """(d tau_inf / d field, d alpha_inf / d field at the end of the transient)."""
    mf = scene.meanfield
    K = model.grid.K
    p = len(scales)
    n_state = system.size
    # tangents scaled to p d/dp, so the sensitivities have the concentrations' size
    scaled = jax.tree.map(lambda a: a * jnp.asarray(scales).reshape((p,) + (1,) * (a.ndim - 1)),
                          tangents)
    fwd = _Forward(system=system, tables=tables, tangents=scaled, p=p)
    y0 = np.concatenate([model.n0, np.zeros(n_state - K)])
    S0 = (scales * dlog_mass)[:, None] * y0[None, :]                   # d n0 = n0 d ln N0
    Y0 = np.concatenate([y0, S0.reshape(-1)])
    # steady when the concentrations are, as in `solve` (the sensitivities relax with the
    # same Jacobian; their mass component drifts with the derivative of any outflow at the
    # grid's end, which tau's formula cancels)
    mask = np.zeros(Y0.size)
    mask[:K] = 1.0
    t_end = 100.0 * float(scene.run.t_end)
    res = ndf_solve(fwd, Y0, np.zeros(1), rtol=mf.rtol, atol=mf.atol, t_end=t_end,
                    steady_mask=mask)
    if int(res.status) != 2:
        raise NotSteady(f"scene {scene.name!r}: the forward sensitivities reach no steady "
                         f"state by t = {float(res.t):.6g} (status {int(res.status)})")
    Y = np.asarray(res.y)
    yT = Y[:n_state]
    S = Y[n_state:].reshape(p, n_state) / scales[:, None]
    x = model.grid.x
    n = yT[:K]
    N = n.sum()
    a = float(x @ n / N)
    q = float(yT[K + 1])
    da = (S[:, :K] @ (x - a)) / N
    dq = S[:, K + 1]
    return -dq / a + q * da / a**2, da
