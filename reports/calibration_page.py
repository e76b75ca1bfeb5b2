"""The page of a calibration (`compare calibrate`, `compare.analysis.calibrate`): calibration.md
(the fitted factors, the held-out errors before and after, every point), calibration.png (the
particles, the uncorrected and the calibrated mean field, fitted and held-out points) and
calibration.csv."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from compare.analysis.calibrate import POINT_FIELDS, Calibration
from compare.base.io import atomic_open, write_text

__all__ = ["draw_figure", "markdown", "save_figure", "short_labels", "write"]


def markdown(cal: Calibration, figure: str | None = None, command: str | None = None) -> str:
    """The page calibration.md: the fit, the held-out errors, every point; `figure` the
    file name of its figure beside it, `command` what made it."""
    obs, err = cal.observed(), cal.errors()
    out = ["## Calibrated mean field", "",
           f"The mean field (closure `{cal.closure}`, base scene `{cal.base}`) with its "
           f"correction factors fitted to the particle model's "
           + " and ".join(f"`{t}`" for t in cal.targets)
           + f" on {int((~cal.held_out).sum())} points by weighted least squares with "
           f"exact gradients (`compare.analysis.calibrate`), then compared with the particles on "
           f"{int(cal.held_out.sum())} held-out points. The factors act on the mean "
           f"field only.", ""]
    if command:
        out += [f"Made by `{command}`.", ""]
    out += ["| parameter | start | fitted | std. error (realizations) | "
            "std. error x sqrt(reduced chi^2) |", "|---|---|---|---|---|"]
    for p, s0, v, e, es in zip(cal.parameters, cal.start, cal.fitted, cal.sigma,
                               cal.sigma_scaled):
        out.append(f"| `{p}` | {s0:.4g} | {v:.4g} | {e:.2g} | {es:.2g} |")
    out += ["", f"Reduced chi^2 of the fit: {cal.chi2_red:.3g} "
            f"({cal.evaluations} model evaluations, {cal.wall_s:.0f} s). {cal.message}",
            "", "Held-out points, rms relative error of the mean field against the "
            "particles:", "", "| target | before | after |", "|---|---|---|"]
    for t, b, a in zip(cal.targets, cal.relative_errors("before"),
                       cal.relative_errors("after")):
        out.append(f"| `{t}` | {b:.3g} | {a:.3g} |")
    out += ["", "| point | role | realizations | "
            + " | ".join(f"{t} particles | before | after" for t in cal.targets) + " |",
            "|---|---|---|" + "---|---|---|" * len(cal.targets)]
    for i, o in enumerate(cal.observations):
        cells = []
        for j, _ in enumerate(cal.targets):
            cells += [f"{obs[i, j]:.4g} +- {err[i, j]:.2g}", f"{cal.before[i, j]:.4g}",
                      f"{cal.after[i, j]:.4g}"]
        role = "held out" if cal.held_out[i] else "fit"
        out.append(f"| {o.label} | {role} | {o.realizations} | " + " | ".join(cells)
                   + " |")
    if cal.notes:
        out += [""] + [f"- {n}" for n in cal.notes]
    if figure:
        out += ["", f"![calibrated mean field and particles]({figure})"]
    return "\n".join(out) + "\n"

def short_labels(cal: Calibration) -> list[str]:
    """Point labels: the variant (which names the rule and its reading of Eq. 17) and
    the columns where the point differs from the value most points share (the base)."""
    obs = cal.observations
    named = any(o.columns.get("variant") for o in obs)
    cols = [c for c in POINT_FIELDS
            if not (named and c in ("rule", "zeta_threshold"))
            and len({o.columns.get(c, "") for o in obs}) > 1]
    common = {}
    for c in cols:
        values = [o.columns.get(c, "") for o in obs]
        common[c] = max(set(values), key=values.count)

    def text(value: str) -> str:
        try:
            return f"{float(value):g}"
        except ValueError:
            return value

    out = []
    for o in obs:
        parts = [o.columns.get("variant", "")] if named else []
        parts += [f"{c}={text(o.columns.get(c, ''))}" for c in cols
                  if o.columns.get(c, "") != common[c]]
        out.append(" ".join(p for p in parts if p) or o.label)
    return out

def save_figure(cal: Calibration, path: Path) -> Path:
    """`draw_figure` saved to path."""
    import matplotlib.pyplot as plt

    fig = draw_figure(cal)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path

def draw_figure(cal: Calibration):
    """One panel per target, one above the other, as wide as the points need (each
    point's label upright beneath it); a target whose values span a decade or more on
    a logarithmic axis."""
    import matplotlib

    matplotlib.use("agg")
    import matplotlib.pyplot as plt

    obs, err = cal.observed(), cal.errors()
    order = np.concatenate([np.flatnonzero(~cal.held_out), np.flatnonzero(cal.held_out)])
    xs = np.arange(order.size)
    labels = short_labels(cal)
    width = min(40.0, max(7.0, 0.22 * order.size + 2.0))
    fig, axes = plt.subplots(len(cal.targets), 1, figsize=(width, 4.2 * len(cal.targets)
                                                            + 1.6), squeeze=False)
    n_fit = int((~cal.held_out).sum())
    for j, (ax, t) in enumerate(zip(axes[:, 0], cal.targets)):
        if 0 < n_fit < order.size:
            ax.axvspan(n_fit - 0.5, order.size - 0.5, color="tab:blue", alpha=0.08,
                       label="held out (not fitted)")
        ax.errorbar(xs - 0.15, obs[order, j], yerr=err[order, j], fmt="s", ms=4,
                    color="black", capsize=2, label="particles (mean +- s.e.)")
        ax.plot(xs, cal.before[order, j], "o", ms=4, mfc="none", color="tab:gray",
                label="mean field, uncorrected")
        ax.plot(xs + 0.15, cal.after[order, j], "o", ms=4, color="tab:red",
                label="mean field, calibrated")
        ax.set_xlim(-0.6, order.size - 0.4)
        ax.set_xticks(xs, [labels[i] for i in order], rotation=90, fontsize=7)
        values = np.concatenate([obs[:, j], cal.before[:, j], cal.after[:, j]])
        values = values[np.isfinite(values) & (values > 0)]
        if values.size >= 2 and values.max() >= 10.0 * values.min():
            ax.set_yscale("log")
        ax.set_ylabel({"alpha_inf": "alpha_inf (primaries)",
                       "tau_inf": "tau_inf (tau_f)"}.get(t, t))
        ax.set_title(t, fontsize=10)
    handles, names_ = axes[0][0].get_legend_handles_labels()
    fig.legend(handles, names_, loc="upper center", ncol=4, fontsize=8, frameon=False)
    fig.tight_layout(rect=(0, 0, 1, 1 - 0.5 / fig.get_figheight()))
    return fig

def write(cal: Calibration, out_dir: str | Path, *, command: str | None = None) -> dict:
    """calibration.md, calibration.png and calibration.csv in out_dir."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    png = save_figure(cal, out_dir / "calibration.png")
    md = out_dir / "calibration.md"
    write_text(md, markdown(cal, figure=png.name, command=command))
    rows = out_dir / "calibration.csv"
    obs, err = cal.observed(), cal.errors()
    with atomic_open(rows, newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["point", "held_out", "realizations"]
                   + [f"{t}{s}" for t in cal.targets
                      for s in ("", "_se", "_before", "_after")])
        for i, o in enumerate(cal.observations):
            w.writerow([o.label, int(cal.held_out[i]), o.realizations]
                       + [v for j in range(len(cal.targets))
                          for v in (obs[i, j], err[i, j], cal.before[i, j],
                                    cal.after[i, j])])
    return {"markdown": md, "figure": png, "table": rows}
