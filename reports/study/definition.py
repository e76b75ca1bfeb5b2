"""The study's definition: its variants, readings of Eq. 17, points and rows."""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

from compare.analysis.places import OUT_ROOT, PAPER_DATA
from compare.base import keys
from compare.base.errors import UsageError
from compare.base.scene import Scene, load_scene

FOLDER = PAPER_DATA
CHECKPOINTS = OUT_ROOT / "study"
CSV_NAME, NC_NAME, LOCK_NAME, PAGE_NAME = "points.csv", "summaries.nc", ".points.lock", \
    "report.md"
GROUPS = ("base", "gamma", "df", "N0", "dt", "W1")
CLOSURES = ("formation", "formation_renewal", "formation_crossing", "first_passage")
SAMPLES = 200                       # <a>(t) is stored as block means on about this many times
MEANFIELD_ERRORS = (RuntimeError, ValueError, ArithmeticError)  # solver failures: a NaN row


# ------------------------------------------------------------------------- the study
@dataclass(frozen=True)
class Variant:
    """A fragmentation rule with a reading of Eq. 17."""

    name: str
    rule: str
    zeta_threshold: str | float
    label: str


VARIANTS = (
    Variant("large_scale", "large_scale", "rule", "large-scale"),
    Variant("uniform", "uniform", "rule", "uniform"),
    Variant("erosion", "erosion", "rule", "erosion (zeta 0.6 in Eq. 17)"),
    Variant("erosion_zeta0", "erosion", 0.0, "erosion, zeta-free threshold"),
)
# the two readings of Eq. 17 (docs/physics.md#two-readings-of-zeta): which erosion variant
# each one uses; large-scale and uniform have zeta = 0, so both readings share them
READINGS = {"rule": ("zeta in Eq. 17 (as derived)", "erosion"),
            "zeta_free": ("zeta-free threshold (zeta sizes the fragments only)",
                          "erosion_zeta0")}


@dataclass(frozen=True)
class Point:
    """One parameter point of one variant; `key` is its scene's hash without [meanfield]."""

    variant: Variant
    scene: Scene
    groups: tuple            # ((group, value), ...) in which it appears
    key: str


@dataclass(frozen=True)
class RowSpec:
    """One row to compute: a particle realization or a mean-field solve of a point."""

    point: Point
    model: str               # "particle" | "meanfield"
    seed: int | None
    closure: str
    scene: Scene             # the scene run (mean field: with its closure)
    key: str
    checkpoint: str = ""

    def label(self) -> str:
        g = self.point.groups[0]
        where = "base point" if g[0] == "base" else f"{g[0]} = {g[1]:g}"
        what = (f"seed {self.seed}" if self.model == "particle"
                else f"mean field {self.closure}")
        return f"{self.point.variant.name}, {where}, {what}"

    def static(self) -> dict:
        """The row's columns that do not depend on the result."""
        s = self.scene
        g = s.aggregates
        zt = g.zeta_threshold
        return {"key": self.key, "point": self.point.key,
                "scene_hash": s.content_hash(without=("meanfield",) if self.model ==
                                             "particle" else ()),
                "model": self.model, "closure": self.closure,
                "variant": self.point.variant.name, "rule": g.rule,
                "zeta_threshold": zt if isinstance(zt, str) else repr(float(zt)),
                "zeta_break": g.zeta_break, "gamma": g.gamma, "N0": s.particles.N0,
                "df": g.df, "dt": s.run.dt, "W1": s.particles.W1, "t_end": s.run.t_end,
                "seed": self.seed}


@dataclass(frozen=True)
class Study:
    """Base scene, groups of parameter values, variants, seeds and mean-field closures."""

    name: str
    base: Scene
    groups: tuple            # ((group, dotted parameter or None, values), ...) in work order
    seeds: tuple = (0, 1, 2, 3, 4)
    closures: tuple = CLOSURES
    variants: tuple = VARIANTS
    folder: Path = FOLDER
    checkpoints: Path = CHECKPOINTS
    t_end: tuple = ()        # ((group, value, t_end), ...): points that run longer than the base
    only_variants: tuple = ()  # ((group, value, (variant names)), ...): points of a few

    def parameter(self, group: str) -> str | None:
        return next(p for g, p, _ in self.groups if g == group)

    def points(self) -> list[Point]:
        """Every point, each once, in the order of the groups (then the variants)."""
        seen: dict[str, Point] = {}
        order = []
        longer = {(g, v): t for g, v, t in self.t_end}
        few = {(g, v): names for g, v, names in self.only_variants}
        for group, param, values in self.groups:
            for value in values:
                for var in self.variants:
                    if (group, value) in few and var.name not in few[(group, value)]:
                        continue
                    changes = {"aggregates.rule": var.rule,
                               "aggregates.zeta_threshold": var.zeta_threshold,
                               "name": f"{self.base.name}_{var.name}_{group}"
                                       + ("" if param is None else f"_{value:g}")}
                    if param is not None:
                        changes[param] = value
                    if (group, value) in longer:
                        changes["run.t_end"] = longer[(group, value)]
                    scene = self.base.updated(changes)
                    key = scene.content_hash(without=("meanfield",))
                    if key in seen:
                        p = seen[key]
                        seen[key] = replace(p, groups=p.groups + ((group, value),))
                    else:
                        seen[key] = Point(var, scene, ((group, value),), key)
                        order.append(key)
        return [seen[k] for k in order]

    def rows(self, *, only: tuple = (), models: tuple = ("meanfield", "particle")
             ) -> list[RowSpec]:
        """Every row in work order: the mean-field solves first (cheap), group by group,
        then the particle runs seed by seed over every group's points, so that each sweep's
        picture fills in evenly and every sweep has a realization before any has five."""
        points = self.points()
        out, chosen = [], []
        for group, _, _ in self.groups:
            if only and group not in only:
                continue
            first = [p for p in points if p.groups[0][0] == group]
            if only:   # an explicitly asked group includes its points listed earlier
                first = [p for p in points if any(g == group for g, _ in p.groups)]
            chosen += first
            if "meanfield" in models:
                out += [self.meanfield_row(p, c) for p in first for c in self.closures]
        if "particle" in models:
            out += [self.particle_row(p, s) for s in self.seeds for p in chosen]
        return list({r.key: r for r in out}.values())

    def particle_row(self, p: Point, seed: int) -> RowSpec:
        """Realization `seed` of point p, keyed as `compare run` keys it
        (`compare.base.keys.particle_name`), so the two find each other's realizations."""
        return RowSpec(p, "particle", seed, "", p.scene, keys.particle_name(p.scene, seed),
                       str(Path(self.checkpoints) / self.name
                           / keys.checkpoint_name(p.scene, seed)))

    def meanfield_row(self, p: Point, closure: str) -> RowSpec:
        scene = p.scene.updated({"meanfield.closure": closure})
        return RowSpec(p, "meanfield", None, closure, scene,
                       f"meanfield_{closure}_{scene.content_hash()}")


