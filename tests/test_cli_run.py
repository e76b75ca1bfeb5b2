"""`compare run` as a user meets it: any folder, resumable, one result file per realization as
it finishes, and every failure a user can cause (runaway growth, a corrupt checkpoint, an
unwritable folder, a full disk, Ctrl-C) one line naming the cause and what to do, a non-zero
exit status and nothing half-written. Tiny scenes (a few hundred primaries)."""

import errno
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from compare import cli
from compare.analysis import runner
from compare.base import keys
from compare.base.scene import load_scene
from compare.base.threads import one_thread_env

TINY = """name = "tiny"
[particles]
N0 = 300
r1 = 0.02
[aggregates]
gamma = 4.0
[run]
dt = 0.05
t_end = {t_end}
realizations = {realizations}
output_interval = 0.1
window = 1.0
[meanfield]
kernel = "ghost"
closure = "formation_crossing"
grid = "sectional"
max_size = 1000
"""

# dense, strong aggregates: everything ends up in a few aggregates as large as the box
RUNAWAY = """name = "runaway"
[particles]
N0 = 400
r1 = 0.08
W1 = {W1}
[aggregates]
gamma = 50.0
[run]
dt = 0.05
t_end = 80.0
realizations = 1
window = 1.0
"""

ENV = one_thread_env()


def _tiny(tmp_path, name="tiny.toml", t_end=2.0, realizations=2, extra=""):
    path = tmp_path / name
    path.write_text(TINY.format(t_end=t_end, realizations=realizations) + extra)
    return path


def _files(folder):
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*") if p.is_file())


def _no_temporaries(folder):
    assert not [p for p in folder.rglob("*") if p.name.endswith(".tmp")]


def test_run_in_a_fresh_folder_writes_every_result_and_reuses_them(tmp_path, compare_cli):
    _tiny(tmp_path)
    proc = compare_cli(["run", "tiny.toml", "--model", "particle", "--quiet", "--out",
                     "deep/new/folder"], tmp_path)
    assert proc.returncode == 0, proc.stderr
    out = tmp_path / "deep" / "new" / "folder"
    scene = load_scene(tmp_path / "tiny.toml")
    expected = [keys.particle_path(out, scene, seed).name for seed in (0, 1)]
    # no checkpoint or lock left once all are done; the index names what is there
    assert _files(out) == sorted([*expected, "index.csv"])
    note, *lines = proc.stdout.splitlines()     # first the defaults the file leaves out
    assert note.startswith("note: tiny.toml does not set ")
    assert [line.split()[0] for line in lines[:2]] == ["wrote", "wrote"]
    assert lines[2].startswith("particle model (2 realizations): alpha_inf = ")
    again = compare_cli(["run", "tiny.toml", "--model", "particle", "--quiet", "--out",
                      "deep/new/folder"], tmp_path)
    assert again.returncode == 0, again.stderr
    assert again.stdout.splitlines()[0] == note
    assert [line.split()[0] for line in again.stdout.splitlines()[1:3]] == ["kept", "kept"]
    assert again.stdout.splitlines()[3] == lines[2]


def test_run_ends_with_the_answers_and_each_file_carries_its_own(tmp_path, compare_cli):
    from compare.base import names
    from compare.base.io import read_dataset

    _tiny(tmp_path, t_end=20.0, realizations=2)
    proc = compare_cli(["run", "tiny.toml", "--model", "both", "--quiet", "--out", "o"],
                       tmp_path)
    assert proc.returncode == 0, proc.stderr
    scene = load_scene(tmp_path / "tiny.toml")
    alphas = []
    for seed in (0, 1):
        ds = read_dataset(keys.particle_path(tmp_path / "o", scene, seed))
        at = ds.attrs
        assert {"alpha_inf", "alpha_inf_se", "tau_inf", "tau_inf_se", "steady",
                "steady_window_start", "steady_window_end"} <= set(at)
        t, y = ds[names.TIME].values, ds[names.MEAN_SIZE].values
        sel = (t >= at["steady_window_start"]) & (t <= at["steady_window_end"])
        assert at["alpha_inf"] == pytest.approx(y[sel].mean(), rel=1e-12)
        assert at["steady_window_end"] == pytest.approx(t[-1])
        alphas.append(at["alpha_inf"])
    out = proc.stdout.splitlines()
    particle = next(line for line in out if line.startswith("particle model (2"))
    # the mean of the two files' alpha_inf, printed to the decimal place of its error
    value, error = particle.split("alpha_inf = ")[1].split(",")[0].split(" ± ")
    places = len(error.split(".")[1]) if "." in error else 0
    assert float(value) == pytest.approx(np.mean(alphas), abs=0.51 * 10.0 ** -places)
    mf = next(line for line in out if line.startswith("mean field: "))
    assert "± 0" not in mf


