"""Calibrating the mean field on particle runs (docs/meanfield.md#calibration).

`calibrate(observations, base)` fits the mean field's correction factors (by default
meanfield.collision_efficiency and meanfield.breakup_rate_factor, `PARAMETERS`) to the
particle model's alpha_inf and tau_inf over a set of parameter points, by weighted least
squares with the exact gradients of `smoluchowski_model.sensitivity`
(`scipy.optimize.least_squares`, trust region, in the logarithms of the factors), holding
out some points to show whether the fit predicts them.

- Observations (`read_points`): the particle rows of a points table such as the paper
  study's `reports/paper/points.csv` (model "particle"), pooled per parameter point into
  the mean of the realizations with its standard error (their standard deviation over the
  square root of their number; one realization: its own error). `keys` restricts the table
  to the rows a plan has (the study's: `reports.study.Study.rows`), so that superseded rows
  (a point's earlier, shorter run) and points the plan dropped are not fitted. A point with
  a realization without a steady window (steady false: not settled, or stopped by runaway
  growth) is left out whole, as the study's page leaves it out: the survivors' mean would be
  biased towards the realizations that did settle.
- Residuals: (mean field - particles) / standard error for each target, the standard error
  floored at `SE_FLOOR` of the value (a point with one realization and no error would
  otherwise weigh without bound).
- Uncertainties: the covariance (J^T J)^-1 of the weighted residuals' Jacobian at the
  solution, i.e. the realization errors propagated to the fitted factors; with the reduced
  chi^2 (a value well above 1 says the mean field cannot follow the particles within their
  errors, whatever the factors) and the uncertainties scaled by its square root.
- Held-out points: every k-th point (`holdout_every`) or those matching column = value
  (`holdout`, e.g. "variant=uniform"); their errors before (the base scene's factors) and
  after the fit are the measure of predictive power.
"""

from __future__ import annotations

import csv
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from compare.analysis.calibration_solves import Solves
from compare.base.errors import UsageError
from compare.base.scene import CALIBRATED, Scene

__all__ = ["PARAMETERS", "TARGETS", "Observation", "Points", "Calibration", "read_points",
           "point_scene", "calibrate", "holdout_mask", "SE_FLOOR"]

PARAMETERS = CALIBRATED
TARGETS = ("alpha_inf", "tau_inf")
SE_FLOOR = 1e-3            # relative: the smallest standard error a residual is divided by
LOG_BOUND = 5.0            # the fit keeps each factor within exp(+-5) of its start
FIRST_STEP = 0.25          # the first trust region: factors within exp(+-0.25) of the start
FAILED_RESIDUAL = 1e6      # residual of a trial point without a steady state
# points-table column: (scene field, type)
POINT_FIELDS = {"rule": ("aggregates.rule", str),
                "zeta_threshold": ("aggregates.zeta_threshold", "zeta"),
                "gamma": ("aggregates.gamma", float), "N0": ("particles.N0", int),
                "df": ("aggregates.df", float), "dt": ("run.dt", float),
                "W1": ("particles.W1", float), "t_end": ("run.t_end", float)}


@dataclass(frozen=True)
class Observation:
    """A parameter point's particle result: means over its realizations with their
    standard errors. `changes`: the dotted scene fields of the point; `columns`: its columns
    in the points table (for labels and hold-out selection)."""

    label: str
    changes: dict
    columns: dict
    alpha_inf: float
    alpha_inf_se: float
    tau_inf: float
    tau_inf_se: float
    realizations: int

    def value(self, target: str) -> float:
        return getattr(self, target)

    def error(self, target: str) -> float:
        return getattr(self, f"{target}_se")


def _convert(column: str, text: str):
    kind = POINT_FIELDS[column][1]
    if kind is str:
        return text
    if kind == "zeta":
        return "rule" if text == "rule" else float(text)
    if kind is int:
        return int(float(text))
    return float(text)


def _pooled(values, errors):
    values = np.asarray(values, dtype=float)
    if values.size >= 2:
        return float(values.mean()), float(values.std(ddof=1) / math.sqrt(values.size))
    return float(values[0]), float(errors[0])


@dataclass(frozen=True)
class Points:
    """The observations of a points table and the points left out of them, each as
    "label: why"."""

    observations: list
    left_out: tuple = ()


