"""What the two studies of error against run time share (`particle_accuracy`,
`smoluchowski_accuracy`): a setting, the Pareto front of the settings (and its line in a
figure), the cheapest setting within a target, the steady distribution on radius bins
(which both compare by `compare.analysis.agreement.total_variation`), the JSON file a study is saved
in, and the options of their command lines. The thread settings a page states are
`compare.base.threads.thread_settings`.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, is_dataclass
from pathlib import Path

import numpy as np

from compare.analysis import observables as ob
from compare.analysis.places import OUT_ROOT
from compare.base.io import write_text
from compare.base.options import Parser, add_fast, add_out
from compare.base.scene import Scene

OUT = OUT_ROOT / "benchmarks"
TARGETS = (0.01, 0.05)      # relative errors the cheapest settings are sought for
WHATS = ("alpha", "tau", "distribution", "all")     # the errors: alpha_inf, tau_inf, TV, all


@dataclass(frozen=True)
class Setting:
    """One setting of a study: its name, the knob it turns and the scene changes it makes."""
    name: str
    knob: str
    changes: dict

    def scene(self, base: Scene) -> Scene:
        return base.updated(self.changes)


# ----------------------------------------------------------------------- cost against error
def pareto(points, error, cost) -> list:
    """The points not dominated in (cost, error), cheapest first: each is cheaper than every
    point with a smaller error. A point whose error is not finite is left out."""
    good = sorted((p for p in points if math.isfinite(error(p))),
                  key=lambda p: (cost(p), error(p)))
    front, best = [], math.inf
    for p in good:
        if error(p) < best:
            front.append(p)
            best = error(p)
    return front


def cheapest(points, error, X, cost):
    """The cheapest point whose error is at most X, or None (a NaN error is never within)."""
    return min((p for p in points if error(p) <= X), key=cost, default=None)


def draw_front(ax, points, error, cost, floor: float) -> None:
    """The Pareto front of `points` on the axes `ax`: a step line out to the costliest
    point, errors below `floor` drawn at it."""
    front = pareto(points, error, cost)
    if front:
        xs = [cost(p) for p in front] + [max(cost(p) for p in points)]
        ys = [max(error(p), floor) for p in front]
        ax.step(xs, ys + ys[-1:], where="post", color="k", lw=1, label="Pareto front")


def save_figure(fig, path: Path) -> Path:
    """Lay out `fig`, write it to `path` (PNG, 110 dpi) and close it; returns the path."""
    import matplotlib.pyplot as plt

    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


# ---------------------------------------------------------------------- the distribution
def radius_bins(scene: Scene, size_max: int) -> np.ndarray:
    """The radius bin edges both models' distributions are summed into, up to size_max."""
    return ob.radius_bins(scene.particles.r1, scene.aggregates.df, size_max)


def by_radius(counts, scene: Scene, edges, sizes=None) -> np.ndarray:
    """A steady distribution per size (at `sizes`: default 1, 2, ...; sectional pivots carry
    their sections) summed into the radius bins `edges`, normalised."""
    _, d = ob.distribution_by_radius(counts, scene.particles.r1, scene.aggregates.df, edges,
                                     sizes=sizes)
    return d / d.sum()


# -------------------------------------------------------------------------------- storage
def _jsonable(obj):
    if is_dataclass(obj) and not isinstance(obj, type):
        return asdict(obj)
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    return float(obj)


def plain(obj):
    """`obj` as it reads back from JSON: dataclasses as dicts, tuples and numpy arrays as
    lists, numpy numbers as Python's."""
    return json.loads(json.dumps(obj, default=_jsonable))


def save(path: Path, scene: Scene, plan, **parts) -> dict:
    """Write a study to `path` as JSON, atomically: its scene, its plan (a dataclass or
    anything JSON takes) and `parts` (its raw results and what else it keeps; numpy arrays
    become lists). Returns what it wrote."""
    study = dict(scene=scene.to_json(), plan=plain(plan), **parts)
    write_text(path, json.dumps(study, default=_jsonable))
    return study


def load(path: Path) -> dict:
    """The study `save` wrote to `path`; {} where there is no file."""
    path = Path(path)
    return json.loads(path.read_text()) if path.exists() else {}


def same_study(stored: dict, scene: Scene, plan) -> bool:
    """Whether `stored` is the study of `scene` and `plan`. Scenes are compared as scenes (a
    file saved before a field was added reads it with its default); an unreadable scene is
    another study."""
    try:
        same_scene = Scene.from_json(stored["scene"]) == scene
    except Exception:
        return False
    return same_scene and stored.get("plan") == plain(plan)


def reusable(stored: dict, scene: Scene, plan) -> bool:
    """Whether `stored` is the complete study of `scene` and `plan`."""
    return bool(stored.get("complete")) and same_study(stored, scene, plan)


def reused(path: Path, scene: Scene, plan) -> dict:
    """The complete study of `scene` and `plan` saved in `path`; ValueError where the file
    holds none."""
    stored = load(path)
    if not reusable(stored, scene, plan):
        raise ValueError(f"{path} holds no complete study of this plan and scene: run "
                         f"without --reuse")
    return stored


# -------------------------------------------------------------------------------- options
def options(module: str, doc: str, *, fast: str, reuse: str) -> Parser:
    """The command line both studies take (`compare.base.options`): --fast (its help `fast`),
    --out and --reuse (its help `reuse`); each study adds its own. `module` is the program
    (`python -m module`), described by the first paragraph of `doc`."""
    p = Parser(prog=f"python -m {module}", description=doc.split("\n\n")[0])
    add_fast(p, fast)
    add_out(p, f"output folder (default: {OUT})")
    p.add_argument("--reuse", action="store_true", help=reuse)
    return p
