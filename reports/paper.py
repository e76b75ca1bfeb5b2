"""The paper's figures with both models, the agreement tables, and its findings checked.

    compare report paper --scale reduced

At the paper's own scale (`--scale full`, `make report`) the report is the study of
`reports/study.py`, kept as data in reports/paper/; it uses `findings` below.

Findings of Zahnow, Maerz & Feudel (2011), Sec. 3 and 4.2, each tested on both models:
1. alpha_inf ordering: large-scale > uniform > erosion (at the base point, and at every N0);
2. tau_inf independent of gamma; alpha_inf rising with gamma for every rule, fastest for
   large-scale and slowest for erosion;
3. alpha_inf nearly linear in N0, and tau_inf falling with N0;
4. alpha_inf rising about 100-fold from df = 1.5 to 2.3 (the ratio at those ends where the
   sweep has them, else its exponential rate extrapolated); tau_inf rising with df;
5. distribution shapes, as the number of aggregates per unit radius (dN/dr: a histogram of
   equal-width radius bins, whatever the bins the data are kept on): large-scale a single
   peak at intermediate radii with an exponential tail; erosion a maximum at the smallest
   size; uniform a plateau at small sizes;
6. erosion gives the most fragments per break-up event, large-scale the fewest.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from compare.analysis.agreement import md_cell
from compare.analysis.sweep import get_scale
from compare.base import names
from reports import figures, plots
from reports.pages import provenance, write_page

DF_LOW, DF_HIGH = 1.5, 2.3   # the df range over which the paper finds a ~100-fold rise
MIN_ORDER_POINTS = 2   # the ordering over a sweep needs this many values with all three rules


def _fit_line(x, y):
    x, y = np.asarray(x, float), np.asarray(y, float)
    A = np.vstack([x, np.ones_like(x)]).T
    coef, *_ = np.linalg.lstsq(A, y, rcond=None)
    pred = A @ coef
    ss = ((y - y.mean()) ** 2).sum()
    r2 = 1 - ((y - pred) ** 2).sum() / ss if ss > 0 else 1.0
    return coef, r2


def _mean_fragments(comp) -> float:
    n = np.zeros(0)
    ev = np.zeros(0)
    for r in comp.particle:
        n = np.concatenate([n, r[names.FRAGMENTS].values])
        ev = np.concatenate([ev, r[names.FRAGMENTS_PER_EVENT].values])
    return float((n * ev).sum() / ev.sum()) if ev.sum() > 0 else float("nan")


def distribution_shape(dist: np.ndarray, edges: np.ndarray) -> dict:
    """Shape of a steady size distribution given as counts per radius bin (edges): as dN/dr,
    each count over its bin's width in r, the peak bin, the fits of the right tail (the
    peak's bin on) as an exponential in r (ln dN/dr linear in r: tail_r2) and as a power law
    (linear in ln r: power_r2), and the plateau: min / max of dN/dr over the bins up to the
    peak, the first three at least. log_peak: the peak of dN/d ln r, the figures' axis."""
    d = np.asarray(dist, float)
    edges = np.asarray(edges, float)
    nz = np.flatnonzero(d > 0)
    if nz.size < 3:
        return {"peak": 0, "log_peak": 0, "tail_r2": float("nan"),
                "power_r2": float("nan"), "plateau": float("nan")}
    dens = d / np.diff(edges)
    r = 0.5 * (edges[1:] + edges[:-1])
    peak = int(np.argmax(dens))
    tail = np.arange(peak, nz[-1] + 1)
    tail = tail[d[tail] > 0]
    fits = [_fit_line(x, np.log(dens[tail]))[1] if tail.size >= 3 else float("nan")
            for x in (r[tail], np.log(r[tail]))]
    head = dens[: max(3, peak + 1)]
    return {"peak": peak, "log_peak": int(np.argmax(plots.per_log_radius(d, edges))),
            "tail_r2": float(fits[0]), "power_r2": float(fits[1]),
            "plateau": float(head.min() / head.max())}