def read_points(path: str | Path, *, keys=None) -> Points:
    """The particle observations of a points table (columns: model, the point columns of
    `POINT_FIELDS` that it has, alpha_inf, alpha_inf_se, tau_inf, tau_inf_se, steady; an
    optional variant names the point; key where `keys` is given), one per parameter point,
    in the table's order. keys: the row keys to read (None: every row). A point any of whose
    realizations has no steady state is left out whole (`Points.left_out`)."""
    path = Path(path)
    try:
        with path.open(newline="") as fh:
            rows = list(csv.DictReader(fh))
    except OSError as exc:
        raise FileNotFoundError(f"points table {path} cannot be read: {exc}") from None
    if not rows:
        raise UsageError(f"points table {path} has no rows")
    need = {"model", "alpha_inf", "tau_inf"} | ({"key"} if keys is not None else set())
    missing = sorted(need - set(rows[0]))
    if missing:
        raise UsageError(f"points table {path} lacks the column {missing[0]!r}: it needs "
                         + ", ".join(sorted(need)))
    keys = None if keys is None else set(keys)
    columns = [c for c in POINT_FIELDS if c in rows[0]]
    groups: dict[tuple, list[dict]] = {}
    for row in rows:
        if row["model"] != "particle" or (keys is not None and row["key"] not in keys):
            continue
        key = tuple(row[c] for c in columns) + (row.get("variant", ""),)
        groups.setdefault(key, []).append(row)
    out, left_out = [], []
    for key, members in groups.items():
        cols = {c: _convert(c, v) for c, v in zip(columns, key)}
        changes = {POINT_FIELDS[c][0]: v for c, v in cols.items()}
        variant = key[-1]
        label = " ".join([variant or cols.get("rule", "")]
                         + [f"{c}={cols[c]:g}" for c in ("gamma", "N0", "df", "dt", "W1")
                            if c in cols])
        unsteady = sum(not _steady(r) for r in members)
        if unsteady:
            left_out.append(f"{label}: {unsteady} of {len(members)} realizations without "
                            f"a steady state")
            continue
        errs = {t: [float(r.get(f"{t}_se") or 0.0) for r in members] for t in TARGETS}
        a, a_se = _pooled([float(r["alpha_inf"]) for r in members], errs["alpha_inf"])
        t, t_se = _pooled([float(r["tau_inf"]) for r in members], errs["tau_inf"])
        out.append(Observation(label=label, changes=changes,
                               columns={**{k: str(v) for k, v in cols.items()},
                                        "variant": variant},
                               alpha_inf=a, alpha_inf_se=a_se, tau_inf=t, tau_inf_se=t_se,
                               realizations=len(members)))
    if not out:
        raise UsageError(f"points table {path} has no point whose particle rows all have "
                         f"a steady alpha_inf and tau_inf (model = 'particle', steady not "
                         f"false" + (", key among the plan's" if keys is not None else "")
                         + ")")
    return Points(out, tuple(left_out))


def _steady(row: dict) -> bool:
    """Whether a particle row has a steady state: steady not false, finite values."""
    if row.get("steady", "true").strip().lower() == "false":
        return False
    try:
        return math.isfinite(float(row["alpha_inf"])) and math.isfinite(float(row["tau_inf"]))
    except ValueError:
        return False


def point_scene(base: Scene, obs: Observation, *, closure: str | None = None) -> Scene:
    """The mean-field scene of an observation: the base scene with the point's fields (and
    the closure, where given)."""
    changes = dict(obs.changes)
    if closure is not None:
        changes["meanfield.closure"] = closure
    return base.updated({**changes, "name": f"{base.name}_calibration"})


def holdout_mask(observations, *, every: int | None = None,
                 where: str | None = None) -> np.ndarray:
    """Which observations are held out: every k-th (k = every; the 2nd, ..., of each k),
    or those whose column equals the value in `where` ("column=value", e.g.
    "variant=uniform" or "gamma=4"); neither: none."""
    n = len(observations)
    if every is not None and where is not None:
        raise UsageError("hold out by one rule: every k-th point or column=value, not both")
    if every is not None:
        if int(every) < 2:
            raise UsageError(f"holdout every = {every!r} is out of range: must be an "
                             f"integer >= 2 (every k-th point held out)")
        return (np.arange(n) % int(every)) == int(every) - 1
    if where is not None:
        column, sep, value = where.partition("=")
        column, value = column.strip(), value.strip()
        known = sorted(set().union(*(o.columns for o in observations)))
        if not sep or column not in known:
            raise UsageError(f"holdout {where!r} is not column=value with a column among "
                             + ", ".join(known))

        def same(text):
            try:
                return float(text) == float(value)
            except ValueError:
                return text == value

        return np.array([same(o.columns.get(column, "")) for o in observations])
    return np.zeros(n, dtype=bool)


