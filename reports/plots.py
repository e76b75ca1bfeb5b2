"""Axes-level plots shared by the report figures, both models overlaid wherever both exist.

- Size distributions are densities per logarithmic radius, dN/d ln r (aggregates per box
  per unit ln r), drawn as stairs on the radius bins themselves (`observables.radius_bins`,
  whose widths in ln r differ), so a flat density looks flat; the particles' band is one
  standard error of the realization mean.
- Axes over sizes that span a decade or more are logarithmic, with labels at 1, 2, 5 of
  each decade (at the decades only beyond three of them).
- Every line and band has a legend entry; in mean-size plots each realization's own steady
  window is shaded in the realization's colour, and each alpha_inf line is labelled with
  its value.
"""

from __future__ import annotations

import matplotlib
import matplotlib.pyplot as plt
import numpy as np
from matplotlib import ticker

from compare.analysis import observables as ob
from compare.base import names

PARTICLE_COLOUR = "tab:blue"
MEANFIELD_COLOUR = "tab:red"
PARTICLE = dict(color=PARTICLE_COLOUR)
MEANFIELD = dict(color=MEANFIELD_COLOUR, ls="--")
DENSITY_LABEL = r"$dN / d\ln r$ (aggregates per box)"
RADIUS_LABEL = r"radius $r / l_f$"


def subplots(*args, **kwargs):
    """`plt.subplots` on the agg backend: the pages write files and open no window. The
    backend is chosen here, where a figure is made, not when a module is imported."""
    matplotlib.use("agg")
    return plt.subplots(*args, **kwargs)


# ----------------------------------------------------------------------------- axes
def _ticks_in(lo: float, hi: float, subs) -> int:
    e = np.arange(np.floor(np.log10(lo)) - 1, np.ceil(np.log10(hi)) + 1)
    t = (np.asarray(subs, float)[:, None] * 10.0 ** e[None, :]).ravel()
    return int(((t >= lo * (1 - 1e-9)) & (t <= hi * (1 + 1e-9))).sum())


def readable_log_ticks(axis, lo: float, hi: float) -> None:
    """Labels in plain numbers at 1, 2 and 5 of each decade (at the decades only beyond
    three decades; at 1..9 or at round numbers where the range holds fewer than two of
    those); unlabelled minor ticks."""
    if not (np.isfinite(lo) and np.isfinite(hi) and lo > 0 and hi > lo):
        lo, hi = 1.0, 10.0
    decades = np.log10(hi / lo)
    fmt = ticker.FuncFormatter(lambda v, _: f"{v:g}")
    for subs in (((1.0,),) if decades > 3 else ()) + ((1.0, 2.0, 5.0), tuple(range(1, 10))):
        if _ticks_in(lo, hi, subs) >= 2:
            axis.set_major_locator(ticker.LogLocator(base=10, subs=subs))
            break
    else:
        ticks = [v for v in ticker.MaxNLocator(nbins=4).tick_values(lo, hi)
                 if lo <= v <= hi and v > 0]
        axis.set_major_locator(ticker.FixedLocator(ticks))
        fmt = ticker.FuncFormatter(lambda v, _: f"{v:.3g}")
    axis.set_major_formatter(fmt)
    axis.set_minor_locator(ticker.LogLocator(base=10, subs=np.arange(1, 10)))
    axis.set_minor_formatter(ticker.NullFormatter())


def log_axis(ax, which: str, lo: float, hi: float) -> None:
    """Logarithmic x or y axis over [lo, hi] with readable ticks."""
    getattr(ax, f"set_{which}scale")("log")
    getattr(ax, f"set_{which}lim")(lo, hi)
    readable_log_ticks(getattr(ax, f"{which}axis"), lo, hi)


def log_if_decades(ax, which: str, values, *, decades: float = 1.0) -> bool:
    """Make the axis logarithmic when the positive values span `decades` or more."""
    v = np.asarray([x for x in np.ravel(values) if np.isfinite(x) and x > 0], float)
    if v.size < 2 or v.max() < 10.0 ** decades * v.min():
        return False
    lo, hi = v.min(), v.max()
    log_axis(ax, which, lo / 1.3, hi * 1.3)
    return True


