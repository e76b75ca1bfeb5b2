"""One realization, one key: `compare run`, `compare sweep`, the paper study and
`particle_model.run` run a particle realization through `particle_model.realization` and
name it through `compare.base.keys`, so each finds what the others computed, stops runaway
growth by the same rules and treats a checkpoint alike. Tiny scenes (the `tiny` scale of
compare/analysis/sweep.py)."""

import json
import math
import warnings

import numpy as np
import pytest

import particle_model
from compare.analysis import runner, sweep
from compare.analysis.observables import NotSteadyWarning
from compare.base import errors, keys
from compare.base.scene import Scene
from particle_model import realization
from reports import study as st
from reports.study.rekey import RekeyError, old_name, rekey


def _quiet(fn, *args, **kwargs):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NotSteadyWarning)
        return fn(*args, **kwargs)


@pytest.fixture(scope="module")
def point():
    """A point of the tiny study and its realization seed 1 (not the scene's run.seed)."""
    p = st.tiny_study().points()[1]
    assert p.scene.run.seed != 1
    return p, 1


# ---------------------------------------------------------------- one key
def test_the_studys_row_key_is_the_runners_name_of_the_realization(point, tmp_path):
    p, seed = point
    study = st.tiny_study()
    row = study.particle_row(p, seed)
    assert row.key == keys.particle_name(p.scene, seed)
    assert f"{row.key}.nc" == keys.particle_path(tmp_path, p.scene, seed).name
    assert row.checkpoint.endswith(keys.checkpoint_name(p.scene, seed))
    # the key follows what the realization depends on, not the point's own run.seed,
    # run.realizations or mean-field options
    same = p.scene.updated({"run.seed": seed, "run.realizations": 1,
                            "meanfield.closure": "renewal"})
    assert keys.particle_name(same, seed) == row.key
    assert keys.particle_name(p.scene, seed + 1) != row.key
    # and differs from the study's earlier key, which held the point's run.seed
    assert old_name(p.scene, seed) != row.key


def test_a_realization_compare_run_wrote_is_the_one_the_study_and_the_sweep_name(
        point, tmp_path):
    p, seed = point
    one = p.scene.updated({"run.seed": seed, "run.realizations": 1})
    paths = _quiet(runner.run_models, one, models="particle", out_dir=tmp_path,
                   progress=False)
    assert [q.name for q in paths] == [f"{st.tiny_study().particle_row(p, seed).key}.nc"]
    assert sweep.point_path(tmp_path, "particle", p.scene, seed) == paths[0]


# ---------------------------------------------------------------- one realization
def test_particle_model_run_and_the_runner_give_the_same_dataset(point):
    p, seed = point
    direct = particle_model.run(keys.particle_scene(p.scene, seed), seed=seed,
                                snapshot_interval=realization.snapshot_interval(p.scene))
    (through,) = _quiet(runner.run_particle, p.scene.updated({"run.seed": seed}),
                        realizations=1, progress=False)
    answer = set(through.attrs) - set(direct.attrs)     # the runner adds its answer
    assert answer and all(k.startswith(("alpha", "tau", "steady")) for k in answer)
    for k in answer:
        del through.attrs[k]
    assert direct.identical(through)
    assert direct.identical(realization.run_realization(p.scene, seed))


# a scene whose aggregates outgrow the box within seconds (tests/test_cli_run.py): at
# W1 = 0.1 most of the mass gathers into aggregates of radius L/4 before any settles L/8
RUNAWAY = """name = "runaway"
[particles]
N0 = 400
r1 = 0.08
W1 = 0.1
[aggregates]
gamma = 50.0
[run]
dt = 0.05
t_end = 80.0
window = 1.0
"""


@pytest.mark.filterwarnings("ignore:an aggregate of radius:RuntimeWarning")
def test_the_study_stops_a_runaway_by_the_runners_mass_rule():
    scene = Scene.from_toml(RUNAWAY)
    with pytest.raises(realization.RunawayGrowth) as stop:
        realization.run_realization(scene, 0)
    facts = stop.value.runaway
    assert not facts.settling and facts.share >= realization.RUNAWAY_MASS
    assert facts.threshold == pytest.approx(realization.RUNAWAY_RADIUS * scene.flow.L)
    assert isinstance(stop.value, errors.RunError)         # the command line's one line
    spec = {"model": "particle", "scene": scene.to_json(), "seed": 0, "checkpoint": ""}
    measured, summary = st.compute_row(json.dumps(spec))
    assert st.ran_away({"model": "particle", **measured})
    assert math.isnan(measured["alpha_inf"]) and np.isnan(summary["distribution"]).all()
    note = measured["note"]
    assert f"at t = {facts.time:.4g}" in note and "settles" not in note
    assert f"{facts.share:.0%} of the primaries are in aggregates of radius >=" in note
    assert float(note.split("radius ")[1].split(",")[0]) >= scene.flow.L / 4