def test_the_mean_fields_answer_is_deterministic(tmp_path):
    import xarray as xr

    path = tmp_path / "smoluchowski_0123.nc"
    runner.write_result(xr.Dataset(attrs={"alpha_inf": 31.2851, "tau_inf": 180.77,
                                          "steady": 1}), path)
    line, = runner.answers([path], load_scene("quick"))
    assert line == ("mean field: alpha_inf = 31.29 (deterministic), "
                    "tau_inf = 180.8 (deterministic)")


def test_the_default_folder_is_made_under_the_current_one(tmp_path, compare_cli):
    _tiny(tmp_path, realizations=1)
    proc = compare_cli(["run", "tiny.toml", "--model", "particle", "--quiet"], tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert len(list((tmp_path / "reports" / "out" / "tiny").glob("particle_*_seed0.nc"))) == 1


def test_result_keys_follow_what_a_realization_depends_on():
    scene = load_scene("quick")
    key = keys.particle_key(scene, 0)
    # the mean-field options, the number of realizations and the first seed do not change
    # realization 3; the physics and the seed do
    assert keys.particle_key(scene.updated({"meanfield.closure": "renewal"}), 0) == key
    assert keys.particle_key(scene.updated({"run.realizations": 9}), 0) == key
    assert (keys.particle_key(scene.updated({"run.seed": 2}), 3)
            == keys.particle_key(scene, 3))
    assert keys.particle_key(scene, 1) != key
    assert keys.particle_key(scene.updated({"aggregates.gamma": 5.0}), 0) != key
    assert (keys.smoluchowski_path("x", scene.updated({"meanfield.closure": "renewal"}))
            != keys.smoluchowski_path("x", scene))


def _checkpoint_of(scene, seed, path, steps=10):
    """A genuine checkpoint of realization `seed` of `scene` after a few steps."""
    import particle_model
    from particle_model import checkpoint as ck

    sim = particle_model.Simulation(keys.particle_scene(scene, seed), seed=seed)
    sim.advance(to_step=steps)
    path.parent.mkdir(parents=True, exist_ok=True)
    ck.save(sim, path)
    return path


def test_an_edited_scene_never_meets_another_scenes_checkpoint(tmp_path, compare_cli):
    scene = load_scene(_tiny(tmp_path, realizations=1))
    out = tmp_path / "out"
    old = _checkpoint_of(scene, 0, keys.checkpoint_path(out, scene, 0))
    (tmp_path / "tiny.toml").write_text(
        (tmp_path / "tiny.toml").read_text().replace("gamma = 4.0", "gamma = 5.0"))
    proc = compare_cli(["run", "tiny.toml", "--model", "particle", "--quiet", "--out", "out"],
                    tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "Traceback" not in proc.stderr and "another scene" not in proc.stderr
    edited = scene.updated({"aggregates.gamma": 5.0})
    assert keys.particle_path(out, edited, 0).exists()
    assert old.exists()          # another scene's progress: left alone, never resumed from


def test_a_resumed_realization_equals_an_uninterrupted_one(tmp_path):
    scene = load_scene(_tiny(tmp_path, realizations=1))
    fresh = runner.run_particle(scene, progress=False, out_dir=tmp_path / "a")[0]
    ckpt = _checkpoint_of(scene, 0, keys.checkpoint_path(tmp_path / "b", scene, 0))
    resumed = runner.run_particle(scene, progress=False, out_dir=tmp_path / "b")[0]
    assert not ckpt.exists()     # removed once the result is on disk
    for name in ("mean_size", "steady_distribution"):
        if name in fresh:
            np.testing.assert_array_equal(fresh[name].values, resumed[name].values)
    np.testing.assert_array_equal(fresh["n_aggregates"].values, resumed["n_aggregates"].values)


@pytest.mark.parametrize("damage", ["truncated", "garbage"])
def test_a_corrupt_checkpoint_is_one_line_naming_it(tmp_path, damage, compare_cli, one_line_error):
    scene = load_scene(_tiny(tmp_path, realizations=1))
    ckpt = keys.checkpoint_path(tmp_path / "out", scene, 0)
    if damage == "truncated":
        _checkpoint_of(scene, 0, ckpt)
        data = ckpt.read_bytes()
        ckpt.write_bytes(data[: len(data) // 2])
    else:
        ckpt.parent.mkdir(parents=True)
        ckpt.write_bytes(b"not a checkpoint at all")
    proc = compare_cli(["run", "tiny.toml", "--model", "particle", "--quiet", "--out", "out"],
                    tmp_path)
    assert proc.returncode == 1
    one_line_error(proc, "corrupt", str(ckpt.name), "rm ")
    assert _files(tmp_path / "out") == [f"checkpoints/{ckpt.name}"]   # nothing else written


def test_a_stale_checkpoint_of_another_plan_is_replaced(tmp_path, monkeypatch):
    from particle_model import checkpoint as ck

    scene = load_scene(_tiny(tmp_path, realizations=1))
    ckpt = _checkpoint_of(scene, 0, keys.checkpoint_path(tmp_path / "out", scene, 0))
    monkeypatch.setattr(ck, "FORMAT_VERSION", ck.FORMAT_VERSION + 1)   # a newer engine
    with pytest.warns(RuntimeWarning, match="fresh run"):
        (ds,) = runner.run_particle(scene, progress=False, out_dir=tmp_path / "out")
    assert not ckpt.exists() and keys.particle_path(tmp_path / "out", scene, 0).exists()


@pytest.mark.parametrize("W1", ["0.1", "1.0"])
def test_runaway_growth_is_said_so_in_one_line(tmp_path, W1, compare_cli, one_line_error):
    """W1 = 0.1: most of the mass gathers into aggregates of radius L/4 (stopped there);
    W1 = 1.0: the big aggregates settle faster than L/8 per step and the engine stops: that
    too is runaway growth, not a too long run.dt."""
    (tmp_path / "runaway.toml").write_text(RUNAWAY.format(W1=W1))
    proc = compare_cli(["run", "runaway.toml", "--model", "particle", "--quiet", "--out", "out"],
                    tmp_path)
    assert proc.returncode == 1
    line = one_line_error(proc, "runaway growth", "aggregates.gamma", "flow.L")
    assert "reduce run.dt" not in line
    assert not (tmp_path / "out").exists() or _files(tmp_path / "out") == []
    # its warnings are one line each, with no source line and no path of the package
    for text in proc.stderr.splitlines():
        assert text.startswith("compare: "), proc.stderr
        assert ".py:" not in text and "site-packages" not in text


def test_an_unwritable_folder_fails_before_anything_runs(tmp_path, compare_cli, one_line_error):
    _tiny(tmp_path)
    (tmp_path / "afile").write_text("in the way")
    start = time.perf_counter()
    proc = compare_cli(["run", "tiny.toml", "--quiet", "--out", "afile/results"], tmp_path)
    assert proc.returncode == 1
    one_line_error(proc, "afile", "--out")
    assert time.perf_counter() - start < 60
    assert _files(tmp_path) == ["afile", "tiny.toml"]


@pytest.mark.parametrize("model", ["particle", "smoluchowski"])
def test_a_full_disk_is_one_line_and_leaves_nothing_half_written(tmp_path, monkeypatch,
                                                                 capsys, model):
    import xarray as xr

    _tiny(tmp_path, realizations=1)

    def full_disk(self, path, *args, **kwargs):
        with open(path, "wb") as fh:
            fh.write(b"\x89HDF half a file")
        raise OSError(errno.ENOSPC, "No space left on device", str(path))

    monkeypatch.setattr(xr.Dataset, "to_netcdf", full_disk)
    monkeypatch.chdir(tmp_path)
    code = cli.main(["run", "tiny.toml", "--model", model, "--quiet", "--out", "out"])
    err = capsys.readouterr().err
    assert code == 1
    lines = [x for x in err.strip().splitlines() if not x.startswith("compare: warning:")]
    assert len(lines) == 1 and "disk is full" in lines[0] and "--out" in lines[0], err
    assert _files(tmp_path / "out") == []


def test_ctrl_c_keeps_finished_realizations_and_resumes(tmp_path, compare_cli, one_line_error):
    _tiny(tmp_path, t_end=300.0, realizations=2)
    args = [sys.executable, "-m", "compare.cli", "run", "tiny.toml", "--model", "particle",
            "--quiet", "--out", "out"]
    proc = subprocess.Popen(args, cwd=tmp_path, env=ENV, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    out = tmp_path / "out"
    deadline = time.monotonic() + 240
    while not list(out.glob("particle_*_seed0.nc")) and time.monotonic() < deadline:
        if proc.poll() is not None:
            break
        time.sleep(0.02)
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 130, stderr
    done = subprocess.CompletedProcess(args, proc.returncode, stdout, stderr)
    one_line_error(done, "interrupted", "again")
    assert stdout.startswith("note: tiny.toml does not set ")
    assert stdout.splitlines()[1].startswith("wrote ")   # the first realization was kept
    _no_temporaries(out)
    seed0 = list(out.glob("particle_*_seed0.nc"))
    assert len(seed0) == 1
    again = compare_cli(["run", "tiny.toml", "--model", "particle", "--quiet", "--out", "out"],
                     tmp_path)
    assert again.returncode == 0, again.stderr
    assert again.stdout.splitlines()[1].split()[0] == "kept" and "wrote" in again.stdout
    assert not (out / "checkpoints").exists()


def test_show_into_a_closed_pipe_is_quiet(tmp_path):
    proc = subprocess.run(f"'{sys.executable}' -m compare.cli show paper | head -1",
                          shell=True, cwd=tmp_path, env=ENV, capture_output=True, text=True,
                          timeout=120)
    assert proc.stdout.count("\n") == 1
    assert proc.stderr == ""


def test_output_into_a_pipe_closed_before_writing_is_quiet(tmp_path):
    code = ("import os, sys\n"
            "r, w = os.pipe()\n"
            "os.close(r)\n"
            "sys.stdout = os.fdopen(w, 'w')\n"
            "from compare import cli\n"
            "sys.exit(cli.main(['show', 'paper']))\n")
    proc = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=ENV,
                          capture_output=True, text=True, timeout=120)
    assert proc.stderr == ""
    assert proc.returncode == 141


def test_warnings_are_one_line_without_source(capsys):
    import warnings

    shown = warnings.showwarning
    cli_warning = cli.show_warning
    cli_warning("a mass loss\n of 1e-11", RuntimeWarning, "/x/site-packages/m.py", 3)
    err = capsys.readouterr().err
    assert err == "compare: warning: a mass loss of 1e-11\n"
    assert warnings.showwarning is shown


def test_report_scene_reuses_what_compare_run_wrote(tmp_path, compare_cli):
    _tiny(tmp_path, realizations=2)
    run = compare_cli(["run", "tiny.toml", "--quiet", "--out", "o"], tmp_path)
    assert run.returncode == 0, run.stderr
    results = {p: p.stat().st_mtime_ns for p in (tmp_path / "o").glob("*.nc")}
    assert len(results) == 3
    for command in (["report", "scene", "tiny.toml"], ["quick", "tiny.toml"]):
        proc = compare_cli([*command, "--quiet", "--out", "o"], tmp_path)
        assert proc.returncode == 0, proc.stderr
        assert "Traceback" not in proc.stderr
        page = (tmp_path / "o" / "report.md").read_text()
        assert "all 3 results read from o (computed before)" in page
        assert "| alpha_inf |" in page and "![distribution](distribution.png)" in page
        assert f"regenerate: `compare {' '.join(command)} --out o`" in page
        assert {p: p.stat().st_mtime_ns for p in (tmp_path / "o").glob("*.nc")} == results


def test_report_scene_in_a_fresh_folder_leaves_results_compare_run_reuses(tmp_path, compare_cli):
    _tiny(tmp_path, realizations=1)
    proc = compare_cli(["report", "scene", "tiny.toml", "--quiet", "--out", "o",
                     "--set", "aggregates.gamma=5"], tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "o" / "report.md").exists()
    # it says what it computes, before it does
    assert "scene tiny: computing 1 realization and the mean field" in proc.stdout
    again = compare_cli(["run", "tiny.toml", "--quiet", "--out", "o", "--set",
                      "aggregates.gamma=5"], tmp_path)
    assert again.returncode == 0, again.stderr
    note, *lines = again.stdout.splitlines()
    assert note.startswith("note: tiny.toml does not set ")
    assert [line.split()[0] for line in lines[:2]] == ["kept", "kept"]
    assert [line.split(":")[0] for line in lines[2:]] == ["particle model (1 realization)",
                                                          "mean field"]


def test_an_unreachable_scheduler_is_one_line_saying_what_to_start(tmp_path, one_line_error):
    env = {**ENV, "DASK_DISTRIBUTED__COMM__TIMEOUTS__CONNECT": "2s"}
    proc = subprocess.run([sys.executable, "-m", "compare.cli", "sweep", "gamma", "--scale",
                           "tiny", "--scheduler", "tcp://127.0.0.1:9", "--out", "sw",
                           "--quiet"], cwd=tmp_path, env=env, capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 1
    one_line_error(proc, "cannot reach the dask scheduler at tcp://127.0.0.1:9",
                    "dask scheduler", "dask worker")


@pytest.mark.parametrize("command", [["run"], ["report", "scene"]])
def test_a_damaged_result_file_is_one_line_naming_it(tmp_path, command, compare_cli,
                                                      one_line_error):
    scene = load_scene(_tiny(tmp_path, realizations=1))
    out = tmp_path / "o"
    out.mkdir()
    damaged = keys.particle_path(out, scene, 0)
    damaged.write_bytes(b"\x89HDF\r\n\x1a\n truncated")
    proc = compare_cli([*command, "tiny.toml", "--quiet", "--out", "o"], tmp_path)
    assert proc.returncode == 1
    one_line_error(proc, damaged.name, "damaged", "rm ")
