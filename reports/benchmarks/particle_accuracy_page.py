"""The particle accuracy study's page: its figures (error against cost, the dt dependence),
its two tables as csv, and report.md's text, from the analysed runs
(`reports.benchmarks.particle_accuracy`)."""

from __future__ import annotations

import csv
import math

import numpy as np

from compare.analysis.agreement import total_variation
from compare.base.io import atomic_open
from reports.benchmarks import accuracy
from reports.benchmarks.particle_plan import BASE_DT, FAST, cost, relax
from reports.benchmarks.particle_skips import skip_lines


def figures(A, base, out):
    """The study's figures in `out`; returns their paths."""
    import matplotlib

    matplotlib.use("agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker

    points, ref = A["points"], A["ref"]
    colors = dict(dt="C0", kmax2="C1", N0="C2")
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.6))
    metrics = [("alpha_inf", lambda p: p.e_alpha, lambda p: p.s_alpha, ref.alpha_se / ref.alpha),
               ("tau_inf", lambda p: p.e_tau, lambda p: p.s_tau, ref.tau_se / abs(ref.tau)),
               ("steady distribution (TV distance)", lambda p: p.tv, None, A["split_tv"])]
    for ax, (title, key, err, floor) in zip(axes, metrics):
        for knob, col in colors.items():
            sel = [p for p in points if p.knob == knob]
            if not sel:
                continue
            ys = [max(key(p), 1e-4) for p in sel]
            yerr = None if err is None else [
                [min(2 * err(p), 0.9 * y) for p, y in zip(sel, ys)], [2 * err(p) for p in sel]]
            ax.errorbar([p.cost for p in sel], ys, yerr=yerr, fmt="o", color=col, ms=4,
                        alpha=0.75, elinewidth=0.6, label=knob)
            for p, y in zip(sel, ys):
                if p.R == max(q.R for q in sel if q.setting == p.setting):
                    ax.annotate(p.setting.split("=")[1], (p.cost, y), fontsize=6,
                                xytext=(3, 2), textcoords="offset points")
        accuracy.draw_front(ax, points, key, cost, floor=1e-4)
        for X in accuracy.TARGETS:
            ax.axhline(X, color="grey", ls=":", lw=0.8)
        ax.axhline(floor, color="C3", ls="--", lw=0.8,
                   label="reference's own noise" if err else "reference split-half")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("run time of the estimate [s] (sum over realizations, one thread)")
        ax.set_title(title, fontsize=10)
    axes[0].set_ylabel("error against the reference (bars: 2 s.e.)")
    axes[0].legend(fontsize=7)
    fig.suptitle(f"particle engine, scene {base.name} (N0 = {base.particles.N0}, t_end = "
                 f"{base.run.t_end:g}): error against run time; labels: knob value at the "
                 f"largest R; reference dt = {A['ref_scene'].run.dt:g}, "
                 f"{len(A['ref_runs'])} realizations", fontsize=10)
    png = accuracy.save_figure(fig, out / "particle_accuracy.png")

    dts, alpha, alpha_se = A["dts"], A["alpha"], A["alpha_se"]
    (a0, a0_se), (c, _) = A["a0"], A["c"]
    fig, (ax1, ax2, ax3) = plt.subplots(1, 3, figsize=(15, 4.2))
    ax1.errorbar(dts, alpha, yerr=2 * alpha_se, fmt="o", color="C0", label="alpha_inf (2 s.e.)")
    grid = np.geomspace(dts.min() / 4, dts.max(), 100)
    ax1.plot(grid, a0 + c * np.sqrt(grid), "k-", lw=1,
             label=f"a0 + c dt^1/2, a0 = {a0:.3g} ± {a0_se:.2g}")
    if A["power"]:
        p0, _, pc, pp, _ = A["power"]
        ax1.plot(grid, p0 + pc * grid ** pp, "k--", lw=0.8, label=f"a0 + c dt^p, p = {pp:.2f}")
    ax1.axhline(a0, color="grey", ls=":", lw=0.8)
    ax1.set_ylabel("alpha_inf")
    ax1.legend(fontsize=8)
    for key, fmt, col, label in (("breakups", "o", "C3", "break-up events"),
                                 ("merges", "s", "C0", "merges")):
        y = np.array([r[key][0] for r in A["rates"]])
        e = np.array([r[key][1] for r in A["rates"]])
        ax2.errorbar(dts, y, yerr=2 * e, fmt=fmt, color=col, ms=4, label=label)
    mid = len(dts) // 2
    y0 = A["rates"][mid]["breakups"][0]
    ax2.plot(dts, y0 * (dts / dts[mid]) ** -0.5, "k:", lw=0.8, label="dt^(-1/2)")
    ax2.set_yscale("log")
    ax2.set_ylabel("events per aggregate per tau_f (averaging window)")
    ax2.legend(fontsize=8)
    frag = np.array([r["fragments"][0] for r in A["rates"]])
    frag_se = np.array([r["fragments"][1] for r in A["rates"]])
    ax3.errorbar(dts, frag, yerr=2 * frag_se, fmt="o", color="C2")
    if A["frag_fit"]:
        f0, _, fc, fp, _ = A["frag_fit"]
        ax3.plot(grid, f0 + fc * grid ** fp, "k--", lw=0.8,
                 label=f"f0 + c dt^p, f0 = {f0:.3f}, p = {fp:.2f}")
        ax3.legend(fontsize=8)
    ax3.set_ylabel("fragments per break-up event")
    for ax in (ax1, ax2, ax3):
        ax.set_xscale("log")
        ax.set_xticks(dts, [f"{d:g}" for d in dts], fontsize=7, rotation=40)
        ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
        ax.set_xlabel("dt [tau_f]")
    return png, accuracy.save_figure(fig, out / "particle_accuracy_dt.png")