@dataclass
class Calibration:
    """A fit's result: factors (start, fitted, their standard errors), the points with
    their particle values and the mean field's before and after, and the fit's record."""

    parameters: tuple
    targets: tuple
    start: np.ndarray
    fitted: np.ndarray
    sigma: np.ndarray            # from the realization errors (J^T J)^-1
    chi2_red: float
    observations: list
    held_out: np.ndarray         # bool per observation
    before: np.ndarray           # [point, target] mean field at the start
    after: np.ndarray            # [point, target] mean field at the fitted factors
    evaluations: int
    wall_s: float
    closure: str
    base: str
    message: str = ""
    notes: list = field(default_factory=list)

    @property
    def sigma_scaled(self) -> np.ndarray:
        return self.sigma * math.sqrt(max(self.chi2_red, 1.0))

    def observed(self) -> np.ndarray:
        return np.array([[o.value(t) for t in self.targets] for o in self.observations])

    def errors(self) -> np.ndarray:
        return np.array([[o.error(t) for t in self.targets] for o in self.observations])

    def relative_errors(self, which: str, held_out: bool = True) -> np.ndarray:
        """rms over the (held-out or fitted) points of (mean field - particles) /
        particles, per target."""
        pred = self.before if which == "before" else self.after
        sel = self.held_out if held_out else ~self.held_out
        if not np.any(sel):
            return np.full(len(self.targets), np.nan)
        rel = (pred[sel] - self.observed()[sel]) / self.observed()[sel]
        return np.sqrt(np.mean(rel**2, axis=0))

    def table(self) -> str:
        lines = [f"calibration of the mean field ({self.closure}) on {len(self.observations)} "
                 f"particle points ({int(self.held_out.sum())} held out), "
                 f"{self.evaluations} evaluations, {self.wall_s:.1f} s",
                 f"{'parameter':<34} {'start':>8} {'fitted':>10} {'+-':>9} {'+- scaled':>10}"]
        for p, s0, v, e, es in zip(self.parameters, self.start, self.fitted, self.sigma,
                                   self.sigma_scaled):
            lines.append(f"{p:<34} {s0:8.4g} {v:10.5g} {e:9.3g} {es:10.3g}")
        lines.append(f"reduced chi^2 of the fit: {self.chi2_red:.3g}")
        for t, b, a in zip(self.targets, self.relative_errors("before"),
                           self.relative_errors("after")):
            lines.append(f"held-out rms relative error of {t}: {b:.3g} before, {a:.3g} after")
        return "\n".join(lines)


