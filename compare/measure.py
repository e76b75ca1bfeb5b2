"""Mean-field kernels measured from particle-run tallies, with Poisson uncertainties.

Collision kernel: a pair of sizes (i, j) collides at the rate K_ij n_i n_j per unit volume,
so over a run K_ij = C_ij V / X_ij, with C_ij the tallied collisions, V = L^3 and the pair
exposure X_ij = int N_i N_j dt (i != j) or int N_i (N_i - 1)/2 dt (i = j). X_ij is summed
over the run's size snapshots when there are at least 20; otherwise it is approximated
by E_i E_j / T from the per-size exposures E_i = int N_i dt (exact only if N_i and N_j do not
co-vary in time), and `exposure_method` says which was used.

Break-up: rate_k = B_k / E_k (events per aggregate per tau_f), and the fragment matrix
D[k, n] = expected number of fragments of size k per break-up event of size n (the whole
cascade), the same layout as the mean-field solver's `daughters`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import xarray as xr

from compare.physics import names
from compare.scene import Scene


@dataclass(frozen=True)
class MeasuredKernel:
    K: np.ndarray              # (S, S) kernel, NaN where the pair was never exposed
    stderr: np.ndarray         # Poisson error, K / sqrt(C)
    collisions: np.ndarray     # (S, S) symmetric counts
    exposure: np.ndarray       # (S, S) pair exposure, box^2 tau_f
    exposure_method: str


@dataclass(frozen=True)
class MeasuredBreakup:
    rate: np.ndarray           # (S,) events per aggregate per tau_f
    rate_stderr: np.ndarray
    daughters: np.ndarray      # (S, S) D[k-1, n-1]
    events: np.ndarray         # (S,) break-up events per parent size
    exposure: np.ndarray       # (S,) aggregates x tau_f


def _pair_exposure(run: xr.Dataset, S: int) -> tuple[np.ndarray, str]:
    t = run[names.TIME].values
    T = float(t[-1] - t[0]) if t.size > 1 else float(t[-1])
    if names.SIZE_SNAPSHOTS in run:
        snaps = run[names.SIZE_SNAPSHOTS]
        ts = snaps[names.SNAPSHOT_TIME].values
        if ts.size >= 20:
            N = np.zeros((ts.size, S))
            vals = snaps.values[:, :S]
            N[:, : vals.shape[1]] = vals
            w = np.gradient(ts)  # trapezoid-like weights on the snapshot grid
            X = (N * w[:, None]).T @ N
            X[np.diag_indices(S)] = ((N * (N - 1) / 2) * w[:, None]).sum(axis=0)
            return X, "snapshots"
    E = np.zeros(S)
    e = run[names.EXPOSURE].values[:S]
    E[: e.size] = e
    X = np.outer(E, E) / T
    X[np.diag_indices(S)] = E * E / (2 * T)
    return X, "product of exposures"


def _dense_pairs(run: xr.Dataset, var: str, S: int) -> np.ndarray:
    c = run[var].values
    out = np.zeros((S, S))
    n = min(S, c.shape[0])
    out[:n, :n] = c[:n, :n]
    return out


def measured_kernel(runs: list[xr.Dataset], scene: Scene, *, max_size: int) -> MeasuredKernel:
    """K_ij for i, j <= max_size from one or more particle runs of the same scene."""
    S = int(max_size)
    V = scene.flow.L ** 3
    C = np.zeros((S, S))
    X = np.zeros((S, S))
    methods = set()
    for run in runs:
        c = _dense_pairs(run, names.COLLISIONS, S)
        C += np.triu(c) + np.triu(c, 1).T   # tallies hold i <= j
        x, method = _pair_exposure(run, S)
        X += x
        methods.add(method)
    with np.errstate(divide="ignore", invalid="ignore"):
        K = np.where(X > 0, C * V / X, np.nan)
        se = np.where(C > 0, K / np.sqrt(np.maximum(C, 1)), np.nan)
    return MeasuredKernel(K, se, C, X, ", ".join(sorted(methods)))


def measured_breakup(runs: list[xr.Dataset], *, max_size: int) -> MeasuredBreakup:
    """Break-up rate and fragment matrix per parent size from particle runs."""
    S = int(max_size)
    B = np.zeros(S)
    E = np.zeros(S)
    F = np.zeros((S, S))       # F[parent-1, fragment-1]
    for run in runs:
        b = run[names.BREAKUPS].values[:S]
        e = run[names.EXPOSURE].values[:S]
        B[: b.size] += b
        E[: e.size] += e
        F += _dense_pairs(run, names.BREAKUP_FRAGMENTS, S)
    with np.errstate(divide="ignore", invalid="ignore"):
        rate = np.where(E > 0, B / E, 0.0)
        rate_se = np.where(E > 0, np.sqrt(B) / E, np.nan)
        D = np.where(B[:, None] > 0, F / np.maximum(B[:, None], 1), 0.0).T
    return MeasuredBreakup(rate, rate_se, D, B, E)
