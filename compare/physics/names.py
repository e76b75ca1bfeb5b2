"""Dimension and variable names shared by both models' xarray Datasets.

Both models return Datasets built from these names, so the comparison code can read either.
Counts are numbers of aggregates in one periodic box of volume L^3 (the mean-field model
multiplies its concentrations by L^3), so the two models' numbers compare directly.
"""

from __future__ import annotations

# dimensions / coordinates
TIME = "time"                  # output time grid, units tau_f
SNAPSHOT_TIME = "snapshot_time"
SIZE = "size"                  # number of primaries k = 1..K
SIZE_I = "size_i"              # first size of a pair (kernels, tallies)
SIZE_J = "size_j"
FRAGMENTS = "fragments"        # number of fragments produced by one break-up event
REALIZATION = "realization"

# variables
N_AGGREGATES = "n_aggregates"          # (time) aggregates in the box
MEAN_SIZE = "mean_size"                # (time) <a> = N0 / N (Eq. 23)
SIZE_SNAPSHOTS = "size_snapshots"      # (snapshot_time, size) counts in the box
STEADY_DISTRIBUTION = "steady_distribution"  # (size) time-averaged counts in the box
FRAGMENTS_PER_EVENT = "fragments_per_event"  # (fragments) number of events
COLLISIONS = "collisions"              # (size_i, size_j) collision tally, i <= j
EXPOSURE = "exposure"                  # (size) time-integrated count, aggregates * tau_f
BREAKUPS = "breakups"                  # (size) break-up events of each parent size
BREAKUP_FRAGMENTS = "breakup_fragments"  # (size_i=parent, size_j=fragment) fragment tally
CONCENTRATION = "concentration"        # (time, size) mean-field n_k per l_f^3
TOTAL_MASS = "total_mass"              # (time) sum k n_k, primaries per l_f^3
TOTAL_NUMBER = "total_number"          # (time) sum n_k per l_f^3
MASS_LOST = "mass_lost"                # (time) mass that left the grid, primaries per l_f^3

# attribute keys
ATTR_SCENE = "scene"                   # Scene.to_json()
ATTR_SCENE_HASH = "scene_hash"
ATTR_SEED = "seed"
ATTR_MODEL = "model"                   # "particle" | "smoluchowski"
ATTR_VERSION = "version"


def attrs(units: str, long_name: str, **extra) -> dict:
    """Variable attributes: every variable carries `units` and `long_name`."""
    return {"units": units, "long_name": long_name, **extra}
