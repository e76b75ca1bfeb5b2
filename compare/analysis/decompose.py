"""Which part of the mean field carries its error: the 2 x 2 decomposition.

For a scene with particle runs the mean field is solved four times, with the aggregation
kernel {theory: the scene's meanfield.kernel, measured: tallied in the runs} crossed with
the break-up closure {theory: the scene's meanfield.closure, measured: the runs' break-up
rates and fragment matrix}. Each cell has alpha_inf, tau_inf and the total-variation
distance of its steady distribution to the particles'; the particles' own values with
their standard errors are the reference row. Read it as a change of one part at a time:

- theory x theory is the mean field as the scene defines it; its difference from the
  particles is the whole error;
- measured kernel x theory closure minus theory x theory is the kernel's share (what the
  theoretical collision rates get wrong);
- theory kernel x measured closure minus theory x theory is the closure's share;
- measured x measured against the particles is what neither a rate kernel nor a rate
  closure expresses (correlations the mean field has no term for, e.g. fragments that
  re-merge); the interaction, mm - mt - tm + tt, says whether the two shares add.

The measured kernel and closure are those of `compare.analysis.measure` (`kernel_on_grid` with the
scene's kernel as the shape within each size class, `breakup_on_grid`), and the four
solves are `compare.analysis.measured_meanfield` restricted to these cells, on the discrete grid
(the tallies are per size) with the automatic grid's first end when max_size is "auto", or
twice the largest aggregate of the runs if that is less (the measured kernel is 0 beyond the
pairs the runs saw; a theoretical cell that loses mass past the end says so in its note).
Where that end passes `measured_meanfield.MAX_DISCRETE`, the tallies stop there and the four
solves run on the scene's sectional grid to the automatic grid's first end, the per-size
tallies spread on its pivots by the fixed-pivot weights
(`compare.analysis.measured_closure.on_sectional_grid`).

`compare decompose SCENE` runs it on the particle results `compare run` wrote into the
output folder and writes `decomposition_<hash>.md`, `.csv` and `.nc` there (<hash>: the
scene's content hash); `compare report scene` / `compare quick` show it when it is there.
"""

from __future__ import annotations

import csv
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from compare.analysis.observables import Estimate
from compare.base.scene import Scene

__all__ = ["Decomposition", "Cell", "decompose", "decomposition_paths", "read_decomposition",
           "PARTS"]

PARTS = ("theory", "measured")
NUMBERS = ("alpha_inf", "tau_inf", "tv_distance", "tv_ci_low", "tv_ci_high", "tv_p_value",
           "z_alpha", "mean_size_end", "steady")


@dataclass(frozen=True)
class Cell:
    """One solve of the table: the kernel and closure it used (each "theory" or
    "measured") and what came out."""

    kernel: str
    closure: str
    alpha_inf: float
    tau_inf: float
    tv_distance: float
    tv_ci_low: float
    tv_ci_high: float
    tv_p_value: float
    z_alpha: float
    mean_size_end: float
    steady: bool
    note: str = ""


