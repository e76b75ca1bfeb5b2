"""The study's page, report.md, rendered from the data alone (figures: `figures`)."""

from __future__ import annotations

import math
import time
from collections import Counter
from pathlib import Path

import numpy as np

from reports.study.data import (
    MIN_SWEEP_POINTS,
    Data,
    change_text,
    estimate_text,
    primary_closure,
)
from reports.study.definition import (
    CSV_NAME,
    NC_NAME,
    PAGE_NAME,
    READINGS,
    Point,
    Study,
)
from reports.study.figures import study_figures
from reports.study.findings import findings_matrix
from reports.study.prediction import (
    answer_lines,
    dt_limit_lines,
    point_label,
    prediction_lines,
)
from reports.study.rows import ran_away


def _estimate_rows(data: Data, points: list[tuple[str, Point | None]]) -> list[str]:
    """Table rows: particles and each closure's mean field, with the relative difference."""
    study = data.study
    lines = []
    for label, p in points:
        v = data.view(p, study.closures[0]) if p else None
        cells = [label, estimate_text(v.alpha_particle, runaway=v.runaway) if v else "-"]
        mfs = [data.view(p, c) if p else None for c in study.closures]
        cells += [f"{estimate_text(m.alpha_meanfield)} "
                  f"({change_text(v.alpha_particle, m.alpha_meanfield)})" if m else "-"
                  for m in mfs]
        cells.append(estimate_text(v.tau_particle, runaway=v.runaway) if v else "-")
        cells += [f"{estimate_text(m.tau_meanfield)} "
                  f"({change_text(v.tau_particle, m.tau_meanfield)})" if m else "-" for m in mfs]
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def _estimate_header(study: Study, first: str) -> list[str]:
    cols = [first, "alpha_inf particles"] + [f"alpha_inf {c}" for c in study.closures] + \
        ["tau_inf particles"] + [f"tau_inf {c}" for c in study.closures]
    return ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]