def log_radius_axis(ax, edges=None, *values, floor: float = 0.0) -> None:
    """Logarithmic radius axis, over the bins where any of `values` is above `floor`."""
    ax.set_xlabel(RADIUS_LABEL)
    if edges is None:
        ax.set_xscale("log")
        readable_log_ticks(ax.xaxis, 1.0, 10.0)
        return
    edges = np.asarray(edges, float)
    used = np.zeros(edges.size - 1, bool)
    for v in values:
        if v is not None:
            used |= np.nan_to_num(np.asarray(v, float)) > floor
    idx = np.flatnonzero(used)
    lo, hi = (edges[idx[0]], edges[idx[-1] + 1]) if idx.size else (edges[0], edges[-1])
    log_axis(ax, "x", lo, hi)


def _overlapping(boxes) -> bool:
    boxes = sorted(boxes, key=lambda b: (b.x0, b.y0))
    return any(a.overlaps(b) for i, a in enumerate(boxes) for b in boxes[i + 1:])


def tick_label_boxes(fig, axis) -> list:
    """The window extents of the axis' visible, non-empty tick labels, major and minor (the
    figure drawn)."""
    renderer = fig.canvas.get_renderer()
    lo, hi = sorted(axis.get_view_interval())
    out = []
    for tick in [*axis.get_major_ticks(), *axis.get_minor_ticks()]:
        label = tick.label1
        if (label.get_visible() and label.get_text().strip()
                and lo - 1e-12 * abs(hi - lo) <= tick.get_loc() <= hi + 1e-12 * abs(hi - lo)):
            out.append(label.get_window_extent(renderer))
    return out


def declutter_ticks(fig, rounds: int = 4) -> None:
    """Labels of no axis collide: where two tick labels of an axis overlap, its minor
    labels go, then every other major label is left blank (by value, so the choice holds
    when the figure is drawn again), up to `rounds` times; one drawing per round."""
    for _ in range(rounds):
        fig.canvas.draw()
        crowded = [axis for ax in fig.axes for axis in (ax.xaxis, ax.yaxis)
                   if _overlapping(tick_label_boxes(fig, axis))]
        if not crowded:
            return
        for axis in crowded:
            if any(t.label1.get_text().strip() for t in axis.get_minor_ticks()):
                axis.set_minor_formatter(ticker.NullFormatter())   # minor labels go first
                continue
            lo, hi = sorted(axis.get_view_interval())
            shown = [t.get_loc() for t in axis.get_major_ticks()
                     if t.label1.get_text().strip() and lo <= t.get_loc() <= hi]
            keep = set(shown[::2])
            old = axis.get_major_formatter()

            def fmt(v, pos, old=old, keep=keep):
                return old(v, pos) if any(abs(v - k) <= 1e-12 * max(abs(k), 1e-300)
                                          for k in keep) else ""

            axis.set_major_formatter(ticker.FuncFormatter(fmt))


def legend(ax, **kwargs) -> None:
    """A legend when there is something to label."""
    if ax.get_legend_handles_labels()[0]:
        ax.legend(**{"fontsize": 7, **kwargs})


# ----------------------------------------------------------------------------- distributions
def per_log_radius(counts, edges) -> np.ndarray:
    """Counts per radius bin -> dN / d ln r (each bin divided by its width in ln r)."""
    edges = np.asarray(edges, float)
    return np.asarray(counts, float) / np.diff(np.log(edges))


def realization_distributions(comp) -> np.ndarray:
    """[realization, bin]: each particle realization's steady counts per radius bin (its
    own steady window), on the comparison's bins."""
    from compare.analysis.comparison import particle_steady_counts

    scene = comp.scene
    out = []
    for run, win in zip(comp.particle, comp.windows):
        counts, _ = particle_steady_counts(run, win)
        _, d = ob.distribution_by_radius(counts, scene.particles.r1, scene.aggregates.df,
                                         comp.edges)
        out.append(d)
    return np.asarray(out, float).reshape(len(out), comp.edges.size - 1)


DEPTH = 1e-6   # density axes reach down to this fraction of their largest value