def test_a_damaged_checkpoint_fails_the_study_row_and_is_kept(point, tmp_path):
    p, seed = point
    ckpt = tmp_path / "ckpt" / "x.ckpt"
    ckpt.parent.mkdir()
    ckpt.write_bytes(b"not a checkpoint at all")
    spec = {"model": "particle", "scene": p.scene.to_json(), "seed": seed,
            "checkpoint": str(ckpt)}
    with pytest.raises(errors.DamagedResult, match="corrupt") as err:
        st.compute_row(json.dumps(spec))
    assert f"rm '{ckpt}'" in str(err.value)
    assert ckpt.read_bytes() == b"not a checkpoint at all"


def test_a_stale_checkpoint_is_replaced_with_a_note_and_the_row_is_not_resumed(point,
                                                                               tmp_path):
    p, seed = point
    other = p.scene.updated({"aggregates.gamma": 2 * p.scene.aggregates.gamma})
    sim = particle_model.Simulation(keys.particle_scene(other, seed), seed=seed)
    sim.advance(to_step=3)
    ckpt = tmp_path / "x.ckpt"
    from particle_model import checkpoint as ck

    ck.save(sim, ckpt)
    spec = {"model": "particle", "scene": p.scene.to_json(), "seed": seed,
            "checkpoint": str(ckpt)}
    measured, _ = st.compute_row(json.dumps(spec))
    assert measured["resumed"] is False
    assert "StaleCheckpointReplaced" in measured["note"] and "another scene" in measured["note"]
    assert math.isfinite(measured["alpha_inf"])


# ---------------------------------------------------------------- the one-off renaming
def _old_folder(tmp_path, study):
    """A study folder whose particle rows carry the earlier keys, and its rewindow.csv."""
    rows = []
    for p in study.points()[:2]:
        for seed in study.seeds:
            spec = study.particle_row(p, seed)
            key = old_name(p.scene, seed)
            row = {**spec.static(), "key": key, "alpha_inf": 10.0 + seed, "alpha_inf_se": 0.5,
                   "tau_inf": 3.0, "tau_inf_se": 0.1, "steady": True, "n_aggregates": 7.0,
                   "wall_s": 1.25, "resumed": False, "version": "v", "finished": "f",
                   "note": "a, b"}
            edges = st.study_edges(p.scene)
            summary = {"edges": edges, "distribution": np.arange(edges.size - 1.0),
                       "fragments": np.array([2, 3]), "fragment_events": np.array([4, 1]),
                       "time": np.linspace(0, 1, 5), "mean_size": np.linspace(1, 2, 5),
                       "scene": p.scene.to_json()}
            rows.append((row, summary))
    mf = study.meanfield_row(study.points()[0], study.closures[0])
    rows.append(({**rows[0][0], **mf.static(), "key": mf.key}, rows[0][1]))
    st.Store(tmp_path).add(rows)
    (tmp_path / "rewindow.csv").write_text(
        "key,point,alpha_before\n" + "".join(f"{r['key']},{r['point']},1.5\n"
                                             for r, _ in rows[:3]))
    return rows


def test_rekey_renames_the_particle_rows_to_the_studys_keys_and_keeps_every_value(tmp_path):
    study = st.tiny_study()
    before = _old_folder(tmp_path, study)
    store = st.Store(tmp_path)
    renamed = rekey(tmp_path)
    rows, sums = store.rows(), store.summaries()
    assert len(renamed) == len(before) - 1 == len(rows) - 1
    planned = {r.key for r in study.rows() if r.model == "particle"}
    assert set(renamed.values()) <= planned and set(renamed.values()) <= set(rows)
    for row, summary in before:
        key = renamed.get(row["key"], row["key"])
        assert rows[key] == {**row, "key": key}
        for name, value in summary.items():
            assert np.array_equal(sums[key][name], value)
    text = (tmp_path / "rewindow.csv").read_text()
    assert all(f"{renamed[r['key']]}," in text for r, _ in before[:3])
    assert not any(old in text for old in renamed)
    # a second run changes nothing
    csv_before = store.csv.read_bytes()
    assert rekey(tmp_path) == {} and store.csv.read_bytes() == csv_before


def test_rekey_refuses_a_row_it_cannot_map_and_changes_nothing(tmp_path):
    study = st.tiny_study()
    rows = _old_folder(tmp_path, study)
    row, summary = rows[0]
    st.Store(tmp_path).add([({**row, "key": "particle_0123456789abcdef_seed0"}, summary)])
    files = {p.name: p.read_bytes() for p in tmp_path.iterdir() if p.is_file()}
    with pytest.raises(RekeyError, match="particle_0123456789abcdef_seed0"):
        rekey(tmp_path)
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir() if p.is_file()} == files
