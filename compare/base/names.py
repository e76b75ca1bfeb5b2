"""The Dataset vocabulary of both models: names, dimensions, units and long names.

Both models build their xarray Datasets from this one table (`VOCABULARY`), so the
comparison code reads either model's file the same way and a quantity has the same name,
dimensions, `units` and `long_name` in both. A builder takes a variable's attributes from
`attrs_of(name)` (model-specific detail goes into extra attributes, such as `comment`);
`check_dataset` lists every departure of a Dataset from the table.

Counts are numbers of aggregates in one periodic box of volume L^3 (the mean-field model
multiplies its concentrations by L^3), so the two models' numbers compare directly. Sizes
are numbers of primaries (units "primaries"); counts of aggregates, events and fragments
are pure numbers (units "1"); lengths are in l_f and times in tau_f.
"""

from __future__ import annotations

from dataclasses import dataclass

# dimensions / coordinates
TIME = "time"                  # output time grid, units tau_f
SNAPSHOT_TIME = "snapshot_time"
SIZE = "size"                  # number of primaries k = 1..K (mean field: the grid's pivots)
SIZE_WIDTH = "size_width"      # (size) mean field: the sizes each pivot stands for
SIZE_I = "size_i"              # first size of a pair (kernels, tallies)
SIZE_J = "size_j"
FRAGMENTS = "fragments"        # number of fragments produced by one break-up event
REALIZATION = "realization"
FIELD = "field"                # a dotted scene field, e.g. "aggregates.gamma" (sensitivities)

# variables
N_AGGREGATES = "n_aggregates"          # (time) aggregates in the box
MEAN_SIZE = "mean_size"                # (time) <a> = N0 / N (Eq. 23)
SIZE_SNAPSHOTS = "size_snapshots"      # (snapshot_time, size) counts in the box
STEADY_DISTRIBUTION = "steady_distribution"  # (size) steady counts in the box
FRAGMENTS_PER_EVENT = "fragments_per_event"  # (fragments) number of events
COLLISIONS = "collisions"              # (size_i, size_j) collision tally, i <= j
EXPOSURE = "exposure"                  # (size) time-integrated count, aggregates * tau_f
BREAKUPS = "breakups"                  # (size) break-up events of each parent size
BREAKUP_FRAGMENTS = "breakup_fragments"  # (size_i=parent, size_j=fragment) fragment tally
# the same net of sibling re-merges, over the run and in the averaging window
# (particle_model.tallies)
NET_COLLISIONS = "net_collisions"                  # (size_i, size_j) i <= j
SIBLING_MERGES = "sibling_merges"                  # (size_i, size_j) i <= j
NET_BREAKUPS = "net_breakups"                      # (size)
NET_BREAKUP_FRAGMENTS = "net_breakup_fragments"    # (size_i=parent, size_j=fragment)
STEADY_COLLISIONS = "steady_collisions"            # (size_i, size_j) i <= j
STEADY_SIBLING_MERGES = "steady_sibling_merges"    # (size_i, size_j) i <= j
STEADY_BREAKUPS = "steady_breakups"                # (size)
STEADY_BREAKUP_FRAGMENTS = "steady_breakup_fragments"  # (size_i=parent, size_j=fragment)
CONCENTRATION = "concentration"        # (time, size) mean-field n_k per l_f^3
STEADY_CONCENTRATION = "steady_concentration"  # (size) mean-field steady n_k per l_f^3
TOTAL_MASS = "total_mass"              # (time) sum k n_k, primaries per l_f^3
TOTAL_NUMBER = "total_number"          # (time) sum n_k per l_f^3
MASS_LOST = "mass_lost"                # (time) mass that left the grid, primaries per l_f^3
ALPHA_INF = "alpha_inf"                # () steady mean size (Eq. 25)
TAU_INF = "tau_inf"                    # () relaxation time (Eq. 24)
FIELD_VALUE = "field_value"            # (field) the scene's value of each field
D_ALPHA_INF = "d_alpha_inf"            # (field) d alpha_inf / d field
D_TAU_INF = "d_tau_inf"                # (field) d tau_inf / d field
D_CONCENTRATION = "d_concentration"    # (field, size) d steady_concentration / d field

# attribute keys
ATTR_SCENE = "scene"                   # Scene.to_json()
ATTR_SCENE_HASH = "scene_hash"
ATTR_SEED = "seed"
ATTR_MODEL = "model"                   # "particle" | "smoluchowski"
ATTR_VERSION = "version"

# units
PRIMARIES = "primaries"                # a size: number of primaries
COUNT = "1"                            # a number of aggregates, events or fragments


@dataclass(frozen=True)
class Variable:
    """What a name means in either model's Dataset."""

    dims: tuple[str, ...]
    units: str
    long_name: str