def positive_floor(*arrays) -> float:
    """The bottom of a log density axis: a third of the smallest positive value, but not
    below DEPTH of the largest (a mean-field tail of 1e-30 says nothing a particle run
    could show)."""
    v = np.concatenate([np.ravel(a) for a in arrays if a is not None])
    v = v[np.isfinite(v) & (v > 0)]
    return max(float(v.min()) / 3.0, DEPTH * float(v.max())) if v.size else 1e-3


def distribution(ax, comp, *, label: str = "", colour=None, band: bool = True,
                 meanfield: bool = True) -> None:
    """Steady dN/d ln r of both models on the shared radius bins: the particles' mean over
    realizations (solid stairs) with a band of one standard error, the mean field dashed;
    log radius axis over the occupied bins, log density axis."""
    edges = comp.edges
    tag = f", {label}" if label else ""
    pc = colour or PARTICLE_COLOUR
    mc = colour or MEANFIELD_COLOUR
    runs = realization_distributions(comp) if comp.windows else None
    p = per_log_radius(comp.dist_particle, edges)
    R = 0 if runs is None else runs.shape[0]
    ax.stairs(p, edges, color=pc, lw=1.4,
              label=f"particles{tag} (mean of {R} realizations)" if R
              else f"particles{tag}")
    lo_band = None
    if band and R >= 2:
        dens = per_log_radius(runs, edges)
        se = dens.std(axis=0, ddof=1) / np.sqrt(R)
        lo_band = np.clip(p - se, 0.0, None)
        ax.stairs(p + se, edges, baseline=lo_band, fill=True, color=pc, alpha=0.25, lw=0,
                  label=f"particles{tag}: ±1 standard error")
    m = None
    if meanfield and comp.dist_meanfield is not None:
        m = per_log_radius(comp.dist_meanfield, edges)
        closure = comp.scene.meanfield.closure
        ax.stairs(m, edges, color=mc, ls="--", lw=1.2,
                  label=f"mean field{tag} ({closure})")
    floor = positive_floor(p, m)
    log_radius_axis(ax, edges, p, m, floor=floor)
    top = 2.0 * max(float(np.nanmax(p)), float(np.nanmax(m)) if m is not None else 0.0,
                    floor)
    log_axis(ax, "y", floor, top)
    ax.set_ylabel(DENSITY_LABEL)


# ----------------------------------------------------------------------------- mean size
def _realization_colours(R: int):
    cmap = plt.get_cmap("Blues")
    return [cmap(0.45 + 0.5 * i / max(1, R - 1)) for i in range(R)]


def mean_size(ax, comp, *, label: str = "") -> None:
    """<a>(t): each realization's running mean (window run.window) in its own colour with
    its own steady window shaded, the particles' alpha_inf (mean ± standard error over
    realizations), the mean field's <a>(t) and its alpha_inf; each line labelled."""
    window = comp.scene.run.window
    tag = f", {label}" if label else ""
    colours = _realization_colours(len(comp.particle))
    values = []
    R = len(comp.particle)
    for i, (run, colour) in enumerate(zip(comp.particle, colours)):
        seed = run.attrs.get(names.ATTR_SEED, i)
        t = run[names.TIME].values
        y = ob.running_mean(t, run[names.MEAN_SIZE].values, window)
        values.append(y)
        ax.plot(t, y, lw=0.8, color=colour, label=f"particles{tag}, seed {seed}")
        if i < len(comp.windows):
            win = comp.windows[i]
            # each realization's window: a band of the axes' height of its own
            ax.axvspan(win.start, win.end, ymin=i / R, ymax=(i + 1) / R, color=colour,
                       alpha=0.18, lw=0,
                       label=f"steady window, seed {seed} [{win.start:.3g}, {win.end:.3g}]")
    a = comp.alpha_particle
    ax.axhline(a.value, lw=1.4, color=PARTICLE_COLOUR,
               label=rf"particles{tag} $\alpha_\infty$ = {a}")
    values.append([a.value])
    if comp.meanfield is not None:
        mf = comp.meanfield
        y = mf[names.MEAN_SIZE].values
        values.append(y)
        ax.plot(mf[names.TIME].values, y, lw=1.2, label=f"mean field{tag} <a>(t)",
                **MEANFIELD)
        if comp.alpha_meanfield is not None and np.isfinite(comp.alpha_meanfield.value):
            ax.axhline(comp.alpha_meanfield.value, lw=1.0, color=MEANFIELD_COLOUR, ls=":",
                       label=rf"mean field{tag} $\alpha_\infty$ = "
                             f"{comp.alpha_meanfield.value:.4g}")
    log_if_decades(ax, "y", np.concatenate([np.ravel(v) for v in values]))
    ax.set_xlabel(r"$t / \tau_f$")
    ax.set_ylabel(rf"$\langle a \rangle$ (primaries; particles: running mean over "
                  rf"{window:g} $\tau_f$)")


