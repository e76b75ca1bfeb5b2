"""The progress line of a mean-field solve: shown once a solve has run a second (by a clock
the test drives), never for a fast one, on stderr only when asked, and the result the same
to the bit."""

import io

import numpy as np
import pytest

import smoluchowski_model as sm
from compare import cli
from compare.analysis import runner
from compare.base.scene import load_scene
from smoluchowski_model.progress import Progress


class Clock:
    """A clock that moves `step` seconds at every reading."""

    def __init__(self, step):
        self.now, self.step = 0.0, step

    def __call__(self):
        self.now += self.step
        return self.now


@pytest.fixture(scope="module")
def scene():
    return load_scene("quick").updated({"meanfield.grid": "discrete",
                                        "meanfield.max_size": 300})


@pytest.fixture(scope="module")
def plain(scene):
    return sm.solve(scene)


def test_the_reporter_waits_a_second_then_reports_once_a_second():
    out = io.StringIO()
    clock = Clock(0.0)
    p = Progress("mean field x", stream=out, clock=clock).start()
    report = p.for_grid(np.array([1.0, 2.0]), 3.0, 100.0, grid_end=2)
    y = np.array([1.0, 0.5, 7.0])            # concentrations, then the lost mass
    clock.now = 0.9
    report(1.0, 10, y)
    assert out.getvalue() == ""              # not yet a second
    clock.now = 1.2
    report(2.5, 20, y)
    clock.now = 1.8
    report(3.0, 30, y)                       # within a second of the last line
    clock.now = 2.3
    report(4.0, 40, y)
    lines = out.getvalue().splitlines()
    assert lines == [
        "mean field x: t = 2.5 tau_f of at most 100, 20 steps, mass on the grid "
        "66.6667 % (grid to size 2)",
        "mean field x: t = 4 tau_f of at most 100, 40 steps, mass on the grid 66.6667 % "
        "(grid to size 2)"]
    p.close()                                # not a terminal: nothing more
    assert out.getvalue().count("\n") == 2


def test_a_slow_solve_shows_the_line_and_gives_the_same_result(scene, plain):
    out = io.StringIO()
    p = Progress("mean field quick", stream=out, clock=Clock(2.0))   # 2 s per reading
    ds = sm.solve(scene, progress=p)
    lines = out.getvalue().splitlines()
    assert lines and p.lines == len(lines)
    for line in lines:
        assert line.startswith("mean field quick: t = ") and " steps, mass on the grid " in line
        assert "(grid to size 300)" in line
    steps = [int(line.split(", ")[1].split()[0]) for line in lines]
    assert steps == sorted(steps) and steps[-1] <= ds.attrs["n_steps"]
    for name in ("steady_distribution", "mean_size", "size_snapshots"):
        np.testing.assert_array_equal(ds[name].values, plain[name].values)
    for key in ("alpha_inf", "tau_inf", "n_steps", "n_rejected", "n_lu"):
        assert ds.attrs[key] == plain.attrs[key]


def test_a_fast_solve_shows_nothing(scene, plain, capsys):
    out = io.StringIO()
    p = Progress(stream=out, clock=Clock(1e-3))      # the whole solve within a second
    ds = sm.solve(scene, progress=p)
    assert out.getvalue() == "" and p.lines == 0
    assert ds.attrs["alpha_inf"] == plain.attrs["alpha_inf"]
    sm.solve(scene)                                  # not asked: nothing on stderr
    assert capsys.readouterr().err == ""


def test_compare_run_shows_it_on_a_terminal_unless_quiet(monkeypatch, tmp_path, plain):
    seen = []

    def fake_solve(scene, **kwargs):
        seen.append(kwargs.get("progress"))
        return plain

    monkeypatch.setattr(sm, "solve", fake_solve)
    for tty, quiet, expected in ((True, False, True), (True, True, False),
                                 (False, False, False)):
        monkeypatch.setattr(runner, "stderr_is_terminal", lambda tty=tty: tty)
        args = ["run", "quick", "--model", "smoluchowski", "--out",
                str(tmp_path / f"{tty}{quiet}")] + (["--quiet"] if quiet else [])
        assert cli.main(args) == 0
        assert seen[-1] is expected, (tty, quiet)
