"""The Smoluchowski accuracy study's outputs: the error-against-run-time figure, the page
and the csv of its rows (`reports.benchmarks.smoluchowski_accuracy`)."""

from __future__ import annotations

import csv
import math
from pathlib import Path

from compare.base.io import atomic_open
from compare.base.scene import Scene
from reports.benchmarks import accuracy
from reports.benchmarks.smoluchowski_rows import (
    FLOOR,
    TARGETS,
    WHATS,
    cheapest,
    row_error,
    run_seconds,
)

KNOB_COLOURS = dict(rtol="C0", atol="C9", grid_ratio="C1", discrete_below="C2",
                    max_size="C3", discrete="C4", solver="C5", steady_state="C6", corner="C7")


def figure(rows, base, out: Path) -> Path:
    """Error against run time of every setting, the Pareto front and the targets."""
    import matplotlib

    matplotlib.use("agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(15, 4.6))
    for ax, what, title in zip(axes, ("alpha", "tau", "distribution"),
                               ("alpha_inf", "tau_inf", "steady distribution (TV distance)")):
        for knob, col in KNOB_COLOURS.items():
            sel = [r for r in rows if r["knob"] == knob and math.isfinite(row_error(r, what))]
            if not sel:
                continue
            ax.scatter([r["run_s"] for r in sel], [max(row_error(r, what), FLOOR) for r in sel],
                       s=16, color=col, label=knob, alpha=0.8,
                       marker="o" if knob != "steady_state" else "s")
        accuracy.draw_front(ax, rows, lambda r, what=what: row_error(r, what), run_seconds, FLOOR)
        for X in TARGETS:
            ax.axhline(X, color="0.5", ls=":", lw=0.8)
            ax.annotate(f"{X:.0%}", (ax.get_xlim()[0], X), fontsize=7, color="0.4")
        ax.set(xscale="log", yscale="log", title=title, xlabel="run time of solve() [s]",
               ylabel="relative error" if what != "distribution" else "TV distance")
    axes[0].legend(fontsize=7, loc="lower left")
    fig.suptitle(f"Smoluchowski solver: error against run time (scene {base.name}, hash "
                 f"{base.content_hash()[:12]}; reference: discrete grid, rtol 1e-11)")
    return accuracy.save_figure(fig, out / "smoluchowski_accuracy.png")


def _fmt(r):
    if r is None:
        return "none"
    return f"{r['name']}: {r['run_s']:.3f} s"


def page(result: dict, png: Path | None) -> str:
    """The study's Markdown page."""
    base = Scene.from_json(result["scene"])
    ref, rows, checks, skips = result["reference"], result["rows"], result["checks"], \
        result["skips"]
    default = next(r for r in rows if r["name"] == f"rtol={base.meanfield.rtol:g}") \
        if any(r["name"] == f"rtol={base.meanfield.rtol:g}" for r in rows) else None
    best = ["| target | alpha_inf | tau_inf | distribution | all three |", "|---|---|---|---|---|"]
    for X in TARGETS:
        best.append(f"| {X:.0%} | " + " | ".join(_fmt(cheapest(rows, w, X)) for w in WHATS)
                    + " |")
    tight = [r for r in rows if math.isfinite(r["e_all"])]
    for X in (1e-3, 1e-4):
        c = cheapest(tight, "all", X)
        best.append(f"| {X:.0e} | | | | {_fmt(c)} |")
    table = ["| setting | K | first call [s] | run [s] | of it model build [s] | steps | LU | "
             "alpha_inf | err alpha | tau_inf | err tau | TV | mass error |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]

    def line(r, bold=False):
        nm_ = f"**{r['name']}**" if bold else r["name"]
        tau = f"{r['tau']:.5g}" if math.isfinite(r["tau"]) else "-"
        etau = f"{r['e_tau']:.1e}" if math.isfinite(r.get("e_tau", math.nan)) else "-"
        st = " (failed: " + r["failed"] + ")" if r.get("failed") else \
            ("" if r["steady"] else " (not steady)")
        return (f"| {nm_}{st} | {r['K']} | {r['first_s']:.2f} | {r['run_s']:.3f} | "
                f"{r.get('build_s', math.nan):.3f} | {r['n_steps']} | {r['n_lu']} | "
                f"{r['alpha']:.7g} | "
                f"{r.get('e_alpha', 0):.1e} | {tau} | {etau} | {r.get('tv', 0):.1e} | "
                f"{r['mass_error']:.1e} |")

    table.append(line(ref, True))
    table += [line(r) for r in checks]
    table += [line(r, default is not None and r is default) for r in rows]
    sk = ["| skip | without [s] | with [s] | saving | change in the result |",
          "|---|---|---|---|---|"]
    sk += [f"| {s['skip']} | {s['without_s']:.3f} | {s['with_s']:.3f} | {s['saving']:.1f}x | "
           f"{s['change']} |" for s in skips]
    ref_err = max(max(c["e_alpha"], c["tv"], c["e_tau"] if math.isfinite(c["e_tau"]) else 0)
                  for c in checks)
    meta = result["meta"]
    scene_flag = "" if meta["scene_arg"] == "accuracy" else f" --scene {meta['scene_arg']}"
    lines = [
        f"# Smoluchowski solver: error against run time (scene {base.name}, hash "
        f"{base.content_hash()})", "",
        f"Regenerate: `python -m reports.benchmarks.smoluchowski_accuracy"
        f"{' --fast' if meta['fast'] else ''}{scene_flag}`"
        f" (smoluchowski_model {meta['version']}; {meta['elapsed'] / 60:.1f} min; load "
        f"average {meta['load0']:.1f} at the start, {meta['load1']:.1f} at the end). Run time "
        f"= median wall time of a whole `solve(scene)` call (model build included) after a "
        f"first, compiling call; threads: {meta.get('threads', 'not recorded')}.", "",
    ]
    if png is not None:
        lines += [f"![Pareto]({png.name})", ""]
    lines += [
        f"Reference: every size 1..{ref['K']} at rtol 1e-11: alpha_inf = {ref['alpha']:.9g}, "
        f"tau_inf = {ref['tau']:.9g} ({ref['run_s']:.1f} s). Its independent checks (rows "
        f"'check:' below) differ from it by at most {ref_err:.1e}, so errors above ~"
        f"{max(10 * ref_err, 1e-9):.0e} are resolved.", "",
        "## Cheapest settings within a target", "",
        "Error against the reference at most the target (the distance: TV at most the "
        "target); 'all three' needs alpha_inf, tau_inf and the distribution together, so the "
        "direct steady state (no tau_inf) does not enter it.", "", *best, "",
    ]
    if default is not None:
        lines += [f"The scene's defaults (rtol {base.meanfield.rtol:g}, sectional ratio "
                  f"{base.meanfield.grid_ratio:g} above {base.meanfield.discrete_below}) take "
                  f"{default['run_s']:.3f} s at errors alpha {default['e_alpha']:.1e}, tau "
                  f"{default['e_tau']:.1e}, TV {default['tv']:.1e}.", ""]
    lines += ["## What the skips save", "", *sk, "", "## Every setting", "", *table, ""]
    return "\n".join(lines)


def write_csv(rows, path: Path):
    """The study's rows as csv."""
    keys = ["name", "knob", "method", "K", "first_s", "run_s", "build_s", "repeats", "n_steps",
            "n_lu", "alpha", "tau", "e_alpha", "e_tau", "tv", "steady", "mass_error", "load"]
    with atomic_open(path, newline="") as fh:
        w = csv.writer(fh)
        w.writerow(keys)
        for r in rows:
            w.writerow([r.get(k) for k in keys])
