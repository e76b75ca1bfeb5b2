"""The synthetic flow at the aggregates (docs/physics.md#flow; paper Eqs. 20-22).

u(x, t) = sum_k 2 Re(u_k(t) exp(i 2 pi k.x / L)) over one of each +/-k pair, with
u_k = (I - k k^T / |k|^2) v_k and every complex component of v_k an Ornstein-Uhlenbeck
process of stationary variance E(|k|) (E/2 for the real and for the imaginary part). The mode
set, E(|k|) and sigma(k) come from `compare.physics.modes` (its `FlowModes`) with the
normalisation of `compare.physics.shear.flow_modes`, so this flow and the mean-field closures
share one law of S.

The series is summed at points by the compiled kernels of `flow_sums`.

Shapes: x [n, 3] positions in [0, L); v, u_hat [M, 3] complex amplitudes; u [n, 3].
"""

from __future__ import annotations

import math

import numpy as np

from compare.base.jit import jit
from compare.physics.modes import FlowModes, ou_coefficients, project
from compare.physics.shear import flow_modes

from .flow_sums import gradient_sum, velocity_sum

__all__ = [
    "modes_from_scene",
    "stationary_amplitudes",
    "ou_step",
    "projected",
    "shear_bound",
    "velocity",
    "shear",
    "velocity_gradient",
    "StepFlow",
]


def modes_from_scene(scene) -> FlowModes:
    """The mode set of `scene`, normalised so that <S> = flow.mean_shear."""
    return flow_modes(scene)


def _kmax(modes: FlowModes) -> int:
    """Largest |k_d| over the axes: the highest phase-factor power needed."""
    return int(np.abs(modes.k).max())


def _complex_normal(rng: np.random.Generator, shape) -> np.ndarray:
    """xi_r + i xi_i with independent standard normal parts."""
    z = rng.standard_normal((*shape, 2))
    return z[..., 0] + 1j * z[..., 1]


def stationary_amplitudes(modes: FlowModes, rng: np.random.Generator) -> np.ndarray:
    """v_k [M, 3] drawn from the OU stationary law (E|v|^2 = E per component), so the flow
    starts stationary and its statistics do not drift at t = 0."""
    return np.sqrt(modes.E / 2.0)[:, None] * _complex_normal(rng, (modes.k.shape[0], 3))


def ou_step(v: np.ndarray, modes: FlowModes, h: float, rng: np.random.Generator) -> np.ndarray:
    """Exact OU update over h: v e^(-h/tau_f) + sigma sqrt(tau_f (1 - e^(-2h/tau_f)) / 2) xi."""
    decay, noise = ou_coefficients(modes, h)
    return v * decay + noise[:, None] * _complex_normal(rng, v.shape)


def projected(modes: FlowModes, v: np.ndarray) -> np.ndarray:
    """u_k = (I - k k^T/|k|^2) v_k, so that k . u_k = 0 (incompressible)."""
    return project(modes.k, v)


def shear_bound(modes: FlowModes, u_hat: np.ndarray) -> float:
    """An upper bound of S over the whole box for these amplitudes.

    S_ij = sum_k Re(A_k e^(i theta_k)) with A_k = i (2 pi / L)(k u_k^T + u_k k^T), and
    |Re(A e^(i theta))|_F <= |A|_F = (2 pi / L) sqrt(2) |k| |u_k| (k . u_k = 0), so
    S = sqrt(2) |S_ij|_F <= 2 (2 pi / L) sum_k |k| |u_k|. Aggregates whose S_crit exceeds
    it cannot break at this step, and their gradient is not needed.
    """
    kn = np.sqrt((modes.k.astype(float) ** 2).sum(1))
    terms = np.empty(kn.shape[0])
    u_hat = np.ascontiguousarray(u_hat, dtype=np.complex128)
    return _scaled_bound(_bound_terms(u_hat, kn, terms), terms, modes.L)


def _scaled_bound(s: float, terms: np.ndarray, L: float) -> float:
    """2 (2 pi / L) sum_k |k| |u_k| (with a margin for its round-off) from `_bound_terms`."""
    if s < 0.0:
        s = terms.sum()
    return float(2.0 * (2.0 * np.pi / L) * s) * (1.0 + 1e-12)


def _mode_arrays(modes: FlowModes, u_hat: np.ndarray):
    """Kernel inputs: wave vectors and 2 u_k split into real and imaginary parts."""
    u2 = 2.0 * np.asarray(u_hat, dtype=np.complex128)
    return (np.ascontiguousarray(modes.k, dtype=np.int64), np.ascontiguousarray(u2.real),
            np.ascontiguousarray(u2.imag), 2.0 * np.pi / modes.L, _kmax(modes))


def velocity(modes: FlowModes, u_hat: np.ndarray, x: np.ndarray, out=None, lo=0, hi=None):
    """u at x[lo:hi] (written into out[lo:hi]); returns out."""
    x = np.ascontiguousarray(x, dtype=float)
    hi = x.shape[0] if hi is None else hi
    if out is None:
        out = np.zeros((x.shape[0], 3))
    kk, ur, ui, w, K = _mode_arrays(modes, u_hat)
    velocity_sum(x, lo, hi, kk, ur, ui, w, K, out)
    return out


def shear(modes: FlowModes, u_hat: np.ndarray, x: np.ndarray, rows=None) -> np.ndarray:
    """S = sqrt(2 S_ij S_ij) at x[rows] (all points when rows is None)."""
    x = np.ascontiguousarray(x, dtype=float)
    rows = np.arange(x.shape[0]) if rows is None else np.ascontiguousarray(rows, np.int64)
    S = np.empty(rows.shape[0])
    kk, ur, ui, w, K = _mode_arrays(modes, u_hat)
    gradient_sum(x, rows, kk, ur, ui, w, K, S, np.empty((0, 3, 3)))
    return S