def full_study() -> Study:
    """The study of issue 11 at the paper's scale."""
    base = load_scene("paper").updated({
        "aggregates.gamma": 8.0, "particles.N0": 100_000, "aggregates.df": 2.0,
        "run.dt": 0.01, "particles.W1": 0.1, "run.t_end": 500.0, "meanfield.kernel": "ghost"})
    groups = (("base", None, (None,)),
              ("gamma", "aggregates.gamma", (4.0, 6.0, 8.0, 10.0, 12.0)),
              ("df", "aggregates.df", (1.5, 1.7, 1.9, 2.0, 2.1, 2.3)),
              ("N0", "particles.N0", (25_000, 50_000, 100_000, 200_000)),
              ("dt", "run.dt", (0.01, 0.005, 0.0025, 0.00125)),
              ("W1", "particles.W1", (0.1, 0.052)))
    # Where aggregation is slower, 500 tau_f (about 3 tau_inf at the base point) does not
    # reach the steady state. Settling drives the collisions, so their rate scales as
    # N0 * W1 and tau_inf as 1 / (N0 W1): the first realizations at 500 tau_f relaxed with
    # tau_inf 330 at N0 = 5e4 and 310 at W1 = 0.052 (base 164) and had not left the dense
    # phase at N0 = 2.5e4. Those points run 500 tau_f * (1e5 / N0) (0.1 / W1), rounded up
    # to 1000 at W1 = 0.052; df = 1.5 was still drifting (+10 % over the last 250 tau_f)
    # and runs 1000: the same seeds then end 1-6 % higher (4 realizations). gamma = 4, as
    # low in alpha_inf (about 3.5), had 3 of 15 realizations not steady at 500 and stays
    # there (running it to 1000 would cost about as much as the whole df sweep): expect
    # its alpha_inf a few per cent low.
    t_end = (("N0", 25_000, 2000.0), ("N0", 50_000, 1000.0), ("W1", 0.052, 1000.0),
             ("df", 1.5, 1000.0))
    # dt = 0.00125 (eight times the base's steps) for the particles' own dt -> 0 limit at
    # the base point, large-scale only: about 6 CPU-min per realization
    few = (("dt", 0.00125, ("large_scale",)),)
    return Study("full", base, groups, t_end=t_end, only_variants=few)


def tiny_study() -> Study:
    """The same study on the `tiny` scale's scenes (compare/analysis/sweep.py), for the tests: every
    code path in seconds; its numbers mean nothing."""
    from compare.analysis.sweep import get_scale

    # weak aggregates (gamma 1), so that the few tau_f see break-ups
    base = get_scale("tiny").base_scene().updated({"meanfield.kernel": "ghost",
                                                   "aggregates.gamma": 1.0})
    g = base.aggregates.gamma
    groups = (("base", None, (None,)),
              ("gamma", "aggregates.gamma", (g, 1.5 * g)),
              ("df", "aggregates.df", (2.0, 2.2)),
              ("N0", "particles.N0", (200, base.particles.N0)),
              ("dt", "run.dt", (base.run.dt, base.run.dt / 2)),
              ("W1", "particles.W1", (base.particles.W1, 0.052)))
    return Study("tiny", base, groups, seeds=(0, 1), closures=("formation",),
                 folder=OUT_ROOT / "study_tiny")


STUDIES = {"full": full_study, "tiny": tiny_study}


def get_study(name: str) -> Study:
    if name not in STUDIES:
        raise UsageError(f"study {name!r} is unknown: must be one of " + ", ".join(STUDIES))
    return STUDIES[name]()