def write_csv(A, results, window, out):
    """particle_accuracy.csv (one row per setting) and particle_accuracy_runs.csv (per run)."""
    ref = A["ref"]
    with atomic_open(out / "particle_accuracy.csv", newline="") as fh:
        wr = csv.writer(fh)
        wr.writerow(["setting", "knob", "R", "cost_cpu_s", "wall_s", "alpha", "alpha_se",
                     "err_alpha", "sigma_err_alpha", "tau", "tau_se", "err_tau",
                     "sigma_err_tau", "tv", "steady"])
        wr.writerow(["reference", "reference", len(A["ref_runs"]), f"{ref.cost:.2f}",
                     f"{ref.wall:.2f}", f"{ref.alpha:.5g}", f"{ref.alpha_se:.3g}", 0, 0,
                     f"{ref.tau:.5g}", f"{ref.tau_se:.3g}", 0, 0, f"{A['split_tv']:.4f}",
                     ref.steady])
        for p in A["points"]:
            wr.writerow([p.setting, p.knob, p.R, f"{p.cost:.2f}", f"{p.wall:.2f}",
                         f"{p.alpha:.5g}", f"{p.alpha_se:.3g}", f"{p.e_alpha:.4f}",
                         f"{p.s_alpha:.4f}", f"{p.tau:.5g}", f"{p.tau_se:.3g}",
                         f"{p.e_tau:.4f}", f"{p.s_tau:.4f}", f"{p.tv:.4f}", p.steady])
    with atomic_open(out / "particle_accuracy_runs.csv", newline="") as fh:
        wr = csv.writer(fh)
        wr.writerow(["setting", "seed", "cpu_s", "wall_s", "load", "alpha", "tau", "steady",
                     "breakups_per_aggregate_per_tau", "merges_per_aggregate_per_tau",
                     "fragments_per_breakup"])
        for name, runs in results.items():
            if name.startswith("skip:"):
                continue
            for r in runs:
                a, _, t, st = relax(r, window)
                wr.writerow([name, r["seed"], f"{r['cpu']:.2f}", f"{r['wall']:.2f}",
                             f"{r['load']:.2f}", f"{a:.5g}", f"{t:.5g}", st,
                             f"{r['breakups'] / r['window'] / r['n_window']:.5g}",
                             f"{r['collisions'] / r['window'] / r['n_window']:.5g}",
                             f"{r['fragments'] / max(1, r['breakups']):.4g}"])