# ----------------------------------------------------------------------------- fragments
def particle_fragments(runs) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(n, % of events with n fragments over all runs, its standard error from the spread
    of the realizations' percentages; nan with one realization)."""
    F = max([2, *(int(r[names.FRAGMENTS].values.max()) for r in runs
                  if r.sizes[names.FRAGMENTS])])
    n = np.arange(2, F + 1)
    per_run = np.zeros((len(runs), n.size))
    for i, r in enumerate(runs):
        if r.sizes[names.FRAGMENTS]:
            per_run[i, r[names.FRAGMENTS].values - 2] += r[names.FRAGMENTS_PER_EVENT].values
    pct = ob.fragments_histogram(n, per_run.sum(axis=0))
    with_events = [row for row in per_run if row.sum() > 0]
    if len(with_events) >= 2:
        each = np.array([ob.fragments_histogram(n, row) for row in with_events])
        se = each.std(axis=0, ddof=1) / np.sqrt(len(with_events))
    else:
        se = np.full(n.size, np.nan)
    return n, pct, se


def meanfield_fragments(comp, *, nmax: int = 40) -> tuple[np.ndarray, np.ndarray] | None:
    """(n, % of the mean field's break-up events at its steady state with n fragments), from
    its closure and the shared cascade law (`smoluchowski_model.events`); None without a
    steady mean field, or with a closure whose events that law does not give: measured
    (tallies, not shear), first_passage (break-ups of the size x shear balance, not a rate
    per size)."""
    mf = comp.meanfield
    if mf is None or not bool(mf.attrs.get("steady", True)) \
            or comp.scene.meanfield.closure in ("measured", "first_passage"):
        return None
    from smoluchowski_model.events import fragments_per_event

    n, events = fragments_per_event(comp.scene, mf, nmax=nmax)
    if not events.sum() > 0:
        return None
    return n, ob.fragments_histogram(n, events)


def fragments(ax, runs, *, label: str = "", offset: float = 0.0, width: float = 0.8,
              colour=None, meanfield=None, meanfield_colour=None) -> None:
    """% of break-up events with n fragments (paper Fig. 3): the particles' bars (all
    realizations, whole run) with error bars from the realizations, and the mean field's
    expected share at its steady state (`meanfield`: (n, %)) as markers on the bars;
    log y axis."""
    n, pct, se = particle_fragments(runs)
    tag = f", {label}" if label else ""
    colour = colour or PARTICLE_COLOUR
    shown = pct > 0
    has_se = bool(np.isfinite(se[shown]).any()) if shown.any() else False
    ax.bar(n[shown] + offset, pct[shown], width=width, color=colour, alpha=0.75,
           yerr=np.nan_to_num(se[shown]) if has_se else None, capsize=1.5,
           error_kw=dict(lw=0.6), label=f"particles{tag} ({len(runs)} realizations)")
    lows = [float(pct[shown].min())] if shown.any() else []
    if meanfield is not None:
        n_m, p_m = meanfield
        keep = p_m > 1e-6
        ax.plot(n_m[keep] + offset, p_m[keep], marker="o", ms=3.5, ls="none",
                mfc="white", mew=1.2, color=meanfield_colour or MEANFIELD_COLOUR,
                label=f"mean field{tag} (expected at its steady state)")
        if keep.any():
            lows.append(float(p_m[keep].min()))
    low = min(lows) / 3 if lows else 1e-3
    ax.set_yscale("log")
    ax.set_ylim(low, 150)
    readable_log_ticks(ax.yaxis, low, 150)
    ax.xaxis.set_major_locator(ticker.MaxNLocator(integer=True))   # counts: whole numbers
    ax.set_xlabel("fragments per break-up event")
    ax.set_ylabel("% of break-up events")
