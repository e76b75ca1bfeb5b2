"""A sweep's summary as a table: rows rounded to their errors (Markdown) and at full
precision (CSV), written beside the summary's netCDF file."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import xarray as xr

from compare.base.scene import Scene

__all__ = ["sweep_rows", "write_table"]


def sweep_rows(summary: xr.Dataset) -> list[dict]:
    """The summary as table rows: one per (rule, value), the answers with their errors, and
    the mean field's difference from the particles where both models ran."""
    from compare.analysis.observables import format_estimate

    models = summary.attrs.get("models", "particle smoluchowski").split()
    said = {"particle": "particles", "smoluchowski": "mean field"}
    rows = []
    for rule in summary["rule"].values:
        for value in summary["value"].values:
            at = summary.sel(rule=rule, value=value)
            row = {"rule": str(rule), summary.attrs["parameter"]: value.item()
                   if hasattr(value, "item") else value}
            for q in ("alpha", "tau"):
                for m in models:
                    v, se = float(at[f"{q}_{m}"]), float(at[f"{q}_{m}_se"])
                    row[f"{q}_inf {said[m]}"] = ("–" if not np.isfinite(v) else
                                           format_estimate(v, se) if m == "particle" else
                                           f"{v:.4g}")
                if len(models) == 2:
                    p, s = float(at[f"{q}_particle"]), float(at[f"{q}_smoluchowski"])
                    row[f"{q}_inf mean field vs particles"] = (
                        f"{(s - p) / p:+.1%}" if np.isfinite(p) and np.isfinite(s) and p
                        else "–")
            if "particle" in models:
                n = int(at["realizations_particle"])
                row["particles steady"] = f"{int(at['steady_particle'])} of {n}"
            if "smoluchowski" in models:
                row["mean field steady"] = ("yes" if int(at["steady_smoluchowski"]) else "no")
            rows.append(row)
    return rows


def write_table(summary: xr.Dataset, nc_path: Path, *, command: str = "") -> tuple[Path, Path]:
    """The summary's rows as CSV (every number at full precision) and Markdown (rounded to
    the errors) beside its netCDF file; returns (csv, md)."""
    import csv

    from compare.base.io import atomic_open

    nc_path = Path(nc_path)
    models = summary.attrs.get("models", "particle smoluchowski").split()
    parameter = summary.attrs["parameter"]
    csv_path, md_path = nc_path.with_suffix(".csv"), nc_path.with_suffix(".md")
    numbers = [k for k in summary.data_vars]
    with atomic_open(csv_path, newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["rule", parameter] + numbers)
        for rule in summary["rule"].values:
            for value in summary["value"].values:
                at = summary.sel(rule=rule, value=value)
                w.writerow([str(rule), value.item() if hasattr(value, "item") else value]
                           + [repr(float(at[k])) for k in numbers])
    rows = sweep_rows(summary)
    head = list(rows[0]) if rows else ["rule", parameter]
    if len(set(r["rule"] for r in rows)) == 1:
        head = [h for h in head if h != "rule"]
    scene = Scene.from_json(summary.attrs["base_scene"])
    lines = [f"# Sweep of {parameter} on scene {scene.name}", "",
             f"Base scene `{scene.name}` (hash `{scene.content_hash()}`), rule "
             f"{scene.aggregates.rule}; models: {', '.join(models)}. Particle values are the "
             f"mean over realizations ± its standard error; the mean field is deterministic.",
             ""]
    lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    lines += ["| " + " | ".join(str(r[h]) for h in head) + " |" for r in rows]
    lines += ["", f"The numbers: {csv_path.name} and {nc_path.name} (with the base scene)."]
    if command:
        lines.append(f"Regenerate: `{command}`.")
    with atomic_open(md_path) as fh:
        fh.write("\n".join(lines) + "\n")
    return csv_path, md_path
