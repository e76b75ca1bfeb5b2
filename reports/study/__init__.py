"""The paper's study at the paper's own scale, kept as data: `reports/paper/`.

    python -m reports.study fill [--workers N] [--scheduler ADDR] [--limit K] [--only GROUP]
    python -m reports.study render
    python -m reports.study status
    python -m reports.study merge OTHER_FOLDER      (rows another machine computed)
    python -m reports.study rekey                   (rows keyed the earlier way renamed)
    make report                                     (fill, then render)

The study (`full_study`): scene `paper` (gamma 8, N0 1e5, df 2, dt 0.01, W1 0.1, t_end 500,
ghost kernel) for four rule/reading variants -- large-scale, uniform, erosion with its own
zeta = 0.6 in Eq. 17, and erosion with the zeta-free threshold (aggregates.zeta_threshold = 0)
-- over the groups, in the order the work is done:

    base   the base point
    gamma  4, 6, 8, 10, 12
    df     1.5, 1.7, 1.9, 2.0, 2.1, 2.3
    N0     2.5e4, 5e4, 1e5, 2e5
    dt     0.01, 0.005, 0.0025        (dt convergence at the base point)
    W1     0.1, 0.052                 (the W1 that Eq. 3 gives, a sensitivity)

with 5 particle realizations (seeds 0-4) and a mean-field solve with each of the closures
formation, formation_renewal and formation_crossing at every point. A point shared by groups
(the base point is in all of them) is computed once.

Data (both committed):
- `points.csv`: one row per particle realization or mean-field solve (`COLUMNS`); `key` names
  the row (a realization: `particle_<key>_seed<S>`, `compare.base.keys.particle_name`, the name
  `compare run` gives its file; a solve: `meanfield_<closure>_<hash>`), `point` the
  parameter point (the scene's content hash without [meanfield]), so the mean-field rows of
  a point sit beside its particle rows. Columns: the parameters of the
  scene run (`zeta_threshold` as in the scene, "rule" or a number, `zeta_break` the zeta Eq.
  17 then uses); `alpha_inf`, `tau_inf` of that one realization or solve with `alpha_inf_se`,
  `tau_inf_se` (a realization: from its block means; the mean field: 0); `steady` (false for a
  particle run: no steady window, its values from the last quarter of the run; for the mean
  field: no steady state, NaN); `n_aggregates` (steady mean per box); `wall_s` (a resumed
  particle run: since the resume, `resumed` true); `version` (package + git commit);
  `finished` (UTC); `note` (warnings, or the failure of a mean-field solve);
- `summaries.nc`: per row (dimension `row`, the key) the steady distribution on the shared
  radius bins (`compare.analysis.observables.radius_bins` up to N0), the fragments-per-event counts
  and <a>(t) as block means on about 200 times. A realization's distribution is the mean of
  its size snapshots in the steady window: every t_end / 500 (`SNAPSHOTS` of
  `particle_model.realization`, as `compare run` takes them) in rows computed since the
  study runs realizations as `compare run` does, every t_end / 20 in the rows before (their
  <a>(t), alpha_inf and tau_inf do not depend on it).

A row counts as done when it is in both files; `fill` computes the rows that are not, one
particle realization or mean-field solve per dask task, and the client (never a worker)
adds each finished row to both files at once: under a lock file, re-reading them first, each
written to a temporary file and renamed, so an interruption never leaves a half-written file
and several processes on one machine may fill at once (split the work with --only, or they
compute the same rows). A particle run is `particle_model.realization.run_realization`, as
`compare run` runs it: it checkpoints under reports/out/study/ and resumes from there when
interrupted; a stale checkpoint is replaced, a damaged one fails the row; runaway growth is
a row that says so (`rows`). Two machines' data merge by key: copy the other machine's
points.csv and summaries.nc into a folder and run `python -m reports.study merge FOLDER`
(rows already here are kept).

`render` writes `report.md` and its figures beside the data from the data alone.

The package: `definition` (variants, readings, points, the full and tiny studies), `rows`
(one row computed), `store` (the two files), `fill` (the rows not done yet), `data` (the
rows as the page reads them), `figures`, `page` (the rendered page), `rewindow`, `rekey`
(rows keyed the earlier way renamed) and `cli`
(`python -m reports.study`).
"""

from reports.study.cli import cli, main
from reports.study.data import Data
from reports.study.definition import (
    CHECKPOINTS,
    CLOSURES,
    CSV_NAME,
    FOLDER,
    GROUPS,
    LOCK_NAME,
    MEANFIELD_ERRORS,
    NC_NAME,
    PAGE_NAME,
    READINGS,
    SAMPLES,
    STUDIES,
    VARIANTS,
    Point,
    RowSpec,
    Study,
    Variant,
    full_study,
    get_study,
    tiny_study,
)
from reports.study.fill import fill, status
from reports.study.findings import findings_matrix, findings_table
from reports.study.page import render
from reports.study.rows import code_version, compute_row, downsample, ran_away, study_edges
from reports.study.store import (
    COLUMNS,
    Store,
    read_csv,
    summaries_dataset,
    summaries_from_dataset,
    write_csv,
)

__all__ = ["CHECKPOINTS", "cli", "CLOSURES", "code_version", "COLUMNS", "compute_row",
           "CSV_NAME", "Data", "downsample", "fill", "findings_matrix", "findings_table",
           "FOLDER", "full_study",
           "get_study", "GROUPS", "LOCK_NAME", "main", "MEANFIELD_ERRORS", "NC_NAME",
           "PAGE_NAME", "Point", "ran_away", "read_csv", "READINGS", "render", "RowSpec", "SAMPLES",
           "status", "Store", "STUDIES", "Study", "study_edges", "summaries_dataset",
           "summaries_from_dataset", "tiny_study", "Variant", "VARIANTS", "write_csv"]
