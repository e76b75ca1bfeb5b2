"""The one parameter schema shared by both models: a frozen, validated `Scene`.

Everything is dimensionless (docs/physics.md#units-and-parameters): lengths in l_f, times in the
flow correlation time tau_f. A scene is a tree of frozen dataclasses; every field declares its
type and allowed range, and bad input raises `SceneError` naming the field, the value and
what is allowed. Nothing is coerced silently (an integer is accepted where a float is
expected, since that loses nothing; nothing else is).

    >>> scene = load_scene("quick")
    >>> scene.updated({"aggregates.gamma": 9.0}).aggregates.gamma
    9.0
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

from compare.base.field_rules import SceneError, Section, spec

__all__ = [
    "SceneError",
    "Particles",
    "Aggregates",
    "Flow",
    "Run",
    "MeanField",
    "Scene",
    "load_scene",
    "scene_names",
    "RULES",
    "KERNELS",
    "CLOSURES",
    "GRIDS",
    "SCENES_DIR",
]

# the named scenes ship beside the floor, in compare/scenes/
SCENES_DIR = Path(__file__).parent.parent / "scenes"

# the choice lists of the schema, owned here and imported by the models and the command line
RULES = ("large_scale", "erosion", "uniform")
DEFAULT_ZETA = {"large_scale": 0.0, "erosion": 0.6, "uniform": 0.0}  # aggregates.zeta unset
PREFACTORS = ("volume", "printed")
KERNELS = ("shear", "settling", "additive", "quadrature", "ghost", "measured")
CLOSURES = ("none", "formation", "renewal", "crossing", "formation_renewal", "formation_crossing",
            "first_passage", "measured")
THEORETICAL_CLOSURES = tuple(c for c in CLOSURES if c not in ("none", "measured"))
GRIDS = ("discrete", "sectional")
SWEEPING = ("passage", "integral", "off")
SOLVERS = ("auto", "ndf", "kvaerno5", "kencarp4")


# a scene's name names its output folder (<out>/<name>) and its files: one word
NAME_PATTERN = r"[A-Za-z0-9][A-Za-z0-9_.+-]{0,99}"
NAME_RULE = ("a file-name-safe word of at most 100 characters: letters, digits and _ . + -, "
             "starting with a letter or digit, without '..' or a path separator (it names "
             "the output folder <out>/<name>)")


@dataclass(frozen=True)
class Particles(Section):
    """Primary particles (paper Sec. 2.6)."""

    _name = "particles"
    N0: int = spec(100_000, kind="int", lo=1, doc="number of primary particles")
    r1: float = spec(0.004, kind="float", lo=0.0, lo_open=True, doc="primary radius / l_f")
    St1: float = spec(1e-5, kind="float", lo=0.0, doc="Stokes number of a primary")
    W1: float = spec(0.1, kind="float", lo=0.0, doc="settling velocity of a primary")
    density_ratio: float = spec(0.4, kind="float", lo=0.0, hi=1.0, hi_open=True,
                                doc="rhoF / rho1")
    a0: int = spec(1, kind="int", lo=1, doc="initial size of every aggregate (primaries: 1)")

    def _check_relations(self):
        if self.a0 > self.N0:
            raise SceneError(f"particles.a0 = {self.a0} exceeds particles.N0 = {self.N0}: "
                             f"the initial aggregates hold a0 of the N0 primaries each")
        if self.N0 % self.a0:
            raise SceneError(f"particles.a0 = {self.a0} does not divide particles.N0 = "
                             f"{self.N0}: must be a divisor of N0")


@dataclass(frozen=True)
class Aggregates(Section):
    """Fractal structure and break-up (Eqs. 7, 10-12, 17, 19)."""

    _name = "aggregates"
    df: float = spec(2.0, kind="float", lo=1.0, hi=3.0, lo_open=True, hi_open=True,
                     doc="fractal dimension")
    gamma: float = spec(8.0, kind="float", lo=0.0, lo_open=True, doc="aggregate strength")
    rule: str = spec("large_scale", kind="str", choices=RULES, doc="fragmentation rule")
    zeta: float | None = spec(None, kind="float", lo=0.0, hi=1.0, hi_open=True,
                              optional=True,
                              doc="fracture distance / r_a (unset: 0, or 0.6 for erosion)")
    sigma_F: float = spec(0.2, kind="float", lo=0.0, lo_open=True,
                          doc="spread of the Eq. 19 fragment fraction")
    eq19_prefactor: str = spec("volume", kind="str", choices=PREFACTORS,
                               doc="Eq. 19 prefactor: volume = 3/4 (correct), printed = 4/3")
    zeta_threshold: str | float = spec(
        "rule", kind="float", lo=0.0, hi=1.0, hi_open=True, words=("rule",),
        doc="zeta in the break-up threshold Eq. 17 (S_crit, m*(S)): rule = the rule's zeta "
            "(above), a number = that zeta for every rule (0: the zeta-free threshold); "
            "the fragment sizes (Eq. 19) keep the rule's zeta")

    @property
    def zeta_value(self) -> float:
        """zeta with its rule default filled in (docs/physics.md#units-and-parameters)."""
        if self.zeta is not None:
            return self.zeta
        return DEFAULT_ZETA[self.rule]

    @property
    def zeta_break(self) -> float:
        """zeta used in the break condition Eq. 17 and in m*(S)
        (docs/physics.md#two-readings-of-zeta).

        zeta_threshold = "rule": the rule's own zeta (`zeta_value`: 0 for large-scale and
        uniform, 0.6 for erosion, unless zeta is set); a number: that zeta, whatever the
        rule. The fragment sizes (Eq. 19) always use `zeta_value`."""
        if self.zeta_threshold == "rule":
            return self.zeta_value
        return float(self.zeta_threshold)


@dataclass(frozen=True)
class Flow(Section):
    """Synthetic Gaussian random flow (Eqs. 20-22)."""

    _name = "flow"
    L: float = spec(4.0, kind="float", lo=0.0, lo_open=True, doc="period of the cube / l_f")
    tau_f: float = spec(1.0, kind="float", lo=0.0, lo_open=True, doc="OU correlation time")
    mean_shear: float = spec(1.0, kind="float", lo=0.0, lo_open=True, doc="<S> * tau_f")
    beta: float = spec(5.2, kind="float", lo=0.0, lo_open=True, doc="Kraichnan spectrum")
    kmax2: int = spec(3, kind="int", lo=1, hi=400, doc="largest |k|^2 of the mode set")


@dataclass(frozen=True)
class Run(Section):
    """Time stepping, output and process switches."""

    _name = "run"
    dt: float = spec(0.01, kind="float", lo=0.0, lo_open=True, doc="time step / tau_f")
    t_end: float = spec(500.0, kind="float", lo=0.0, lo_open=True, doc="run length / tau_f")
    seed: int = spec(0, kind="int", lo=0, doc="seed of the first flow realization")
    realizations: int = spec(5, kind="int", lo=1, doc="flow realizations (seeds)")
    target_error: float = spec(0.0, kind="float", lo=0.0, hi=1.0, lo_open=False,
                               doc="stop adding realizations once the standard error of "
                                   "alpha_inf over them is at most this fraction of it "
                                   "(at least 3; 0: run all)")
    window: float = spec(5.0, kind="float", lo=0.0, doc="running-mean window / tau_f")
    output_interval: float = spec(0.1, kind="float", lo=0.0, lo_open=True,
                                  doc="spacing of the output time grid / tau_f")
    aggregation: bool = spec(True, kind="bool", doc="aggregation on contact")
    fragmentation: bool = spec(True, kind="bool", doc="shear break-up")

    def _check_relations(self):
        if self.dt > self.t_end:
            raise SceneError(f"run.dt = {self.dt!r} is out of range: must not exceed "
                             f"run.t_end = {self.t_end!r}")


@dataclass(frozen=True)
class MeanField(Section):
    """Smoluchowski model options (docs/meanfield.md, docs/numerics.md#size-grids).

    Like every section's, the defaults are the paper scene's (compare/scenes/paper.toml;
    tests/test_scene.py holds them equal)."""

    _name = "meanfield"
    kernel: str = spec("ghost", kind="str", choices=KERNELS, doc="aggregation kernel")
    closure: str = spec("formation_crossing", kind="str", choices=CLOSURES,
                        doc="fragmentation closure: formation (F1), renewal (F2), "
                            "crossing (F3), first_passage (F4: size x shear balance, "
                            "break-up at first passage), measured, none")
    grid: str = spec("sectional", kind="str", choices=GRIDS, doc="size grid")
    max_size: int | str = spec("auto", kind="int", lo=2, hi=10**8, words=("auto",),
                               doc="largest size on the grid (auto: sized from the shear "
                                   "law and extended while mass reaches its end)")
    grid_ratio: float = spec(1.1, kind="float", lo=1.0, hi=2.0, lo_open=True,
                             doc="sectional grid: ratio of neighbouring pivots")
    discrete_below: int = spec(32, kind="int", lo=1, doc="sectional grid: sizes kept exact")
    renewal_time: float | None = spec(None, kind="float", lo=0.0, lo_open=True,
                                      optional=True,
                                      doc="F2 decorrelation time of S (unset: from the flow)")
    shear_cells: int = spec(48, kind="int", lo=8, hi=1024,
                            doc="first_passage: cells of the shear rate S per size")
    sweeping: str = spec("passage", kind="str", choices=SWEEPING,
                         doc="first_passage: how much faster a settling aggregate's S "
                             "passes its barrier (passage: the flow's Monte Carlo; "
                             "integral: the strain's integral time; off)")
    solver: str = spec("auto", kind="str", choices=SOLVERS, doc="time integrator")
    rtol: float = spec(1e-8, kind="float", lo=0.0, hi=1.0, lo_open=True, doc="relative tol")
    atol: float = spec(1e-14, kind="float", lo=0.0, lo_open=True, doc="absolute tolerance")
    collision_efficiency: float = spec(
        1.0, kind="float", lo=0.0, lo_open=True,
        doc="mean field only: fraction of the kernel's collisions that merge (multiplies "
            "the aggregation kernel; 1: every contact merges, as in the particle model)")
    breakup_rate_factor: float = spec(
        1.0, kind="float", lo=0.0, lo_open=True,
        doc="mean field only: multiplies the break-up rate of existing aggregates (closures "
            "F2, F3, measured; not the break-up at formation, F1)")


# mean-field correction factors a calibration moves (compare.analysis.calibrate): at these neutral
# values the model is the uncorrected one, and the scene hash leaves them out, so results
# cached before they existed keep their hash
NEUTRAL_MEANFIELD = {"collision_efficiency": 1.0, "breakup_rate_factor": 1.0}
# the mean-field factors a calibration fits (neutral: 1)
CALIBRATED = tuple(f"meanfield.{k}" for k in NEUTRAL_MEANFIELD)

SECTIONS = {"particles": Particles, "aggregates": Aggregates, "flow": Flow, "run": Run,
             "meanfield": MeanField}


@dataclass(frozen=True)
class Scene:
    """A complete parameter point; both models take one of these and nothing else."""

    name: str = "custom"
    particles: Particles = field(default_factory=Particles)
    aggregates: Aggregates = field(default_factory=Aggregates)
    flow: Flow = field(default_factory=Flow)
    run: Run = field(default_factory=Run)
    meanfield: MeanField = field(default_factory=MeanField)

    def __post_init__(self):
        if not isinstance(self.name, str) or not self.name:
            raise SceneError(f"name = {self.name!r} has the wrong type: must be a non-empty "
                             f"string")
        if not re.fullmatch(NAME_PATTERN, self.name) or ".." in self.name:
            raise SceneError(f"name = {self.name!r} is not allowed: must be {NAME_RULE}")
        for key, cls in SECTIONS.items():
            if not isinstance(getattr(self, key), cls):
                raise SceneError(f"[{key}] must be a {cls.__name__}, not "
                                 f"{type(getattr(self, key)).__name__}")
        _check_scene_relations(self)

    # -- conversions -------------------------------------------------------------------
    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> "Scene":
        if not isinstance(data, Mapping):
            raise SceneError(f"a scene must be a table of sections, not {type(data).__name__}")
        allowed = ["name", *SECTIONS]
        unknown = sorted(set(data) - set(allowed))
        if unknown:
            raise SceneError(f"{unknown[0]} is an unknown key: a scene allows "
                             + ", ".join(allowed))
        kwargs = {key: sec.from_dict(data.get(key, {})) for key, sec in SECTIONS.items()}
        return cls(name=data.get("name", "custom"), **kwargs)

    def to_dict(self) -> dict:
        out: dict[str, Any] = {"name": self.name}
        for key in SECTIONS:
            out[key] = getattr(self, key).to_dict()
        return out

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), sort_keys=True, separators=(",", ":"))

    @classmethod
    def from_json(cls, text: str) -> "Scene":
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise SceneError(f"scene JSON is corrupt: {exc}") from None
        return cls.from_dict(data)

    def to_toml(self) -> str:
        lines = [f"name = {toml_value(self.name)}", ""]
        for key in SECTIONS:
            lines.append(f"[{key}]")
            for name, value in getattr(self, key).to_dict().items():
                if value is not None:  # TOML has no null: an unset optional is omitted
                    lines.append(f"{name} = {toml_value(value)}")
            lines.append("")
        return "\n".join(lines)

    @classmethod
    def from_toml(cls, text: str, *, source: str = "<string>") -> "Scene":
        if not text.strip():
            raise SceneError(f"scene file {source} is empty")
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise SceneError(f"scene file {source} is not valid TOML: {exc}") from None
        return cls.from_dict(data)

    def save(self, path: str | Path) -> Path:
        """Write the scene as TOML, atomically."""
        from compare.base.io import write_text
        return write_text(path, self.to_toml())

    # -- derived -----------------------------------------------------------------------
    def updated(self, changes: Mapping[str, Any]) -> "Scene":
        """A new scene with dotted-path changes, e.g. {"aggregates.gamma": 9.0}."""
        data = self.to_dict()
        for dotted, value in changes.items():
            if dotted == "name":
                data["name"] = value
                continue
            section, _, key = dotted.partition(".")
            if section not in SECTIONS or not key:
                raise SceneError(f"{dotted} is an unknown key: write section.field with a "
                                 f"section among " + ", ".join(SECTIONS))
            if key not in data[section]:
                names = ", ".join(data[section])
                raise SceneError(f"{dotted} is an unknown key: [{section}] allows {names}")
            data[section][key] = value
        return Scene.from_dict(data)

    def content_hash(self, *, without: tuple[str, ...] = ()) -> str:
        """Stable hash of the physics and numerics (the name is not part of it).

        `without` leaves out whole sections a result does not depend on (a particle run does
        not depend on [meanfield]), so such results are shared between scenes."""
        data = self.to_dict()
        data.pop("name")
        # how many seeds run changes no single run's result: per-seed results are shared
        data["run"].pop("target_error", None)
        # added after results were cached: left out at its default (the behaviour from
        # before it existed), so those results keep their hash
        if data["aggregates"].get("zeta_threshold") == "rule":
            data["aggregates"].pop("zeta_threshold")
        for key in NEUTRAL_MEANFIELD:
            if data["meanfield"].get(key) == NEUTRAL_MEANFIELD[key]:
                data["meanfield"].pop(key)
        # used by the first_passage closure only: the other closures keep their hash
        if data["meanfield"].get("closure") != "first_passage":
            data["meanfield"].pop("shear_cells", None)
            data["meanfield"].pop("sweeping", None)
        for section in without:
            data.pop(section)
        text = json.dumps(data, sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    def describe(self) -> str:
        """A readable multi-line summary of every field."""
        lines = [f"scene {self.name!r} (hash {self.content_hash()})"]
        for key in SECTIONS:
            section = getattr(self, key)
            lines.append(f"  [{key}]")
            for f in dataclasses.fields(section):
                value = getattr(section, f.name)
                lines.append(f"    {f.name:<16} = {value!r:<14} # {f.metadata['doc']}")
        agg = self.aggregates
        lines.append(f"  zeta used: {agg.zeta_value} in the fragment sizes (Eq. 19), "
                     f"{agg.zeta_break} in the break-up threshold (Eq. 17)")
        return "\n".join(lines)


# -- relations between fields of different sections ----------------------------------
# the densest packing of equal spheres: N0 primaries of radius r1 cannot fill more of the box
DENSEST_PACKING = math.pi / (3 * math.sqrt(2))
MODELS = ("particle", "smoluchowski")


def _check_scene_relations(scene: "Scene") -> None:
    """Combinations of fields no model can run, refused with one line naming the fields."""
    p, L = scene.particles, scene.flow.L
    if p.r1 >= L / 4:
        raise SceneError(f"particles.r1 = {p.r1!r} is at least flow.L / 4 = {L / 4:g}: a "
                         f"primary must be much smaller than the periodic box (lower "
                         f"particles.r1 or enlarge flow.L)")
    fill = p.N0 * (4.0 / 3.0) * math.pi * p.r1 ** 3 / L ** 3
    if fill > DENSEST_PACKING:
        raise SceneError(f"particles.N0 = {p.N0} primaries of particles.r1 = {p.r1!r} would "
                         f"fill {fill:.3g} of the box flow.L^3 = {L ** 3:g}, more than the "
                         f"densest packing of spheres ({DENSEST_PACKING:.2f}): lower "
                         f"particles.N0 or particles.r1, or enlarge flow.L")


def _whole_steps(length: float, dt: float) -> bool:
    """length is a whole number (>= 1) of steps dt (the particle engine's own test)."""
    k = int(round(length / dt))
    return k >= 1 and abs(k * dt - length) <= 1e-9 * max(length, dt)


def check_runnable(scene: "Scene", models=MODELS) -> None:
    """Refuse, before anything runs, a scene whose fields cannot work together in the given
    models ("particle", "smoluchowski"): one line naming the fields. (Kept apart from the
    schema's own checks because the library also builds scenes for one model only, e.g. a
    mean-field solve stopped at an arbitrary t_end.) The answer depends on the scene alone,
    never on the machine: whether a run fits this machine's memory is the runner's warning
    (`compare.base.memory.warn_if_short_of_memory`)."""
    models = (models,) if isinstance(models, str) else tuple(models)
    unknown = sorted(set(models) - set(MODELS))
    if unknown:
        raise SceneError(f"model {unknown[0]!r} is unknown: must be one of "
                         + ", ".join(MODELS))
    r, mf = scene.run, scene.meanfield
    if r.output_interval > r.t_end:
        raise SceneError(f"run.output_interval = {r.output_interval!r} exceeds run.t_end = "
                         f"{r.t_end!r}: the results would hold no time series")
    if r.window > r.t_end:
        raise SceneError(f"run.window = {r.window!r} is longer than run.t_end = {r.t_end!r}: "
                         f"the running mean of Eq. 24 and the steady window of alpha_inf "
                         f"need run.window <= run.t_end")
    if "particle" in models:
        if not _whole_steps(r.t_end, r.dt):
            k = max(1, int(r.t_end // r.dt))
            raise SceneError(f"run.t_end = {r.t_end!r} is not a whole number of steps "
                             f"run.dt = {r.dt!r}: the particle model needs a multiple, "
                             f"e.g. run.t_end = {k * r.dt:.12g} or {(k + 1) * r.dt:.12g}")
        if not _whole_steps(r.output_interval, r.dt):
            raise SceneError(f"run.output_interval = {r.output_interval!r} is not a whole "
                             f"number of steps run.dt = {r.dt!r}: the particle model records "
                             f"at step boundaries (use a multiple of run.dt)")
    if "smoluchowski" in models:
        for name in ("kernel", "closure"):
            if getattr(mf, name) == "measured":
                raise SceneError(
                    f"meanfield.{name} = 'measured' is measured from particle runs "
                    f"(compare.analysis.measured_meanfield), not given by a scene: choose "
                    f"another meanfield.{name} to run the mean field")
        if mf.max_size != "auto" and scene.particles.a0 > mf.max_size:
            raise SceneError(f"particles.a0 = {scene.particles.a0} exceeds meanfield.max_size "
                             f"= {mf.max_size}: the initial aggregates must lie on the "
                             f"mean-field grid")


def toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        text = repr(value)
        if "e" in text and "." not in text.split("e")[0]:
            mantissa, exp = text.split("e")
            text = f"{mantissa}.0e{exp}"
        return text
    if isinstance(value, str):
        return json.dumps(value)
    raise SceneError(f"cannot write {value!r} to TOML")


def scene_names() -> list[str]:
    """Names of the scenes that ship in compare/scenes/."""
    return sorted(p.stem for p in SCENES_DIR.glob("*.toml"))


def load_scene(name_or_path: str | Path) -> Scene:
    """Load a named scene (compare/scenes/NAME.toml) or a TOML file by path."""
    text_name = str(name_or_path)
    path = Path(text_name)
    allowed = "must be a path to a .toml file or one of " + ", ".join(scene_names())
    if path.suffix != ".toml" and not path.is_file():
        # a named scene, even where a folder of that name is here (its output folder)
        candidate = SCENES_DIR / f"{text_name}.toml"
        if "/" not in text_name and "\\" not in text_name and candidate.is_file():
            path = candidate
        elif not path.is_dir():
            raise SceneError(f"scene {text_name!r} is unknown: {allowed}")
    if path.is_dir():
        raise SceneError(f"scene {text_name} is a directory, not a scene file: {allowed}")
    if not path.is_file():
        raise SceneError(f"scene file {text_name} does not exist")
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise SceneError(f"scene file {text_name} cannot be read: {exc}") from None
    return Scene.from_toml(text, source=str(path))