def _convergence_table(data: Data, group: str) -> list[str]:
    """alpha and tau per variant at each value of the dt or W1 group, with the change
    against the group's first value (the base)."""
    study = data.study
    values = next(v for g, _, v in study.groups if g == group)
    primary = primary_closure(study)
    lines = [f"| variant | {group} | alpha_inf particles | change | alpha_inf {primary} | "
             f"change | tau_inf particles | change | tau_inf {primary} | change |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for var in study.variants:
        ref = data.view(data.point(var.name, **{group: values[0]}), primary)
        for x in values:
            v = data.view(data.point(var.name, **{group: x}), primary)
            if v is None:
                continue
            cells = [var.label, f"{x:g}"]
            for q in ("alpha", "tau"):
                for m in ("particle", "meanfield"):
                    e = getattr(v, f"{q}_{m}")
                    cells += [estimate_text(e),
                              change_text(getattr(ref, f"{q}_{m}") if ref else None, e)
                              if x != values[0] else ""]
            lines.append("| " + " | ".join(cells) + " |")
    return lines


def _reading(data: Data) -> list[str]:
    """A short reading of the numbers, each sentence computed from the data."""
    from compare.physics import aggregates as agg_laws

    study = data.study
    base = study.base.aggregates
    primary = primary_closure(study)
    lines = []
    G = agg_laws.strength_prefactor
    factor = G(base.gamma, base.df, 0.6) / G(base.gamma, base.df, 0.0)
    q = agg_laws.shear_exponent(base.df)
    lines.append(f"- Eq. 17 with erosion's zeta = 0.6 raises the critical shear by "
                 f"{factor:.4g} at df = {base.df:g}, so the largest stable size m*(S) by "
                 f"{factor ** (1 / q):.3g}: this alone separates the two readings.")
    for label, erosion in READINGS.values():
        ls = data.view(data.point("large_scale"), primary)
        un = data.view(data.point("uniform"), primary)
        er = data.view(data.point(erosion), primary)
        for m, who in (("particle", "particles"), ("meanfield", f"mean field ({primary})")):
            es = [getattr(v, f"alpha_{m}") if v else None for v in (ls, un, er)]
            if any(e is None or not math.isfinite(e.value) for e in es):
                continue
            order = sorted(zip(("large-scale", "uniform", "erosion"), es),
                           key=lambda t: -t[1].value)
            lines.append(f"- {label}, {who}: alpha_inf ordered "
                         + " > ".join(f"{n} ({e.value:.4g})" for n, e in order)
                         + f"; erosion / large-scale = {es[2].value / es[0].value:.3g}.")
    medians = {}
    for c in study.closures:
        da, dt_, where, unsteady = [], [], [], 0
        for p in data.points:
            v = data.view(p, c)
            if v.alpha_particle is None or v.alpha_meanfield is None:
                continue
            if not v.alpha_particle.steady:      # a realization that had not settled
                unsteady += 1
                continue
            if math.isfinite(v.alpha_meanfield.value):
                da.append(v.alpha_meanfield.value / v.alpha_particle.value - 1)
                dt_.append(v.tau_meanfield.value / v.tau_particle.value - 1)
                where.append(point_label(p))
        if da:
            medians[c] = float(np.median(da))
            lo, hi = int(np.argmin(da)), int(np.argmax(da))
            lines.append(f"- mean field {c} against the particles over {len(da)} points "
                         f"whose particle realizations are all steady"
                         + (f" ({unsteady} others left out)" if unsteady else "") + ": "
                         f"alpha_inf {da[lo]:+.0%} ({where[lo]}) to {da[hi]:+.0%} "
                         f"({where[hi]}), median {np.median(da):+.0%}; tau_inf "
                         f"{min(dt_):+.0%} to {max(dt_):+.0%} (median {np.median(dt_):+.0%}).")
    for c in study.closures:
        lines += prediction_lines(data, c)
    lines += dt_limit_lines(data)
    lines += (_closure_reason(medians) + _df_tau_reason(data, primary)
              + _primaries(data, primary) + _runaways(data))
    for group in ("dt", "W1"):
        values = next(v for g, _, v in study.groups if g == group)
        ends = [(var, data.view(data.point(var.name, **{group: values[0]}), primary),
                 data.view(data.point(var.name, **{group: values[-1]}), primary))
                for var in study.variants]
        for m, who in (("particle", "particles'"), ("meanfield", f"mean field ({primary})")):
            parts = []
            for var, a, b in ends:
                ea = getattr(a, f"alpha_{m}") if a else None
                eb = getattr(b, f"alpha_{m}") if b else None
                if ea and eb:
                    parts.append(f"{var.label} {change_text(ea, eb)}")
            if parts:
                lines.append(f"- {who} alpha_inf from {group} = {values[0]:g} to "
                             f"{values[-1]:g}: " + ", ".join(parts) + ".")
    if not lines[1:]:
        lines.append("- no point has both models yet: see the missing rows below.")
    return lines


def _run_lengths(data: Data) -> list[str]:
    """Which points run longer than the base, and the superseded shorter runs' steadiness."""
    study = data.study
    if not study.t_end:
        return []
    longer = ", ".join(f"{g} = {v:g}: {t:g}" for g, v, t in study.t_end)
    stale = [r for r in data.stale.values() if r["model"] == "particle"]
    unsteady = sum(not r["steady"] for r in stale)
    return ["", f"Where aggregation is slower the points run longer than the base's t_end = "
            f"{study.base.run.t_end:g} tau_f (where N0 or W1 changes, t_end ~ 1 / (N0 W1); see "
            f"`reports/study/definition.py` for the others): {longer}."
            + (f" Their {len(stale)} earlier particle realizations at the base's t_end, "
               f"{unsteady} of them not steady, stay in the data as ignored rows."
               if stale else "")]


def _closure_reason(medians: dict) -> list[str]:
    """Why the closures differ: formation alone never breaks an existing aggregate."""
    if "formation" not in medians or len(medians) < 2:
        return []
    others = ", ".join(f"{c} {m:+.0%}" for c, m in medians.items() if c != "formation")
    return [f"- why the closures differ: `formation` breaks only aggregates formed above "
            f"their threshold, never an existing one (docs/meanfield.md#f1-formation), so "
            f"the mean field grows too large (median {medians['formation']:+.0%}); letting "
            f"existing aggregates break as well brings the median to {others}. "
            f"`formation_crossing` is the particle model's own mechanism (a check every dt)"
            + ("; `first_passage` breaks an aggregate when the shear it sees first passes its "
               "threshold, each size's shear process sped up by the flow's first-passage "
               "speed-up at its settling speed (meanfield.sweeping = \"passage\", "
               "docs/meanfield.md#f4-first-passage)." if "first_passage" in medians else ".")]


def _df_tau_reason(data: Data, closure: str) -> list[str]:
    """tau_inf against df in both models, at the df sweep's ends (large-scale)."""
    values = next(v for g, _, v in data.study.groups if g == "df")
    ends = {}
    for m in ("particle", "meanfield"):
        pts = [(x, getattr(v, f"tau_{m}")) for x in values
               if (v := data.view(data.point("large_scale", df=x), closure)) is not None
               and getattr(v, f"tau_{m}") is not None
               and math.isfinite(getattr(v, f"tau_{m}").value)]
        if len(pts) >= 2:
            ends[m] = (pts[0], pts[-1])
    if len(ends) < 2:
        return []
    (p0, p1), (m0, m1) = ends["particle"], ends["meanfield"]
    falls = p1[1].value < p0[1].value and m1[1].value < m0[1].value
    text = (f"- tau_inf against df (large-scale): particles {p0[1].value:.4g} at df = "
            f"{p0[0]:g} to {p1[1].value:.4g} at {p1[0]:g}, mean field ({closure}) "
            f"{m0[1].value:.4g} at {m0[0]:g} to {m1[1].value:.4g} at {m1[0]:g}")
    if falls:
        text += (": both fall, where the paper says it rises. The two models agree with each "
                 "other, so the difference from the paper lies in what they share (kernels, "
                 "the thresholds of Eq. 17, the flow's shear law, the measure of Eq. 24), not "
                 "in what the mean field leaves out.")
    return [text + ("" if falls else ".")]


def _runaways(data: Data) -> list[str]:
    """The points whose particle realizations ran away, with the first stop's facts."""
    hit = []
    for p in data.points:
        rows = [r for r, _ in data.particle_rows(p)]
        away = [r for r in rows if ran_away(r)]
        if away:
            hit.append(f"{point_label(p)} ({len(away)} of {len(rows)}; {away[0]['note']})")
    if not hit:
        return []
    return ["- runaway growth stopped particle realizations at " + "; ".join(hit) + ". There "
            "the box is too small for the aggregates (one falls through it in a few steps); "
            "the point's estimates are of its other realizations, biased towards less growth, "
            "and it is left out of the mean field's comparison."]


def _primaries(data: Data, closure: str) -> list[str]:
    """The share of primaries (the smallest radius bin: size 1 alone) among the steady
    aggregates at the base point, in both models: what the shape findings' smallest radius
    holds."""
    views = [(var, v) for var in data.study.variants
             if (v := data.view(data.point(var.name), closure)) is not None]
    if any((v.edges[1] / v.scene.particles.r1) ** v.scene.aggregates.df >= 2.0
           for _, v in views):
        return []                            # a smallest bin holds more than size 1
    parts = {}
    for m in ("particle", "meanfield"):
        shares = [f"{var.label} {dist[0] / np.sum(dist):.1%}" for var, v in views
                  if (dist := getattr(v, f"dist_{m}")) is not None and np.sum(dist) > 0]
        if shares:
            parts[m] = ", ".join(shares)
    if len(parts) < 2:
        return []
    return [f"- primaries (size 1) among the steady aggregates at the base point: particles "
            f"{parts['particle']}; mean field ({closure}) {parts['meanfield']}. The paper's "
            f"large-scale distribution has 'no particles of the smallest sizes'; the shape "
            f"findings read the number per unit radius (dN/dr), whose smallest radius bin "
            f"holds these."]


def _missing_table(data: Data) -> list[str]:
    missing = {}
    for r in data.missing:
        e = missing.setdefault(r.point.key, {"point": r.point, "seeds": [], "closures": []})
        (e["seeds"].append(str(r.seed)) if r.model == "particle"
         else e["closures"].append(r.closure))
    if not missing:
        return ["Every planned row is present."]
    lines = [f"{len(data.missing)} of {len(data.planned)} planned rows are not computed yet "
             f"(`python -m reports.study fill` computes them):", "",
             "| groups | variant | gamma | N0 | df | dt | W1 | t_end | particle seeds missing "
             "| mean-field closures missing |", "|---|---|---|---|---|---|---|---|---|---|"]
    for e in missing.values():
        p, s = e["point"], e["point"].scene
        groups = ", ".join(g for g, _ in p.groups)
        lines.append(f"| {groups} | {p.variant.label} | {s.aggregates.gamma:g} | "
                     f"{s.particles.N0} | {s.aggregates.df:g} | {s.run.dt:g} | "
                     f"{s.particles.W1:g} | {s.run.t_end:g} | {', '.join(e['seeds']) or '-'} | "
                     f"{', '.join(e['closures']) or '-'} |")
    return lines


def render(study: Study, folder: Path | None = None) -> Path:
    """report.md and its figures from points.csv and summaries.nc alone."""
    from reports.pages import provenance, write_page

    out = Path(folder or study.folder)
    start = time.perf_counter()
    data = Data(study, out)
    # the code's version before the figures rewrite their files in the tree
    prov = provenance(b := study.base, command=f"python -m reports.study render"
                                               f"{_study_flag(study)}", seeds=study.seeds)
    figs = study_figures(data, out)
    primary = primary_closure(study)
    n_part = sum(r.model == "particle" for r in data.planned)
    have_part = sum(1 for r in data.planned if r.model == "particle" and r.key in data.rows)
    n_mf = len(data.planned) - n_part
    have_mf = len(data.rows) - have_part
    b = study.base
    body = [
        f"Study `{study.name}`: base scene `{b.name}` (gamma {b.aggregates.gamma:g}, N0 "
        f"{b.particles.N0}, df {b.aggregates.df:g}, dt {b.run.dt:g}, W1 {b.particles.W1:g}, "
        f"t_end {b.run.t_end:g}, kernel `{b.meanfield.kernel}`), seeds "
        f"{', '.join(map(str, study.seeds))} per point, mean field with "
        f"{', '.join(f'`{c}`' for c in study.closures)}. Rows present: {have_part} of "
        f"{n_part} particle realizations, {have_mf} of {n_mf} mean-field solves"
        + (f" ({len(data.stale)} rows in the data belong to no planned point and are "
           f"ignored)" if data.stale else "") + ".",
        *_run_lengths(data),
        "",
        "Variants: " + "; ".join(f"**{v.name}** = {v.label} (rule `{v.rule}`, "
                                 f"aggregates.zeta_threshold = {v.zeta_threshold!r})"
                                 for v in study.variants)
        + ". The reading *zeta in Eq. 17* uses `erosion`, the *zeta-free threshold* "
          "uses `erosion_zeta0`; large-scale and uniform have zeta = 0 and are the same "
          "under both.",
        "", "## Answer", "", *answer_lines(data),
        "", "## Reading", "", *_reading(data),
        *_rewindow_section(data, out),
        *(["", "Which part of the mean field (kernel or closure) carries its distance from the "
            "particles at the base point, from kernels and closures measured in particle runs: "
            "[measured.md](measured.md) (`python -m reports.measured_paper`)."]
          if (out / "measured.md").exists() else []),
        "", "## Base point", "", *_estimate_header(study, "variant"),
        *_estimate_rows(data, [(v.label, data.point(v.name)) for v in study.variants]),
        "", "Particles: mean ± standard error over the realizations (their number; of one "
        "realization, the standard error of its own time average; \"k ran away\": k more "
        "realizations stopped by runaway growth, left out); "
        "mean field: the relative difference to the particles in brackets.",
        "", "## Findings of the paper at this scale", "",
        "The checklist of `reports/paper.py` on the points computed so far, for each "
        "reading of Eq. 17, the particles and the mean field with each closure. Each "
        "model's findings use the points where it has rows; a sweep's finding needs at "
        f"least {MIN_SWEEP_POINTS} points of a rule, and a finding without its points is "
        "left out (see Missing rows).", "",
        *findings_matrix(data),
        "", "## dt convergence (base point)", "", *_convergence_table(data, "dt"),
        "", "## Settling velocity W1 (base point)", "",
        "The paper states W1 = 0.1; its Eq. 3 with its parameters gives about 0.052.", "",
        *_convergence_table(data, "W1"),
        "", "## Sweeps", ""]
    for group in ("gamma", "N0", "df"):
        values = next(v for g, _, v in study.groups if g == group)
        body += [f"### {group}", "", *_estimate_header(study, f"variant, {group}")]
        for var in study.variants:
            body += _estimate_rows(data, [(f"{var.label}, {x:g}",
                                           data.point(var.name, **{group: x}))
                                          for x in values])
        body.append("")
    body += ["## Figures", "",
             "Figs. 2-9 of the paper with both models: particles solid or with error bars "
             "(mean ± standard error over the realizations), mean field dashed or dotted "
             f"(distributions: `{primary}`). The mean field has no break-up events to count, "
             "so Fig. 3 is the particles' alone.", ""]
    body += [f"![{p.stem}]({p.name})\n" for p in figs]
    body += ["## Missing rows", "", *_missing_table(data), ""]
    versions = Counter(r["version"] for r in data.rows.values())
    walls = [r["wall_s"] for r in data.rows.values() if r["model"] == "particle"]
    body += ["## Where the numbers come from", "",
             f"- data: `{CSV_NAME}` (one row per particle realization or mean-field solve; "
             f"`point` = the scene hash without [meanfield]) and `{NC_NAME}` (per-row "
             f"summaries), in this folder; this page is rendered from them alone in "
             f"{time.perf_counter() - start:.0f} s",
             "- computed by: " + (", ".join(f"{v} ({n} rows)" for v, n in
                                            sorted(versions.items())) or "nothing yet"),
             "- particle wall time per realization: " + (
                 f"median {np.median(walls):.0f} s, total {sum(walls) / 3600:.1f} h"
                 if walls else "no rows yet"),
             f"- fill the missing rows: `python -m reports.study fill{_study_flag(study)}` "
             f"(`--workers N`, `--scheduler ADDRESS`, `--only GROUP`, `--limit K`), or "
             f"`make report`",
             f"- the definition of the study: `reports/study/definition.py` (`{study.name}_study`)"]
    page = write_page(out / PAGE_NAME, f"The paper's study at scale `{study.name}`: both "
                      "models, both readings of Eq. 17", body,
                      prov, scene=b)
    return page


def _rewindow_section(data: Data, folder: Path) -> list[str]:
    from reports.study.rewindow import read_changes, summary_lines

    lines = summary_lines(read_changes(folder), keys=set(data.rows))
    return ["", "## Steady windows", "", *lines] if lines else []


def _study_flag(study: Study) -> str:
    return "" if study.name == "full" else f" --study {study.name}"