def findings(rules: dict, sweeps: dict) -> list[tuple[str, str, str]]:
    """(finding, result per model, verdict) rows."""
    rows = []
    models = [("particles", "particle"), ("mean field", "meanfield")]

    def est(comp, q, m):
        e = getattr(comp, f"{q}_{m}")
        return None if e is None else e.value

    def fitted(sweep, q, m, relative=True, errors=None) -> dict:
        """Per rule, the slope of q (alpha or tau) fitted over the sweep, or with `relative`
        its change over the sweep's range relative to its mean (None where a point lacks
        it). errors, a dict, receives per rule the standard error of that value propagated
        from the points' own (None where a point has none: the mean field)."""
        out = {}
        for rule, pts in sweep.items():
            x = np.array([v for v, _ in pts], float)
            y = np.array([est(c, q, m) or np.nan for _, c in pts])
            if np.isnan(y).any() or x.size < 2:
                out[rule] = None
                continue
            (slope, _), _ = _fit_line(x, y)
            scale = (x.max() - x.min()) / y.mean() if relative else 1.0
            out[rule] = float(slope * scale)
            if errors is not None:
                se = np.array([getattr(c, f"{q}_{m}").stderr for _, c in pts], float)
                w = (x - x.mean()) / ((x - x.mean()) ** 2).sum()  # slope = sum w_i y_i
                errors[rule] = (float(np.sqrt((w ** 2 * se ** 2).sum()) * abs(scale))
                                if (se > 0).all() else None)
        return out

    def with_error(c, se, spec):
        return f"{c:{spec}}" + (f" ± {se:{spec[1:]}}" if se is not None else "")

    all_rules = {"large_scale", "uniform", "erosion"} <= set(rules)
    # 1. ordering
    for label, m in models:
        a = {r: est(c, "alpha", m) for r, c in rules.items()}
        if None in a.values() or not all_rules:
            continue
        ok = a["large_scale"] > a["uniform"] > a["erosion"]
        rows.append((f"alpha_inf: large-scale > uniform > erosion ({label})",
                     ", ".join(f"{r} {v:.3g}" for r, v in a.items()),
                     "reproduced" if ok else "not reproduced"))
    # 2. tau independent of gamma: fitted relative slope over the range below 25 %
    if "gamma" in sweeps:
        for label, m in models:
            se = {}
            change = fitted(sweeps["gamma"], "tau", m, errors=se)
            ok_all = None not in change.values() and all(abs(c) < 0.25 for c in
                                                         change.values())
            parts = [f"{r} {with_error(c, se.get(r), '+.0%')}" for r, c in change.items()
                     if c is not None]
            rows.append((f"tau_inf independent of gamma (change over the range < 25 %, "
                         f"{label})", ", ".join(parts),
                         "reproduced" if ok_all and parts else "not reproduced"))
    # 2b. alpha rises with gamma for every rule, fastest for large-scale, slowest for erosion
    # (Sec. 3.3: the fitted slope d alpha_inf / d gamma over the sweep)
    if "gamma" in sweeps:
        for label, m in models:
            se = {}
            slope = {r: v for r, v in fitted(sweeps["gamma"], "alpha", m, relative=False,
                                             errors=se).items() if v is not None}
            if not {"large_scale", "uniform", "erosion"} <= set(slope):
                continue
            ok = (min(slope.values()) > 0
                  and slope["large_scale"] > slope["uniform"] > slope["erosion"])
            rows.append((f"alpha_inf rises with gamma for every rule, fastest for large-scale, "
                         f"slowest for erosion (fitted d alpha_inf / d gamma, {label})",
                         ", ".join(f"{r} {with_error(v, se.get(r), '+.3g')}"
                                   for r, v in slope.items()),
                         "reproduced" if ok else "not reproduced"))
    # 3. the ordering at every N0 (Sec. 3.4), alpha linear in N0, tau falling
    if "N0" in sweeps and {"large_scale", "uniform", "erosion"} <= set(sweeps["N0"]):
        for label, m in models:
            by_n0 = {}
            for rule, pts in sweeps["N0"].items():
                for n0, c in pts:
                    by_n0.setdefault(n0, {})[rule] = est(c, "alpha", m)
            whole = {n0: a for n0, a in sorted(by_n0.items())
                     if None not in (a.get("large_scale"), a.get("uniform"), a.get("erosion"))}
            if len(whole) < MIN_ORDER_POINTS:
                continue
            bad = [n0 for n0, a in whole.items()
                   if not a["large_scale"] > a["uniform"] > a["erosion"]]
            rows.append((f"alpha_inf: large-scale > uniform > erosion at every N0 ({label})",
                         f"{len(whole) - len(bad)} of {len(whole)} N0 values"
                         + (f" (not at {', '.join(f'{n:g}' for n in bad)})" if bad else ""),
                         "not reproduced" if bad else "reproduced"))
    if "N0" in sweeps:
        for label, m in models:
            parts, lin_ok, fall_ok = [], True, True
            for rule, pts in sweeps["N0"].items():
                n0 = np.array([v for v, _ in pts], float)
                a = np.array([est(c, "alpha", m) or np.nan for _, c in pts])
                tau = np.array([est(c, "tau", m) or np.nan for _, c in pts])
                if np.isnan(a).any():
                    lin_ok = fall_ok = False
                    continue
                (slope, _), r2 = _fit_line(n0, a)
                lin_ok &= r2 > 0.9 and slope > 0
                fall_ok &= bool(np.all(np.diff(tau) < 0))
                parts.append(f"{rule}: R^2 {r2:.3f}, tau {' > '.join(f'{t:.3g}' for t in tau)}")
            rows.append((f"alpha_inf rising nearly linearly in N0 (R^2 > 0.9), tau_inf falling "
                         f"({label})", "; ".join(parts),
                         "reproduced" if lin_ok and fall_ok and parts else "not reproduced"))
    # 4. ~100-fold rise from df 1.5 to 2.3
    if "df" in sweeps:
        for label, m in models:
            parts, ok = [], True
            for rule, pts in sweeps["df"].items():
                d = np.array([v for v, _ in pts], float)
                a = np.array([est(c, "alpha", m) or np.nan for _, c in pts])
                if np.isnan(a).any() or (a <= 0).any():
                    ok = False
                    continue
                (rate, _), _ = _fit_line(d, np.log(a))
                fit = float(np.exp(rate * (DF_HIGH - DF_LOW)))
                lo, hi = np.isclose(d, DF_LOW), np.isclose(d, DF_HIGH)
                if lo.any() and hi.any():      # the paper's own ends: their ratio
                    ends = float(a[hi][0] / a[lo][0])
                    ok &= 30 <= ends <= 300
                    parts.append(f"{rule} x{ends:.3g} (fit x{fit:.3g})")
                else:
                    ok &= 30 <= fit <= 300
                    parts.append(f"{rule} x{fit:.3g} (fit)")
            rows.append(("alpha_inf rises ~100-fold from df 1.5 to 2.3 (30-300 accepted; "
                         "alpha_inf(2.3) / alpha_inf(1.5), or where the sweep lacks an end the "
                         f"exp fit over it, {label})", ", ".join(parts),
                         "reproduced" if ok and parts else "not reproduced"))
    # 4b. tau rises with df (Sec. 4: "with increasing fractal dimension the relaxation time
    # towards steady state ... increase[s]"): the fitted slope over the sweep
    if "df" in sweeps:
        for label, m in models:
            se = {}
            change = fitted(sweeps["df"], "tau", m, errors=se)
            ok = None not in change.values() and all(c > 0 for c in change.values())
            parts = [f"{r} {with_error(c, se.get(r), '+.0%')}" for r, c in change.items()
                     if c is not None]
            rows.append((f"tau_inf rises with df (fitted change over the sweep > 0, {label})",
                         ", ".join(parts), "reproduced" if ok and parts else "not reproduced"))
    # 5. shapes
    for label, which in (("particles", "dist_particle"), ("mean field", "dist_meanfield")):
        if not all_rules or any(getattr(c, which) is None for c in rules.values()):
            continue
        sh = {r: distribution_shape(getattr(c, which), c.edges) for r, c in rules.items()}
        ls, er, un = sh["large_scale"], sh["erosion"], sh["uniform"]

        def peaks(s):
            return f"peak bin {s['peak']} ({s['log_peak']} per unit ln r)"

        checks = [("large-scale: peak at intermediate radius and exponential tail (dN/dr; "
                   "ln dN/dr linear in r, R^2 > 0.9)",
                   ls["peak"] > 0 and ls["tail_r2"] > 0.9,
                   f"{peaks(ls)}, tail R^2 {ls['tail_r2']:.3f} (power law "
                   f"{ls['power_r2']:.3f})"),
                  ("erosion: maximum at the smallest size (dN/dr)", er["peak"] == 0,
                   peaks(er)),
                  ("uniform: plateau at small sizes (dN/dr, min/max up to the peak > 0.3)",
                   un["plateau"] > 0.3, f"min/max {un['plateau']:.2f}, {peaks(un)}")]
        for text, ok, numbers in checks:
            rows.append((f"{text} ({label})", numbers,
                         "reproduced" if ok else "not reproduced"))
    # 6. fragments per event
    if not all_rules:
        return rows
    mf = {r: _mean_fragments(c) for r, c in rules.items()}
    ok = mf["erosion"] > mf["uniform"] > mf["large_scale"]
    rows.append(("erosion gives the most fragments per event, large-scale the fewest "
                 "(particles)",
                 ", ".join(f"{r} {v:.3g}" for r, v in mf.items()),
                 "reproduced" if ok else "not reproduced"))
    return rows


