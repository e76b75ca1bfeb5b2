"""The paper's findings on the study's points: one matrix of finding x model x reading of
Eq. 17, a footnote with the numbers of every "not reproduced", and the whole checklist
(every cell's numbers) folded below it."""

from __future__ import annotations

import re

from reports.study.data import Data, sweep_views
from reports.study.definition import READINGS

__all__ = ["finding_cells", "findings_matrix", "findings_table"]

# the short names of the two readings in the matrix' cells
READING_SHORT = {"rule": "zeta in Eq. 17", "zeta_free": "zeta-free"}


def _finding_name(text: str) -> str:
    """A finding's text without the model it was checked on: "alpha_inf: ... (particles)"
    and "... (change ..., mean field)" name the same finding for every model."""
    text = re.sub(r" \((particles|mean field)\)$", "", text)
    return re.sub(r", (particles|mean field)\)$", ")", text)


def finding_cells(data: Data) -> list[dict]:
    """The checklist of reports/paper.py at the study's scale, one dict per (reading, model,
    finding): reading, who (particles or "mean field, CLOSURE"), finding, numbers, verdict.
    Each model's findings use the points where that model has data."""
    from reports.paper import findings

    cells = []
    for key, (label, erosion) in READINGS.items():
        variants = {"large_scale": "large_scale", "uniform": "uniform", "erosion": erosion}
        runs = [("particle", "particles", data.study.closures[0])]
        runs += [("meanfield", f"mean field, {c}", c) for c in data.study.closures]
        for model, who, closure in runs:
            rules = {r: data.view(data.point(v), closure) for r, v in variants.items()}
            rules = {r: v for r, v in rules.items()
                     if v is not None and getattr(v, f"alpha_{model}") is not None}
            sweeps = {g: sweep_views(data, variants, g, closure, model)
                      for g in ("gamma", "N0", "df")}
            sweeps = {g: s for g, s in sweeps.items() if s}
            tag = "(particles" if model == "particle" else "(mean field"
            for text, numbers, verdict in findings(rules, sweeps):
                if tag in text or text.endswith(tag.strip("(") + ")"):
                    cells.append({"reading": key, "reading_label": label, "who": who,
                                  "finding": _finding_name(text), "text": text,
                                  "numbers": numbers, "verdict": verdict})
    return cells


def findings_table(data: Data) -> list[str]:
    """Every cell of the checklist as a row: reading, model, finding, numbers, verdict."""
    lines = ["| reading | model | finding | numbers | verdict |", "|---|---|---|---|---|"]
    for c in finding_cells(data):
        lines.append(f"| {c['reading_label']} | {c['who']} | {c['text']} | {c['numbers']} | "
                     f"**{c['verdict']}** |")
    if len(lines) == 2:
        lines.append("| - | - | no finding has its points yet | - | - |")
    return lines


def findings_matrix(data: Data) -> list[str]:
    """The findings as one matrix: a row per finding, a column per model, in each cell the
    verdict under each reading of Eq. 17 ("yes", "no [n]" with footnote n giving the
    numbers, "-" without the points), the footnotes below it."""
    cells = finding_cells(data)
    if not cells:
        return ["No finding has its points yet (see Missing rows)."]
    findings = list(dict.fromkeys(c["finding"] for c in cells))
    models = list(dict.fromkeys(c["who"] for c in cells))
    readings = list(READINGS)
    at = {(c["finding"], c["who"], c["reading"]): c for c in cells}
    notes: list[str] = []

    def verdict(finding: str, who: str, reading: str) -> str:
        c = at.get((finding, who, reading))
        if c is None:
            return "-"
        if c["verdict"] == "reproduced":
            return "yes"
        notes.append(f"{who}, {READING_SHORT.get(reading, reading)}: {c['numbers']}")
        return f"**no** [{len(notes)}]"

    head = " / ".join(READING_SHORT.get(r, r) for r in readings)
    lines = [f"Each cell: the verdict with zeta in Eq. 17 (as derived) / with the zeta-free "
             f"threshold ({head}); yes: reproduced, **no** [n]: not reproduced, footnote n "
             f"gives the numbers; -: the model lacks the points.", "",
             "| finding | " + " | ".join(models) + " |", "|---|" + "---|" * len(models)]
    for finding in findings:
        row = [" / ".join(verdict(finding, who, r) for r in readings) for who in models]
        lines.append(f"| {finding} | " + " | ".join(row) + " |")
    lines.append("")
    lines += [f"[{k}] {text}" + "  " for k, text in enumerate(notes, 1)]
    yes = sum(c["verdict"] == "reproduced" for c in cells)
    lines += ["", f"{yes} of {len(cells)} cells reproduced.", "",
              "<details><summary>Every cell's numbers</summary>", "",
              *findings_table(data), "", "</details>"]
    return lines