def page(A, plan, base, results, meta, pngs):
    """The study's Markdown page."""
    ref, points, whole = A["ref"], A["points"], A["whole"]
    dts, alpha, alpha_se = A["dts"], A["alpha"], A["alpha_se"]
    (a0, a0_se), (c, c_se) = A["a0"], A["c"]
    dt_ref = A["ref_scene"].run.dt

    def fmt(p):
        if p is None:
            return "none"
        return (f"{p.setting}, R = {p.R}: {p.cost:.0f} s (alpha {100 * p.e_alpha:.1f} ± "
                f"{100 * p.s_alpha:.1f} %, tau {100 * p.e_tau:.1f} ± {100 * p.s_tau:.1f} %, "
                f"TV {p.tv:.3f})")

    best = ["| target | criterion | alpha_inf | tau_inf | distribution | all three |",
            "|---|---|---|---|---|---|"]
    for X in accuracy.TARGETS:
        for strict, label in ((True, "error + 2 s.e."), (False, "measured error")):
            best.append(f"| {X:.0%} | {label} | " + " | ".join(
                fmt(A["cheapest"][(X, w, strict)]) for w in accuracy.WHATS) + " |")

    def pred(key):
        if key not in A["predicted"]:
            return "no fit"
        got = A["predicted"][key]
        if got is None:
            return "unreachable for dt >= 1e-5"
        dt, R, cost, b = got
        return f"dt = {dt:.2g}, R = {R}: {cost:.0f} s (bias {100 * b:.1f} %)"

    predicted = []
    for X in accuracy.TARGETS:
        predicted.append(f"- within {X:.0%}: alpha_inf, bias c dt^(1/2): "
                         f"{pred(('alpha', 'sqrt', X))}; bias c dt^p: "
                         f"{pred(('alpha', 'power', X))}; tau_inf (no bias resolved): "
                         f"{pred(('tau', 'none', X))}.")
    i01 = int(np.argmin(np.abs(dts - BASE_DT)))
    e01 = whole[A["dt_settings"][i01].name]
    bias01, bias01_se = (alpha[i01] - a0) / a0, math.hypot(alpha_se[i01], a0_se) / a0
    power = A["power"]
    dt_rows = ["| dt | R | alpha_inf | tau_inf | TV | break-ups / aggregate / tau_f | "
               "merges / aggregate / tau_f | fragments / break-up | run time [s] |",
               "|---|---|---|---|---|---|---|---|---|"]
    for s, dt, r, cpu in zip(A["dt_settings"], dts, A["rates"], A["cpu"]):
        e = whole[s.name]
        tv = "-" if s.name == ref.setting else f"{e.tv:.3f}"
        dt_rows.append(
            f"| {dt:g} | {e.R} | {e.alpha:.3f} ± {e.alpha_se:.3f} | {e.tau:.2f} ± "
            f"{e.tau_se:.2f} | {tv} | {r['breakups'][0]:.4f} ± {r['breakups'][1]:.4f} | "
            f"{r['merges'][0]:.4f} ± {r['merges'][1]:.4f} | {r['fragments'][0]:.3f} ± "
            f"{r['fragments'][1]:.3f} | {cpu:.1f} |")
    base_est = whole.get(f"dt={BASE_DT:g}")
    knob_rows = []
    for p in (whole[s.name] for s in plan.settings if s.knob in ("kmax2", "N0")):
        if base_est is None:
            break
        d = (p.alpha - base_est.alpha) / base_est.alpha
        ds = math.hypot(p.alpha_se, base_est.alpha_se) / base_est.alpha
        dtau = (p.tau - base_est.tau) / base_est.tau
        dtau_s = math.hypot(p.tau_se, base_est.tau_se) / base_est.tau
        knob_rows.append(f"- {p.setting} (R = {p.R}) against dt = {BASE_DT:g} with the "
                         f"scene's kmax2 and N0: alpha_inf {100 * d:+.1f} ± {100 * ds:.1f} %, "
                         f"tau_inf {100 * dtau:+.1f} ± {100 * dtau_s:.1f} %, TV "
                         f"{total_variation(p.dist, base_est.dist):.3f}.")
    (q, q_se), (q3, q3_se) = A["breakup_slope"], A["breakup_slope_small"]
    findings = [
        f"- alpha_inf against dt, fitted a0 + c dt^(1/2): a0 = {a0:.3f} ± {a0_se:.3f}, "
        f"c = {c:.2f} ± {c_se:.2f}" + (
            f"; with the exponent free: p = {power[3]:.2f} ± {power[4]:.2f}, a0 = "
            f"{power[0]:.3f} ± {power[1]:.3f}" if power else "") + ".",
        f"- dt = {dts[i01]:g} (R = {e01.R}): alpha_inf {100 * e01.e_alpha:.1f} ± "
        f"{100 * e01.s_alpha:.1f} % from the reference and {100 * bias01:+.1f} ± "
        f"{100 * bias01_se:.1f} % from the dt -> 0 extrapolation; tau_inf "
        f"{100 * e01.e_tau:.1f} ± {100 * e01.s_tau:.1f} %; TV {e01.tv:.3f}.",
        f"- the reference's own error: statistical {100 * ref.alpha_se / ref.alpha:.1f} % "
        f"(alpha_inf), {100 * ref.tau_se / abs(ref.tau):.1f} % (tau_inf), split-half TV "
        f"{A['split_tv']:.3f} ({len(A['ref_runs']) // 2} against "
        f"{len(A['ref_runs']) - len(A['ref_runs']) // 2} realizations); its dt bias "
        f"c dt_ref^(1/2) / a0 = {100 * c * math.sqrt(dt_ref) / a0:+.1f} %" + (
            f" (p free: {100 * power[2] * dt_ref ** power[3] / power[0]:+.1f} %)"
            if power else "") + ".",
        f"- one realization's spread: {100 * A['spread']['alpha']:.1f} % (alpha_inf), "
        f"{100 * A['spread']['tau']:.1f} % (tau_inf), pooled over the dt settings; the "
        f"standard error of R realizations is that over sqrt(R).",
        f"- break-up events per aggregate per tau_f against dt: log-log slope {q:.3f} ± "
        f"{q_se:.3f} over dt = {dts.min():g} to {dts.max():g} ({q3:.3f} ± {q3_se:.3f} over "
        f"the three smallest); dt^(-1/2) would be -0.5." + (
            f" Fragments per break-up event, fitted f0 + c dt^p: f0 = "
            f"{A['frag_fit'][0]:.3f} ± {A['frag_fit'][1]:.3f}, p = {A['frag_fit'][3]:.2f} ± "
            f"{A['frag_fit'][4]:.2f}." if A["frag_fit"] else ""),
    ]
    return "\n".join([
        f"# Particle engine: error against run time (scene {base.name}, hash "
        f"{base.content_hash()})", "",
        f"Regenerate: `python -m reports.benchmarks.particle_accuracy"
        f"{' --fast' if plan is FAST else ''}` ({meta['workers']} worker processes; threads: "
        f"{meta.get('threads', 'one Numba thread each')}). Study wall time "
        f"{meta['elapsed'] / 60:.1f} min, {meta['cpu'] / 60:.1f} CPU min in the runs; load "
        f"average {meta['load0']:.1f} at the start, {meta['load1']:.1f} at the end. Run time "
        f"= CPU seconds of one-thread runs.", "",
        f"![Pareto]({pngs[0].name})", "", f"![dt]({pngs[1].name})", "",
        "## Cheapest measured settings", "",
        "Strict: error plus twice its standard error (setting and reference combined) at "
        "most the target; measured: the error itself (noisy); the distance counts as it "
        "is.", "", *best, "",
        "Predicted from the fitted dt bias and one realization's spread "
        "(bias^2 + spread^2 / R <= target^2, run time c0 + c1 / dt fitted to the dt "
        "settings):", "", *predicted, "",
        "## dt dependence", "", *dt_rows, "", *findings, "",
        "## Other knobs", "", *knob_rows, "",
        f"## What the skips save (accuracy scene to t = {plan.skip_t_end:g}, dt = "
        f"{base.run.dt:g}, seed {plan.skip_seed}, one thread; stage times are the least of "
        f"{plan.skip_repeats} repeats)", "",
        *skip_lines({k: v for k, v in results.items() if k.startswith("skip:")}), "",
        "## Every setting", "",
        "| setting | R | run time [s] | wall [s] | alpha_inf | err alpha [%] | tau_inf | "
        "err tau [%] | TV |", "|---|---|---|---|---|---|---|---|---|",
        f"| **reference** (dt = {dt_ref:g}) | {len(A['ref_runs'])} | {ref.cost:.0f} | "
        f"{ref.wall:.0f} | {ref.alpha:.3f} ± {ref.alpha_se:.3f} | - | {ref.tau:.2f} ± "
        f"{ref.tau_se:.2f} | - | split-half {A['split_tv']:.3f} |",
        *(f"| {p.setting} | {p.R} | {p.cost:.1f} | {p.wall:.1f} | {p.alpha:.3f} ± "
          f"{p.alpha_se:.3f} | {100 * p.e_alpha:.1f} ± {100 * p.s_alpha:.1f} | {p.tau:.2f} "
          f"± {p.tau_se:.2f} | {100 * p.e_tau:.1f} ± {100 * p.s_tau:.1f} | {p.tv:.3f} |"
          for p in points), ""])