def main(out_dir, *, scale: str = "reduced", **run_kwargs) -> Path:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    rules = figures.rule_comparisons(scale, **run_kwargs)
    sweeps = {}
    specs = {}
    for which in ("gamma", "N0", "df"):
        sweeps[which], specs[which] = figures.sweep_comparisons(which, scale, **run_kwargs)
    elapsed = time.perf_counter() - start
    figs = [
        figures.mean_size_by_rule(rules, out / "fig2_mean_size.png"),
        figures.fragments_by_rule(rules, out / "fig3_fragments.png"),
        figures.alpha_tau_sweep(sweeps["gamma"], "gamma", out / "fig4_gamma.png"),
        figures.distributions_sweep(sweeps["gamma"], "gamma",
                                     out / "fig5_distributions_gamma.png"),
        figures.alpha_tau_sweep(sweeps["N0"], "N0", out / "fig6_N0.png"),
        figures.distributions_sweep(sweeps["N0"], "N0", out / "fig7_distributions_N0.png"),
        figures.alpha_tau_sweep(sweeps["df"], "df", out / "fig8_df.png"),
        figures.distributions_sweep(sweeps["df"], "df", out / "fig9_distributions_df.png"),
    ]
    sc = get_scale(scale)
    base = sc.base_scene()
    body = [f"Scale `{scale}`: base scene `{sc.base}` with {sc.overrides or 'no changes'}; "
            f"kernel `{base.meanfield.kernel}`, closure `{base.meanfield.closure}`. "
            f"Points computed or read from the cache in {elapsed:.0f} s.", "",
            "## Findings of the paper", "", "| finding | numbers | verdict |", "|---|---|---|"]
    body += [f"| {md_cell(f)} | {md_cell(n)} | **{v}** |" for f, n, v in findings(rules, sweeps)]
    body += ["", "## Agreement at the base point, per rule", ""]
    for rule, comp in rules.items():
        body += [f"### {rule}", "", comp.table(), ""]
    body += ["## Sweeps: alpha_inf and tau_inf", "",
             "| sweep | rule | value | alpha particles | alpha mean field | tau particles | "
             "tau mean field | aggregates |", "|---|---|---|---|---|---|---|---|"]
    for which, by_rule in sweeps.items():
        for rule, pts in by_rule.items():
            for value, c in pts:
                am = f"{c.alpha_meanfield.value:.4g}" if c.alpha_meanfield else "-"
                tm = f"{c.tau_meanfield.value:.4g}" if c.tau_meanfield else "-"
                body.append(f"| {which} | {rule} | {value:g} | {c.alpha_particle} | {am} | "
                            f"{c.tau_particle} | {tm} | {c.n_aggregates:.0f} |")
    body += [""] + [f"![{p.stem}]({p.name})\n" for p in figs]
    seeds = sorted({int(r.attrs[names.ATTR_SEED]) for c in rules.values() for r in c.particle})
    return write_page(out / "report.md", f"The paper's findings, both models ({scale} scale)",
                      body, provenance(base, command=f"compare report paper --scale {scale}",
                                       seeds=seeds), scene=base)
