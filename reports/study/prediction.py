"""The mean field's prediction test and the page's answer: each closure against the
particles at every point whose realizations are all steady, and the dt -> 0 limit of both
models at the base point (shown by reports/study/page.py)."""

from __future__ import annotations

import math

import numpy as np

from reports.study.data import Data, change_text
from reports.study.definition import Point

__all__ = ["prediction_stats", "prediction_lines", "answer_lines", "dt_limit_lines", "dt_fit",
           "point_label", "ALPHA_TOL", "ALPHA_SHARE", "ALPHA_MAX", "TAU_TOL"]


def point_label(p: Point) -> str:
    g, value = p.groups[0]
    return f"{p.variant.name}, " + ("base point" if g == "base" else f"{g} = {value:g}")


# the prediction targets: alpha_inf within 2 SE + 5 % at >= 90 % of the points and within
# 15 % at every one, tau_inf within 10 % at every one
ALPHA_TOL, ALPHA_SHARE, ALPHA_MAX, TAU_TOL = 0.05, 0.90, 0.15, 0.10


def prediction_stats(data: Data, closure: str) -> dict | None:
    """The closure against the particles at every point whose particle realizations are
    all steady (none ran away): counts of the targets met, the worst points, the median."""
    st = {"n": 0, "near": 0, "within": 0, "tau_ok": 0, "worst_a": (0.0, ""),
          "worst_t": (0.0, ""), "da": [], "outside": []}
    for p in data.points:
        v = data.view(p, closure)
        if (v is None or v.alpha_particle is None or v.alpha_meanfield is None
                or not v.alpha_particle.steady or v.runaway):
            continue
        st["n"] += 1
        a, e = v.alpha_particle, v.alpha_meanfield
        if not math.isfinite(e.value):
            st["worst_a"] = (math.inf, point_label(p))
            st["outside"].append(point_label(p))
            continue
        da = e.value / a.value - 1
        dt_ = v.tau_meanfield.value / v.tau_particle.value - 1
        st["da"].append(da)
        st["near"] += abs(e.value - a.value) <= 2 * a.stderr + ALPHA_TOL * a.value
        st["within"] += abs(da) <= ALPHA_MAX
        st["tau_ok"] += abs(dt_) <= TAU_TOL
        if abs(da) > ALPHA_MAX or abs(dt_) > TAU_TOL:
            st["outside"].append(f"{point_label(p)} ({da:+.0%}, tau {dt_:+.0%})")
        st["worst_a"] = max(st["worst_a"], (abs(da), point_label(p)))
        st["worst_t"] = max(st["worst_t"], (abs(dt_), point_label(p)))
    return st if st["n"] else None


def _met(ok: bool) -> str:
    return "met" if ok else "not met"


def prediction_lines(data: Data, closure: str) -> list[str]:
    """Whether the closure predicts the particles: alpha_inf within 2 SE + 5 % at 90 % of
    the points and within 15 % at all, tau_inf within 10 % at all."""
    st = prediction_stats(data, closure)
    if st is None:
        return []
    n, near, within, tau_ok = st["n"], st["near"], st["within"], st["tau_ok"]
    (wa, wa_at), (wt, wt_at) = st["worst_a"], st["worst_t"]
    return [f"- prediction test, mean field {closure} ({n} points): alpha_inf within 2 SE + "
            f"{ALPHA_TOL:.0%} of the particles at {near} ({near / n:.0%}; target "
            f"{ALPHA_SHARE:.0%}: {_met(near >= ALPHA_SHARE * n)}), within {ALPHA_MAX:.0%} at "
            f"{within} (all: {_met(within == n)}; worst {wa:.1%}, {wa_at}); "
            f"tau_inf within {TAU_TOL:.0%} at {tau_ok} (all: {_met(tau_ok == n)}; worst "
            f"{wt:.1%}, {wt_at})."]