def calibrate(observations, base: Scene, *, parameters=PARAMETERS, targets=TARGETS,
              closure: str | None = None, held_out=None, progress=None,
              max_nfev: int = 30, solves: Path | None = None,
              left_out=()) -> Calibration:
    """Fit `parameters` (dotted mean-field fields of `smoluchowski_model.SENSITIVITY_FIELDS`,
    positive; the base scene's values are the start) to the particle `targets` of the
    observations that are not `held_out` (bool per observation), by weighted least squares
    in the logarithms of the factors with exact Jacobians. closure: the mean-field closure
    (default: the base scene's). progress(point, theta, values): called after each solve.
    solves: a file that keeps every solve as it finishes (`calibration_solves.Solves`): a
    calibration run again with it after an interruption reads those instead of solving
    again.
    left_out: the points the table left out ("label: why", `Points.left_out`), named in the
    notes.
    """
    from scipy.optimize import least_squares

    from smoluchowski_model.sensitivity import SENSITIVITY_FIELDS

    parameters = tuple(parameters)
    targets = tuple(targets)
    fittable = [f for f in SENSITIVITY_FIELDS if f != "particles.N0"]
    for p in parameters:
        if p not in fittable:
            raise UsageError(f"parameter {p!r} cannot be fitted: must be one of "
                             + ", ".join(repr(f) for f in fittable))
    if not parameters or len(set(parameters)) != len(parameters):
        raise UsageError(f"parameters {list(parameters)}: give one or more, each once")
    bad = sorted(set(targets) - set(TARGETS))
    if bad or not targets:
        raise UsageError(f"target {bad[0] if bad else None!r} is unknown: must be among "
                         + ", ".join(repr(t) for t in TARGETS))
    observations = list(observations)
    n = len(observations)
    held = np.zeros(n, dtype=bool) if held_out is None else np.asarray(held_out, dtype=bool)
    if held.shape != (n,):
        raise UsageError(f"held_out has {held.size} entries for {n} observations")
    fit_idx = np.flatnonzero(~held)
    if fit_idx.size == 0:
        raise UsageError("every point is held out: keep at least one to fit")
    if fit_idx.size * len(targets) < len(parameters):
        raise UsageError(f"{fit_idx.size} fitted points x {len(targets)} targets cannot "
                         f"determine {len(parameters)} parameters")
    closure = base.meanfield.closure if closure is None else closure
    scenes = [point_scene(base, o, closure=closure) for o in observations]
    start = np.array([float(getattr(getattr(base, p.split(".")[0]), p.split(".")[1]))
                      for p in parameters])
    obs = np.array([[o.value(t) for t in targets] for o in observations])
    err = np.array([[max(o.error(t), SE_FLOOR * abs(o.value(t))) for t in targets]
                    for o in observations])
    model = Solves(scenes, parameters, targets, progress, path=solves)
    t0 = time.perf_counter()

    def residuals(u):
        vals, _ = model(np.exp(u), fit_idx)
        r = ((vals - obs[fit_idx]) / err[fit_idx]).reshape(-1)
        # a point without a steady state: a residual no step is accepted with
        return np.where(np.isfinite(r), r, FAILED_RESIDUAL)

    def jacobian(u):
        theta = np.exp(u)
        _, ders = model(theta, fit_idx)
        J = ders * theta[None, None, :] / err[fit_idx][:, :, None]
        return J.reshape(-1, len(parameters))

    u0 = np.log(start)
    res = least_squares(residuals, u0, jac=jacobian, method="trf", max_nfev=max_nfev,
                        bounds=(u0 - LOG_BOUND, u0 + LOG_BOUND), x_scale=FIRST_STEP)
    theta = np.exp(res.x)
    J = jacobian(res.x)
    dof = max(J.shape[0] - J.shape[1], 1)
    chi2_red = float(np.sum(res.fun**2) / dof)
    notes = [f"left out: {why}" for why in left_out]
    try:
        cov_u = np.linalg.inv(J.T @ J)
        sigma = theta * np.sqrt(np.maximum(np.diag(cov_u), 0.0))
    except np.linalg.LinAlgError:
        sigma = np.full(theta.shape, np.inf)
        notes.append("the fitted points do not determine the factors (singular J^T J)")
    if J.shape[0] == J.shape[1]:
        notes.append("as many residuals as factors: the fit is exact and the reduced chi^2 "
                     "has no degrees of freedom (shown with one)")
    all_idx = np.arange(n)
    before, _ = model(start, all_idx)
    after, _ = model(theta, all_idx)
    if model.reused:
        notes.append(f"{model.reused} solves read from {solves}, where an interrupted run of "
                     f"this calibration left them")
    if model.failures:
        notes.append(f"{len(model.failures)} trial solves reached no steady state and were "
                     f"rejected (first: {model.failures[0]})")
    return Calibration(parameters=parameters, targets=targets, start=start, fitted=theta,
                       sigma=sigma, chi2_red=chi2_red, observations=observations,
                       held_out=held, before=before, after=after,
                       evaluations=model.evaluations, wall_s=time.perf_counter() - t0,
                       closure=str(closure), base=base.name, message=str(res.message),
                       notes=notes)


def print_progress(stream=sys.stderr):
    """A progress callback printing one line per mean-field solve."""
    def report(i, theta, values):
        print(f"calibrate: point {i}: factors " + ", ".join(f"{v:.5g}" for v in theta)
              + " -> " + ", ".join(f"{v:.5g}" for v in values), file=stream, flush=True)
    return report