@dataclass
class Decomposition:
    scene: Scene                 # the scene the four solves ran on (discrete grid)
    source: Scene                # the scene as given
    alpha_particle: Estimate
    tau_particle: Estimate
    mean_size_end_particle: float
    tv_noise: float              # TV distance of an n_effective sample from its own law
    n_effective: float
    seeds: list
    cells: dict                  # (kernel part, closure part) -> Cell
    kernel_info: dict = field(default_factory=dict)
    breakup_info: dict = field(default_factory=dict)
    steady_limit: float = float("nan")             # each solve ran at most to this time
    measured: dict = field(default_factory=dict)   # arrays fed to the solver (not saved)

    @property
    def kernel(self) -> str:
        return self.source.meanfield.kernel

    @property
    def closure(self) -> str:
        return self.source.meanfield.closure

    def cell(self, kernel: str, closure: str) -> Cell:
        return self.cells[(kernel, closure)]

    # -------------------------------------------------------------------- the shares
    def shares(self) -> dict:
        """{share: {quantity: change}}: kernel (mt - tt), closure (tm - tt), interaction
        (mm - mt - tm + tt), both (mm - tt), and what is left (mm - particles)."""
        q = ("alpha_inf", "tau_inf", "tv_distance")
        v = {k: {n: getattr(self.cell(*k), n) for n in q} for k in self.cells}
        tt, mt = v[("theory", "theory")], v[("measured", "theory")]
        tm, mm = v[("theory", "measured")], v[("measured", "measured")]
        part = {"alpha_inf": self.alpha_particle.value, "tau_inf": self.tau_particle.value,
                "tv_distance": 0.0}
        return {
            "kernel": {n: mt[n] - tt[n] for n in q},
            "closure": {n: tm[n] - tt[n] for n in q},
            "interaction": {n: mm[n] - mt[n] - tm[n] + tt[n] for n in q},
            "both": {n: mm[n] - tt[n] for n in q},
            "error of theory x theory": {n: tt[n] - part[n] for n in q},
            "left with both measured": {n: mm[n] - part[n] for n in q},
        }

    # -------------------------------------------------------------------- Markdown
    def _label(self, kernel: str, closure: str) -> str:
        k = f"theory (`{self.kernel}`)" if kernel == "theory" else "measured"
        c = f"theory (`{self.closure}`)" if closure == "theory" else "measured"
        return f"{k} | {c}"

    def table(self) -> str:
        """The table, the shares and how to read them, as Markdown."""
        a, t = self.alpha_particle, self.tau_particle
        lines = [
            "| kernel | closure | alpha_inf | vs particles | tau_inf | vs particles | "
            "TV distance [95 % CI] | p | note |",
            "|---|---|---|---|---|---|---|---|---|",
            f"| particles | (reference) | {a} | | "
            f"{t} | | {self.tv_noise:.3f} (sampling alone) | | "
            f"{a.n} realizations, n_eff = {self.n_effective:.0f}; <a>(t_end) = "
            f"{_num(self.mean_size_end_particle, '.3f')} |",
        ]
        for kp, cp in [("theory", "theory"), ("measured", "theory"), ("theory", "measured"),
                       ("measured", "measured")]:
            c = self.cell(kp, cp)
            note = c.note or ("" if c.steady else "no steady state")
            if not c.steady and math.isfinite(c.mean_size_end):
                note = (note + "; " if note else "") + f"<a>(t_end) = {c.mean_size_end:.3f}"
            lines.append(
                f"| {self._label(kp, cp)} | {_num(c.alpha_inf, '.3f')} | "
                f"{_rel(c.alpha_inf, a)} | {_num(c.tau_inf, '.2f')} | {_rel(c.tau_inf, t)} | "
                f"{_num(c.tv_distance, '.3f')} [{_num(c.tv_ci_low, '.3f')}, "
                f"{_num(c.tv_ci_high, '.3f')}] | {_num(c.tv_p_value, '.3g')} | {note} |")
        sh = self.shares()
        lines += [
            "",
            "| share | change of alpha_inf | change of tau_inf | change of TV distance |",
            "|---|---|---|---|",
        ]
        rows = [("kernel: measured kernel row - theory row (theory closure)", "kernel"),
                ("closure: measured closure row - theory row (theory kernel)", "closure"),
                ("interaction: mm - mt - tm + tt", "interaction"),
                ("both measured - theory x theory", "both"),
                ("error of theory x theory (against the particles)",
                 "error of theory x theory"),
                ("left with both measured (against the particles)",
                 "left with both measured")]
        for label, key in rows:
            s = sh[key]
            lines.append(f"| {label} | {_signed(s['alpha_inf'], a.value)} | "
                         f"{_signed(s['tau_inf'], t.value)} | {_num(s['tv_distance'], '+.3f')} |")
        lines += ["", self.how_to_read()]
        return "\n".join(lines)

    def how_to_read(self) -> str:
        return (
            "How to read it: theory x theory is the mean field as the scene defines it "
            f"(kernel `{self.kernel}`, closure `{self.closure}`); its difference from the "
            "particles is the whole error. The change from the theory row to the "
            "measured-kernel row (same closure) is the kernel's share, the change to the "
            "measured-closure row (same kernel) the closure's share; the interaction says "
            "whether the two add. What is left with both measured is what no rate kernel "
            "and rate closure can express (correlations between aggregates, e.g. fragments "
            "that re-merge). The particles' TV entry is the distance a sample of n_eff "
            "independent aggregates has from its own distribution: a cell near it is "
            "within sampling. Relative changes in brackets are of the particles' value. "
            f"All four solves on {self._grid()} "
            f"(the scene's own grid: {self.source.meanfield.grid}, max_size "
            f"{self.source.meanfield.max_size}); measured kernel: "
            f"{self.kernel_info.get('class_pairs_measured', '?')} of "
            f"{self.kernel_info.get('class_pairs', '?')} size-class pairs with their own "
            f"level (overall measured / theory "
            f"{_num(self.kernel_info.get('overall_ratio', float('nan')), '.3f')}); measured "
            f"closure: {_num(self.breakup_info.get('events', float('nan')), '.0f')} break-up "
            f"events, {self.breakup_info.get('sizes_with_own_rate', '?')} sizes with their "
            f"own rate{self._continued()}. Seeds {', '.join(str(s) for s in self.seeds)}.")

    def _grid(self) -> str:
        """The grid the four solves ran on, in words."""
        mf = self.scene.meanfield
        if mf.grid == "discrete":
            return f"the discrete grid to {mf.max_size}"
        b = self.breakup_info
        return (f"the sectional grid to {mf.max_size} ({b.get('grid_pivots', '?')} pivots: "
                f"every size to {mf.discrete_below}, then ratio {mf.grid_ratio:g}), the "
                f"tallies per size to {b.get('tallies_grid', '?')} spread on its pivots by "
                f"the fixed-pivot weights")

    def _continued(self) -> str:
        """Where the measured closure is continued by the theory's, and at what level."""
        b = self.breakup_info
        if "theory_beyond_size" not in b:
            return ""
        return (f", continued past size {b['theory_beyond_size']} by the theory closure "
                f"at {_num(b.get('ratio_to_theory', float('nan')), '.3f')} x its events in "
                f"the last dense classes")

    # -------------------------------------------------------------------- files
    def to_dataset(self):
        import xarray as xr

        from compare.base import names

        coords = {"kernel": ("kernel", list(PARTS)), "closure": ("closure", list(PARTS))}
        shape = (len(PARTS), len(PARTS))
        data = {}
        units = {"alpha_inf": ("primaries", "steady mean size (Eq. 25)"),
                 "tau_inf": ("tau_f", "relaxation time (Eq. 24)"),
                 "tv_distance": ("1", "total-variation distance of the steady distribution "
                                      "to the particles' (radius bins)"),
                 "tv_ci_low": ("1", "TV distance, lower end of the 95 % bootstrap interval"),
                 "tv_ci_high": ("1", "TV distance, upper end of the 95 % bootstrap interval"),
                 "tv_p_value": ("1", "p-value of the TV distance under the mean field"),
                 "z_alpha": ("1", "(alpha_particle - alpha_inf) / particle standard error"),
                 "mean_size_end": ("primaries", "mean size <a> at run.t_end"),
                 "steady": ("1", "1: the solve reached a steady state")}
        for name in NUMBERS:
            arr = np.full(shape, np.nan)
            for (kp, cp), c in self.cells.items():
                arr[PARTS.index(kp), PARTS.index(cp)] = float(getattr(c, name))
            data[name] = (("kernel", "closure"), arr, names.attrs(*units[name]))
        notes = np.empty(shape, dtype=object)
        for (kp, cp), c in self.cells.items():
            notes[PARTS.index(kp), PARTS.index(cp)] = c.note
        data["note"] = (("kernel", "closure"), notes.astype(str))
        a, t = self.alpha_particle, self.tau_particle
        attrs = {
            names.ATTR_SCENE: self.source.to_json(),
            names.ATTR_SCENE_HASH: self.source.content_hash(),
            "solved_scene": self.scene.to_json(),
            "kernel_theory": self.kernel, "closure_theory": self.closure,
            "alpha_particle": a.value, "alpha_particle_stderr": a.stderr,
            "tau_particle": t.value, "tau_particle_stderr": t.stderr,
            "realizations": int(a.n), "particle_steady": int(bool(a.steady)),
            "mean_size_end_particle": self.mean_size_end_particle,
            "tv_noise": self.tv_noise, "n_effective": self.n_effective,
            "seeds": json.dumps([int(s) for s in self.seeds]),
            "kernel_info": json.dumps(self.kernel_info),
            "breakup_info": json.dumps(self.breakup_info),
            "steady_limit": self.steady_limit,
        }
        return xr.Dataset(data, coords=coords, attrs=attrs)

    @classmethod
    def from_dataset(cls, ds) -> "Decomposition":
        at = ds.attrs
        cells = {}
        for kp in PARTS:
            for cp in PARTS:
                sel = ds.sel(kernel=kp, closure=cp)
                vals = {n: float(sel[n].values) for n in NUMBERS}
                vals["steady"] = bool(vals["steady"])
                cells[(kp, cp)] = Cell(kp, cp, note=str(sel["note"].values), **vals)
        a = Estimate(float(at["alpha_particle"]), float(at["alpha_particle_stderr"]),
                     int(at["realizations"]), bool(at["particle_steady"]))
        t = Estimate(float(at["tau_particle"]), float(at["tau_particle_stderr"]),
                     int(at["realizations"]), bool(at["particle_steady"]))
        return cls(Scene.from_json(at["solved_scene"]), Scene.from_json(at["scene"]), a, t,
                   float(at["mean_size_end_particle"]), float(at["tv_noise"]),
                   float(at["n_effective"]), json.loads(at["seeds"]), cells,
                   json.loads(at["kernel_info"]), json.loads(at["breakup_info"]),
                   float(at.get("steady_limit", float("nan"))))

    def write(self, out_dir: Path, *, command: str | None = None) -> dict:
        """decomposition_<hash>.md, .csv and .nc in out_dir; returns {suffix: path}."""
        from compare.base.io import atomic_open, write_dataset, write_text

        paths = decomposition_paths(out_dir, self.source)
        write_dataset(self.to_dataset(), paths["nc"])
        a, t = self.alpha_particle, self.tau_particle
        with atomic_open(paths["csv"], newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["kernel", "closure", *NUMBERS, "note"])
            w.writerow(["particles", "", a.value, t.value, 0.0, "", "", "", 0.0,
                        self.mean_size_end_particle, int(bool(a.steady)),
                        f"reference; stderr alpha {a.stderr:.6g}, tau {t.stderr:.6g}; "
                        f"TV from sampling alone {self.tv_noise:.6g}; {a.n} realizations"])
            for (kp, cp), c in self.cells.items():
                w.writerow([f"{kp} ({self.kernel})" if kp == "theory" else kp,
                            f"{cp} ({self.closure})" if cp == "theory" else cp,
                            *(repr(float(getattr(c, n))) for n in NUMBERS), c.note])
        body = [f"# Which part of the mean field carries its error: scene "
                f"'{self.source.name}'", "", self.table(), ""]
        if command:
            body += [f"Regenerate: `{command}`", ""]
        body += [f"Scene hash `{self.source.content_hash()}`; the numbers are in "
                 f"{paths['csv'].name} and {paths['nc'].name} (with the scene).", ""]
        write_text(paths["md"], "\n".join(body))
        return paths


