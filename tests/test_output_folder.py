"""An output folder several runs share: the page commands say what they reuse and what they
compute, every folder has an index of its results (updated atomically), and a run waits for
a realization another run is computing instead of computing it again."""

import csv
import math
import shutil
import threading
import time

import pytest

from compare import cli
from compare.analysis import folder, runner
from compare.base import keys
from compare.base.scene import Scene

TINY = Scene(name="tiny_folder").updated({
    "particles.N0": 300, "particles.r1": 0.02, "aggregates.gamma": 4.0, "run.dt": 0.05,
    "run.t_end": 2.0, "run.realizations": 2, "run.output_interval": 0.1, "run.window": 1.0,
    "meanfield.max_size": 200})


def _same(a: float, b: float) -> bool:
    """Equal, or both nan (a mean field without a steady state)."""
    return a == b or (math.isnan(a) and math.isnan(b))


@pytest.fixture(scope="module")
def one_run(tmp_path_factory):
    """Seed 0 of the tiny scene, run into a folder of its own."""
    out = tmp_path_factory.mktemp("one")
    runner.run_particle(TINY, realizations=1, progress=False, out_dir=out)
    return out


def test_the_plan_says_what_is_reused_and_what_is_computed(one_run, tmp_path):
    assert runner.reuse_plan(TINY, one_run) == (
        f"reusing 1 realization from {one_run}, computing 1 realization and the mean field")
    assert runner.reuse_plan(TINY, one_run, realizations=1, models="particle") == (
        f"reusing 1 realization from {one_run}")
    assert runner.reuse_plan(TINY, tmp_path, realizations=3) == (
        "computing 3 realizations and the mean field")
    target = TINY.updated({"run.target_error": 0.1})
    assert runner.reuse_plan(target, one_run, realizations=5, models="particle") == (
        f"reusing 1 realization from {one_run}, computing up to 4 realizations")


def test_the_index_names_every_result_with_its_answer(one_run, tmp_path):
    out = tmp_path / "o"
    shutil.copytree(one_run, out)
    paths = runner.run_models(TINY, models="both", out_dir=out, realizations=2,
                              progress=False)
    rows = folder.read_index(out)
    assert [r["file"] for r in rows] == sorted(p.name for p in paths)
    assert set(rows[0]) == set(folder.INDEX_COLUMNS)
    for row in rows:
        ds = runner.read_result(out / row["file"])
        assert row["scene"] == "tiny_folder"
        for name in ("alpha_inf", "tau_inf"):
            assert _same(float(row[name]), float(ds.attrs[name])), name
        assert row["steady"] == ("true" if int(ds.attrs.get("steady", 1)) else "false")
        if row["model"] == "particle":
            seed = int(row["seed"])
            assert row["hash"] == keys.particle_key(TINY, seed)
            assert row["file"] == keys.particle_path(out, TINY, seed).name
        else:
            assert row["model"] == "smoluchowski" and row["seed"] == ""
            assert row["hash"] == TINY.content_hash()
    assert sorted(r["seed"] for r in rows) == ["", "0", "1"]
    # a result of another scene into the same folder adds its rows, keeps the others
    other = TINY.updated({"name": "other", "aggregates.gamma": 5.0})
    runner.run_models(other, models="smoluchowski", out_dir=out, progress=False)
    rows = folder.read_index(out)
    assert len(rows) == 4 and {r["scene"] for r in rows} == {"tiny_folder", "other"}
    # no temporary file or lock file left behind
    assert not [p.name for p in out.iterdir() if p.name.startswith(".")]


def test_the_index_is_replaced_whole(tmp_path):
    (tmp_path / "a.nc").write_text("")
    entry = {"scene": "s", "hash": "h", "seed": 0, "model": "particle", "file": "a.nc",
             "alpha_inf": "1.5", "tau_inf": "2.5", "steady": "true"}
    folder.update_index(tmp_path, [entry])
    folder.update_index(tmp_path, [{**entry, "alpha_inf": "3.5"}])
    with (tmp_path / folder.INDEX_NAME).open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert [r["alpha_inf"] for r in rows] == ["3.5"]     # replaced by file, not appended


def test_a_run_waits_for_the_realization_another_run_is_computing(one_run, tmp_path,
                                                                  monkeypatch, capsys):
    """Another run holds seed 0's lock and writes its file; this run must read it."""
    out = tmp_path / "shared"
    out.mkdir()
    done = keys.particle_path(one_run, TINY, 0)
    target = out / done.name
    held, release = threading.Event(), threading.Event()

    def other_run():
        with folder.held(target.with_name(f".{target.name}.lock")):
            held.set()
            release.wait(30)
            shutil.copy(done, target)

    def no_second_computation(*args, **kwargs):
        raise AssertionError("seed 0 computed a second time")

    monkeypatch.setattr(runner, "run_realization", no_second_computation)
    thread = threading.Thread(target=other_run)
    thread.start()
    assert held.wait(10)
    threading.Timer(1.0, release.set).start()
    reported = []
    t0 = time.monotonic()
    runs = runner.run_particle(TINY, realizations=1, progress=False, out_dir=out,
                               report=lambda p, computed: reported.append((p.name, computed)))
    thread.join()
    assert time.monotonic() - t0 >= 0.9               # it waited for the other run
    assert reported == [(target.name, False)] and len(runs) == 1
    assert "waiting: another run is computing particle realization seed 0" in (
        capsys.readouterr().err)


def test_a_lock_is_exclusive_and_leaves_no_file(tmp_path):
    path = tmp_path / ".x.lock"
    with folder.held(path) as mine:
        assert mine
        with folder.held(path, wait=False) as second:
            assert second is False
    assert not path.exists()
    with folder.held(path, wait=False) as again:
        assert again


def test_report_takes_realizations_and_refuses_it_elsewhere(capsys):
    args = cli.build_parser().parse_args(["report", "scene", "quick", "--realizations", "2"])
    assert args.realizations == 2
    assert cli.main(["report", "physics", "--realizations", "2"]) == 2
    assert "--realizations" in capsys.readouterr().err
