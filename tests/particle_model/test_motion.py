"""The exact exponential motion update (docs/numerics.md#motion-update): terminal settling, the
inertialess limit, and first-order convergence to a fine-step reference at St ~ h."""

import math

import numpy as np

from compare.base.scene import Scene
from compare.physics import aggregates as laws
from compare.physics import modes as mode_laws
from particle_model import flow, motion


def _scene(St1, W1=0.1):
    return Scene(name="test").updated({"particles.St1": St1, "particles.W1": W1})


def _one(a, v, u, tables, h):
    A = np.array([a], np.int64)
    dx = np.zeros((1, 3))
    e = np.zeros(1)
    motion.move(tables, A, v, u, h, dx, e)
    return dx[0].copy()


def test_single_aggregate_in_still_fluid_reaches_its_settling_velocity():
    scene = _scene(St1=0.05)
    h = 0.01
    tables = motion.SizeTables.build(scene, h, 64)
    for a in (1, 9, 64):
        St = laws.stokes_number(a, scene.particles.St1, scene.aggregates.df, 0.4)
        W = laws.settling_velocity(a, scene.particles.W1, scene.aggregates.df)
        assert tables.inertial[a]  # h / St < 40: the velocity state is integrated
        v = np.zeros((1, 3))
        u = np.zeros((1, 3))
        steps = int(40 * St / h) + 1
        for _ in range(steps):
            dx = _one(a, v, u, tables, h)
        assert np.allclose(v[0], [0.0, -W, 0.0], rtol=0, atol=1e-12 * W)
        assert np.allclose(dx, [0.0, -W * h, 0.0], rtol=0, atol=1e-12 * W * h)
        # from rest the velocity follows W (e^(-t/St) - 1) exactly, at any step
        v = np.zeros((1, 3))
        for _ in range(7):
            _one(a, v, u, tables, h)
        assert math.isclose(v[0, 1], W * math.expm1(-7 * h / St), rel_tol=1e-12)


def test_update_tends_to_the_inertialess_limit_as_st_goes_to_zero():
    h = 0.01
    rng = np.random.default_rng(5)
    u = rng.normal(size=(1, 3))
    v0 = rng.normal(size=(1, 3))
    errors = []
    for St1 in (1e-3, 3e-4, 1e-5, 1e-6):  # h/St = 10, 33, 1000, 1e4
        tables = motion.SizeTables.build(_scene(St1), h, 4)
        W = tables.W[1]
        v = v0.copy()
        dx = _one(1, v, u, tables, h)
        limit = (u[0] - [0.0, W, 0.0]) * h
        errors.append(np.abs(dx - limit).max())
        assert np.allclose(v[0], u[0] - [0.0, W, 0.0], atol=1e-12 + 50 * St1 / h)
    # the lag term St (V - w)(1 - e^(-h/St)) vanishes linearly in St on both sides of the
    # inertialess switch (h/St = 40), which keeps it: the limit is approached seamlessly
    assert errors[0] > errors[1] > errors[2] > errors[3] > 0.0
    assert math.isclose(errors[0] / errors[1], 1e-3 / 3e-4, rel_tol=0.01)
    assert math.isclose(errors[2] / errors[3], 10.0, rel_tol=1e-6)


def _fine_reference(modes, u_hat, x0, v0, W, St, T, dt):
    """RK4 of dX/dt = V, dV/dt = (u(X) - V - W n)/St in the frozen flow (numpy reference)."""
    n = np.array([0.0, 1.0, 0.0])

    def rhs(y):
        u, _ = mode_laws.strain_from_modes(modes.k, u_hat, modes.L, y[None, :3])
        return np.concatenate([y[3:], (u[0] - y[3:] - W * n) / St])

    y = np.concatenate([x0, v0])
    for _ in range(int(round(T / dt))):
        k1 = rhs(y)
        k2 = rhs(y + 0.5 * dt * k1)
        k3 = rhs(y + 0.5 * dt * k2)
        k4 = rhs(y + dt * k3)
        y = y + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    return y[:3]


def test_exponential_update_converges_at_its_order_to_a_fine_step_reference():
    St1, T = 0.02, 1.0
    scene = _scene(St1)
    modes = flow.modes_from_scene(scene)
    rng = np.random.default_rng(6)
    u_hat = flow.projected(modes, flow.stationary_amplitudes(modes, rng))
    x0 = rng.uniform(0.0, scene.flow.L, 3)
    tables0 = motion.SizeTables.build(scene, 0.01, 4)
    W = tables0.W[2]
    St = laws.stokes_number(2, St1, scene.aggregates.df, scene.particles.density_ratio)
    v0 = flow.velocity(modes, u_hat, x0[None])[0]
    ref = _fine_reference(modes, u_hat, x0, v0, W, St, T, dt=St / 20)
    hs = np.array([0.04, 0.02, 0.01, 0.005])
    errors = []
    for h in hs:  # h / St from 2.8 to 0.35
        tables = motion.SizeTables.build(scene, h, 4)
        x = x0[None].copy()
        v = v0[None].copy()
        u = np.zeros((1, 3))
        for _ in range(int(round(T / h))):
            flow.velocity(modes, u_hat, x, out=u)
            x += _one(2, v, u, tables, h)
        errors.append(np.abs(x[0] - ref).max())
    slope = np.polyfit(np.log(hs), np.log(errors), 1)[0]
    assert abs(slope - motion.ORDER) < 0.2, (slope, errors)
    assert errors[-1] < 0.01 * np.abs(ref - x0).max()