def _num(v, spec: str) -> str:
    try:
        v = float(v)
    except (TypeError, ValueError):
        return str(v)
    return format(v, spec) if math.isfinite(v) else "–"


def _rel(v: float, ref: Estimate) -> str:
    """Relative difference to the particles and its z-score."""
    if not (math.isfinite(v) and ref.value):
        return "–"
    rel = v / ref.value - 1.0
    z = (v - ref.value) / ref.stderr if ref.stderr > 0 else float("nan")
    return f"{rel:+.1%} (z = {_num(z, '+.1f')})"


def _signed(change: float, ref: float) -> str:
    if not math.isfinite(change):
        return "–"
    return f"{change:+.3g} ({change / ref:+.1%})" if ref else f"{change:+.3g}"


def decomposition_paths(out_dir: Path, scene: Scene) -> dict:
    stem = f"decomposition_{scene.content_hash()}"
    return {s: Path(out_dir) / f"{stem}.{s}" for s in ("md", "csv", "nc")}


def read_decomposition(out_dir: Path, scene: Scene) -> Decomposition | None:
    """The decomposition `compare decompose` wrote for this scene into out_dir, if any."""
    from compare.base.io import read_dataset

    path = decomposition_paths(out_dir, scene)["nc"]
    if not path.exists():
        return None
    return Decomposition.from_dataset(read_dataset(path))