def velocity_gradient(modes: FlowModes, u_hat: np.ndarray, x: np.ndarray):
    """(S, G) at every point of x: shear [n] and gradient G[n, i, j] = du_i/dx_j."""
    x = np.ascontiguousarray(x, dtype=float)
    rows = np.arange(x.shape[0])
    S = np.empty(rows.shape[0])
    G = np.empty((rows.shape[0], 3, 3))
    kk, ur, ui, w, K = _mode_arrays(modes, u_hat)
    gradient_sum(x, rows, kk, ur, ui, w, K, S, G)
    return S, G


@jit
def _block_sum(a, lo, n):
    """a[lo:lo + n].sum() for n <= 128 in NumPy's order (its pairwise sum's leaf: 8 running
    sums, then the rest), so that a bound summed here has np.sum's bits."""
    if n < 8:
        res = 0.0
        for i in range(lo, lo + n):
            res += a[i]
        return res
    r = np.empty(8)
    for j in range(8):
        r[j] = a[lo + j]
    i = 8
    while i < n - n % 8:
        for j in range(8):
            r[j] += a[lo + i + j]
        i += 8
    res = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]))
    while i < n:
        res += a[lo + i]
        i += 1
    return res


@jit
def _bound_terms(u_hat, kn, terms):
    """The terms |k| |u_k| of `shear_bound`'s sum into terms; returns their sum in NumPy's
    order when there are at most 128 (else -1: `_scaled_bound` sums them)."""
    M = u_hat.shape[0]
    for m in range(M):
        sq = 0.0
        for c in range(3):
            re = u_hat[m, c].real
            im = u_hat[m, c].imag
            sq += re * re + im * im
        terms[m] = kn[m] * math.sqrt(sq)
    return _block_sum(terms, 0, M) if M <= 128 else -1.0


@jit
def _amplitudes(v, unit, kn, u_hat, ur, ui, terms):
    """u_hat = (I - k k^T / |k|^2) v in NumPy's order of operations (`projected`), ur + i ui
    = 2 u_hat (the kernels' inputs), and `_bound_terms` of u_hat."""
    for m in range(v.shape[0]):
        dr = 0.0
        di = 0.0
        for c in range(3):
            dr += v[m, c].real * unit[m, c]
            di += v[m, c].imag * unit[m, c]
        for c in range(3):
            re = v[m, c].real - unit[m, c] * dr
            im = v[m, c].imag - unit[m, c] * di
            u_hat[m, c] = complex(re, im)
            ur[m, c] = 2.0 * re
            ui[m, c] = 2.0 * im
    return _bound_terms(u_hat, kn, terms)


@jit
def _ou_update(v, decay, noise, z, out):
    """out = v decay + noise (z_r + i z_i) (`ou_step`)."""
    for m in range(v.shape[0]):
        for c in range(3):
            out[m, c] = complex(v[m, c].real * decay + noise[m] * z[m, c, 0],
                                v[m, c].imag * decay + noise[m] * z[m, c, 1])


class StepFlow:
    """A run's flow work per step, with the inputs of the kernels made once: `set` projects
    the amplitudes and bounds S over the box in one compiled call, then `velocity` and
    `shear` evaluate the flow at points and `ou_step` moves the amplitudes on. The same bits
    as `projected`, `shear_bound` (one code for the bound), `velocity`, `shear` and `ou_step`
    (tests/particle_model/test_flow.py), without their per-call NumPy work (about 30 us a
    step)."""

    def __init__(self, modes: FlowModes, h: float):
        self.modes = modes
        k = np.asarray(modes.k, dtype=float)
        self.k = np.ascontiguousarray(modes.k, dtype=np.int64)
        self.unit = np.ascontiguousarray(k / np.sqrt((k * k).sum(-1, keepdims=True)))
        self.kn = np.sqrt((k ** 2).sum(1))
        self.w = 2.0 * np.pi / modes.L
        self.K = _kmax(modes)
        self.decay, self.noise = ou_coefficients(modes, h)
        M = self.k.shape[0]
        self.u_hat = np.zeros((M, 3), np.complex128)
        self.ur = np.zeros((M, 3))
        self.ui = np.zeros((M, 3))
        self._terms = np.zeros(M)
        self._z_shape = (M, 3, 2)

    def set(self, v_hat: np.ndarray) -> float:
        """Project v_hat into `u_hat` (kept until the next call); returns the box-wide bound
        of S for it."""
        s = _amplitudes(v_hat, self.unit, self.kn, self.u_hat, self.ur, self.ui, self._terms)
        return _scaled_bound(s, self._terms, self.modes.L)

    def velocity(self, x: np.ndarray, out: np.ndarray, lo: int, hi: int) -> None:
        """u at x[lo:hi] into out[lo:hi], for the amplitudes of the last `set`."""
        velocity_sum(x, lo, hi, self.k, self.ur, self.ui, self.w, self.K, out)

    def shear(self, x: np.ndarray, rows: np.ndarray) -> np.ndarray:
        """S at x[rows], for the amplitudes of the last `set`."""
        S = np.empty(rows.shape[0])
        gradient_sum(x, rows, self.k, self.ur, self.ui, self.w, self.K, S, np.empty((0, 3, 3)))
        return S

    def ou_step(self, v_hat: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """The exact OU update over the step (a new array)."""
        out = np.empty_like(v_hat)
        _ou_update(v_hat, self.decay, self.noise, rng.standard_normal(self._z_shape), out)
        return out