VOCABULARY: dict[str, Variable] = {
    # coordinates
    TIME: Variable((TIME,), "tau_f", "time"),
    SNAPSHOT_TIME: Variable((SNAPSHOT_TIME,), "tau_f", "time of a size snapshot"),
    SIZE: Variable((SIZE,), PRIMARIES, "aggregate size (number of primaries)"),
    SIZE_WIDTH: Variable((SIZE,), PRIMARIES, "number of sizes a grid pivot stands for"),
    SIZE_I: Variable((SIZE_I,), PRIMARIES, "first size of a pair"),
    SIZE_J: Variable((SIZE_J,), PRIMARIES, "second size of a pair"),
    FRAGMENTS: Variable((FRAGMENTS,), COUNT, "number of fragments of a break-up event"),
    # both models
    N_AGGREGATES: Variable((TIME,), COUNT, "number of aggregates in the box"),
    MEAN_SIZE: Variable((TIME,), PRIMARIES, "mean aggregate size <a> = N0 / N (Eq. 23)"),
    SIZE_SNAPSHOTS: Variable((SNAPSHOT_TIME, SIZE), COUNT,
                             "aggregates of each size in the box"),
    STEADY_DISTRIBUTION: Variable((SIZE,), COUNT,
                                  "steady number of aggregates of each size in the box"),
    # particle model
    FRAGMENTS_PER_EVENT: Variable((FRAGMENTS,), COUNT,
                                  "break-up events with this many fragments"),
    COLLISIONS: Variable((SIZE_I, SIZE_J), COUNT,
                         "collisions (merges) of sizes i <= j in the box"),
    EXPOSURE: Variable((SIZE,), "tau_f",
                       "time-integrated number of aggregates of each size in the box"),
    BREAKUPS: Variable((SIZE,), COUNT, "break-up events of each parent size in the box"),
    BREAKUP_FRAGMENTS: Variable((SIZE_I, SIZE_J), COUNT,
                                "fragments of size j from break-ups of parent size i"),
    NET_COLLISIONS: Variable((SIZE_I, SIZE_J), COUNT,
                             "collisions of sizes i <= j less the sibling re-merges"),
    SIBLING_MERGES: Variable((SIZE_I, SIZE_J), COUNT,
                             "merges of two fragments of one break-up event (sizes i <= j)"),
    NET_BREAKUPS: Variable((SIZE,), COUNT,
                           "break-up events of each parent size less those undone by "
                           "sibling re-merges"),
    NET_BREAKUP_FRAGMENTS: Variable((SIZE_I, SIZE_J), COUNT,
                                    "fragments of size j from break-ups of parent size i, "
                                    "re-merged siblings counted as one fragment"),
    STEADY_COLLISIONS: Variable((SIZE_I, SIZE_J), COUNT,
                                "collisions of sizes i <= j in the averaging window, less "
                                "the sibling re-merges"),
    STEADY_SIBLING_MERGES: Variable((SIZE_I, SIZE_J), COUNT,
                                    "merges of two fragments of one break-up event (sizes "
                                    "i <= j) in the averaging window"),
    STEADY_BREAKUPS: Variable((SIZE,), COUNT,
                              "break-up events of each parent size in the averaging "
                              "window, less those undone by sibling re-merges"),
    STEADY_BREAKUP_FRAGMENTS: Variable((SIZE_I, SIZE_J), COUNT,
                                       "fragments of size j from break-ups of parent size i "
                                       "in the averaging window, re-merged siblings counted "
                                       "as one fragment"),
    # mean-field model
    CONCENTRATION: Variable((TIME, SIZE), "l_f^-3", "number concentration of each size"),
    STEADY_CONCENTRATION: Variable((SIZE,), "l_f^-3",
                                   "steady number concentration of each size"),
    TOTAL_NUMBER: Variable((TIME,), "l_f^-3", "total number concentration"),
    TOTAL_MASS: Variable((TIME,), "primaries l_f^-3", "mass concentration on the grid"),
    MASS_LOST: Variable((TIME,), "primaries l_f^-3",
                        "mass that left the grid (aggregates beyond its largest size)"),
    # mean-field sensitivities (smoluchowski_model.sensitivity); a derivative is per unit of
    # its field, whose unit `compare show` lists
    FIELD: Variable((FIELD,), "1", "dotted scene field"),
    ALPHA_INF: Variable((), PRIMARIES, "steady mean size alpha_inf (Eq. 25)"),
    TAU_INF: Variable((), "tau_f", "relaxation time tau_inf (Eq. 24)"),
    FIELD_VALUE: Variable((FIELD,), "unit of the field", "the scene's value of the field"),
    D_ALPHA_INF: Variable((FIELD,), "primaries per unit of the field",
                          "derivative of alpha_inf with respect to the field"),
    D_TAU_INF: Variable((FIELD,), "tau_f per unit of the field",
                        "derivative of tau_inf with respect to the field"),
    D_CONCENTRATION: Variable((FIELD, SIZE), "l_f^-3 per unit of the field",
                              "derivative of the steady concentration with respect to the "
                              "field"),
}


def attrs(units: str, long_name: str, **extra) -> dict:
    """Variable attributes: every variable carries `units` and `long_name`."""
    return {"units": units, "long_name": long_name, **extra}


def attrs_of(name: str, **extra) -> dict:
    """The attributes of vocabulary entry `name` (extra ones, such as `comment`, added)."""
    v = VOCABULARY[name]
    return attrs(v.units, v.long_name, **extra)


def variable(name: str, data, **extra) -> tuple:
    """(dims, data, attrs) of vocabulary entry `name`, for `xr.Dataset(...)`."""
    return VOCABULARY[name].dims, data, attrs_of(name, **extra)


def check_dataset(ds) -> list[str]:
    """Every departure of `ds` (variables and coordinates) from the vocabulary, one line
    each: a name not in it, other dimensions, units or long_name."""
    problems = []
    for name in list(ds.coords) + list(ds.data_vars):
        v = VOCABULARY.get(name)
        if v is None:
            problems.append(f"{name}: not in the vocabulary")
            continue
        var = ds[name]
        if tuple(var.dims) != v.dims:
            problems.append(f"{name}: dims {tuple(var.dims)}, vocabulary {v.dims}")
        for key in ("units", "long_name"):
            got, want = var.attrs.get(key), getattr(v, key)
            if got != want:
                problems.append(f"{name}: {key} {got!r}, vocabulary {want!r}")
    return problems