def _sampling_tv(dist: np.ndarray, n_effective: float, *, n_boot: int, seed: int) -> float:
    """Mean TV distance of a multinomial sample of n_effective aggregates from `dist`."""
    from compare.analysis.agreement import total_variation

    p = np.clip(np.asarray(dist, float), 0.0, None)
    if p.sum() <= 0:
        return float("nan")
    rng = np.random.default_rng(seed)
    n = max(1, int(round(n_effective)))
    return float(np.mean([total_variation(rng.multinomial(n, p / p.sum()), p)
                          for _ in range(n_boot)]))


def decompose(scene: Scene, runs: list, *, steady_limit: float | None = None,
              case_timeout: float | None = 300.0, n_boot: int = 1000,
              progress=None) -> Decomposition:
    """The 2 x 2 table of `scene` from its particle runs `runs` (module docstring).

    steady_limit, case_timeout, n_boot and progress as in `compare.analysis.measured_meanfield`
    (case_timeout None solves in this process)."""
    from compare.analysis.measured_meanfield import measured_meanfield

    kernel, closure = scene.meanfield.kernel, scene.meanfield.closure
    table = measured_meanfield(scene, runs, kernels=(kernel,), closures=(closure,),
                               hybrids=(closure,), measured_closure_with=(kernel,),
                               shape=kernel, steady_limit=steady_limit,
                               case_timeout=case_timeout, n_boot=n_boot, progress=progress)
    cells = {}
    for kp in PARTS:
        for cp in PARTS:
            r = table.row("measured" if kp == "measured" else kernel,
                          "measured" if cp == "measured" else closure)
            cells[(kp, cp)] = Cell(kp, cp, r.alpha, r.tau, r.tv, float(r.tv_ci[0]),
                                   float(r.tv_ci[1]), r.p_value, r.z_alpha, r.mean_size_end,
                                   bool(r.steady), r.note)
    seeds = [int(r.attrs.get("seed", i)) for i, r in enumerate(runs)]
    noise = _sampling_tv(table.dist_particle, table.n_effective, n_boot=n_boot,
                         seed=scene.run.seed)
    return Decomposition(table.scene, scene, table.alpha_particle, table.tau_particle,
                         table.mean_size_end, noise, table.n_effective, seeds, cells,
                         _plain(table.kernel_info), _plain(table.breakup_info),
                         float(table.steady_limit), table.measured)


def _plain(d: dict) -> dict:
    """JSON-safe copy (numpy scalars as Python numbers)."""
    return {k: (v.item() if hasattr(v, "item") else v) for k, v in d.items()}