def answer_lines(data: Data) -> list[str]:
    """Five lines: which closure agrees, by how much, over which points, where not, and
    the dt caveat."""
    stats = {c: s for c in data.study.closures
             if (s := prediction_stats(data, c)) and s["da"]}   # some finite alpha_inf
    if not stats:
        return ["- no point has both models yet."]
    best = max(stats, key=lambda c: (stats[c]["near"], -np.median(np.abs(stats[c]["da"]))))
    b = stats[best]
    others = ", ".join(f"`{c}` {s['near']} ({np.median(s['da']):+.0%} median)"
                       for c, s in stats.items() if c != best)
    lines = [f"1. The closure that agrees: `{best}`, alpha_inf within 2 SE + 5 % of the "
             f"particles at {b['near']} of {b['n']} points ({b['near'] / b['n']:.0%}); the "
             f"others: {others}.",
             f"2. By how much: alpha_inf median {np.median(b['da']):+.1%}, worst "
             f"{b['worst_a'][0]:.1%} ({b['worst_a'][1]}); tau_inf worst {b['worst_t'][0]:.1%} "
             f"({b['worst_t'][1]}).",
             f"3. Over which points: the {b['n']} points of every sweep whose particle "
             f"realizations are all steady and none ran away (of {len(data.points)}).",
             "4. Where not (alpha_inf beyond 15 % or tau_inf beyond 10 %): "
             + ("; ".join(b["outside"]) if b["outside"] else "none") + "."]
    values = next(v for g, _, v in data.study.groups if g == "dt")
    later = values[min(2, len(values) - 1)]     # 0.0025 in the full study: all variants
    ends = [data.view(data.point("large_scale", dt=d), c) for d, c in
            ((values[0], "formation_crossing"), (later, "formation_crossing"),
             (values[0], best), (later, best))]
    if all(v is not None and v.alpha_meanfield is not None for v in ends):
        f3 = ends[1].alpha_meanfield.value / ends[0].alpha_meanfield.value - 1
        bb = ends[3].alpha_meanfield.value / ends[2].alpha_meanfield.value - 1
        pp = change_text(ends[0].alpha_particle, ends[1].alpha_particle)
        lines.append(f"5. The dt caveat: from run.dt = {values[0]:g} to {later:g} "
                     f"(large-scale base point) the particles' alpha_inf moves {pp}, "
                     f"`{best}`'s {bb:+.1%}, `formation_crossing`'s {f3:+.1%} (it counts every "
                     f"crossing of a rough S and has no dt -> 0 limit: its agreement at "
                     f"dt = {values[0]:g} is an accident of dt).")
    return lines


def dt_fit(dts, values, errors):
    """(limit, its standard error, slope) of value = limit + slope sqrt(dt), weighted least
    squares (weights 1 / error^2; unit weights where every error is 0)."""
    x = np.sqrt(np.asarray(dts, float))
    y = np.asarray(values, float)
    e = np.asarray(errors, float)
    w = 1.0 / e**2 if np.all(e > 0) else np.ones_like(y)
    X = np.stack([np.ones_like(x), x], 1)
    cov = np.linalg.inv(X.T @ (w[:, None] * X))
    beta = cov @ X.T @ (w * y)
    if not np.all(e > 0):
        r = y - X @ beta
        cov = cov * (r @ r / max(y.size - 2, 1))
    return float(beta[0]), float(np.sqrt(cov[0, 0])), float(beta[1])


def dt_limit_lines(data: Data) -> list[str]:
    """Both models' alpha_inf at every dt of the base point (large-scale) and their limit
    dt -> 0 from a fit in sqrt(dt), the approach of a first passage checked every dt."""
    values = next(v for g, _, v in data.study.groups if g == "dt")
    out = []
    for closure in [c for c in data.study.closures if c == "first_passage"] or [None]:
        rows = [(dt, data.view(data.point("large_scale", dt=dt), closure or "formation"))
                for dt in values]
        rows = [(dt, v) for dt, v in rows if v is not None]
        for m, who in (("particle", "particles"), ("meanfield", f"mean field ({closure})")):
            pts = [(dt, getattr(v, f"alpha_{m}")) for dt, v in rows
                   if closure or m == "particle"]
            pts = [(dt, e) for dt, e in pts if e is not None and math.isfinite(e.value)]
            if len(pts) < 3:
                continue
            lim, se, slope = dt_fit([d for d, _ in pts], [e.value for _, e in pts],
                                    [e.stderr for _, e in pts])
            seq = ", ".join(f"{e.value:.4g}" + (f" ± {e.stderr:.2g}" if e.stderr else "")
                            + f" at {d:g}" for d, e in pts)
            out.append(f"- dt -> 0, large-scale base point, {who}: alpha_inf {seq}; a fit in "
                       f"sqrt(dt) gives {lim:.4g} ± {se:.2g} at dt = 0 (slope {slope:+.3g} "
                       f"per sqrt(dt)).")
    return out
