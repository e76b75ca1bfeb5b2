"""The repository's data from any folder inside it: `compare calibrate` finds the paper
study's points table and `python -m reports.study` its data folder, from a subfolder as from
the root; where there is none, one line says where they looked and which option points
elsewhere, and status says that it found no data."""

import importlib
from pathlib import Path

import pytest

from compare import cli
from compare.analysis import calibrate as cal
from compare.analysis import places
from compare.base.errors import UsageError
from reports.study.definition import get_study

ROOT = Path(__file__).resolve().parents[1]
study_cli = importlib.import_module("reports.study.cli")


@pytest.fixture
def nowhere(monkeypatch, tmp_path):
    """A current folder outside any repository, and this checkout not one either."""
    monkeypatch.setattr(places, "ROOT_MARKS", (Path("no_such_mark_of_a_repository"),))
    monkeypatch.chdir(tmp_path)
    return tmp_path


def test_the_repository_is_found_from_a_subfolder(monkeypatch):
    monkeypatch.chdir(ROOT / "docs")
    assert places.repository_here() == ROOT
    points = "reports/paper/points.csv"
    assert places.find_in_repository(points) == ROOT / points
    assert places.find_in_repository("reports/paper/no_such_file.csv") is None


def test_the_study_finds_its_data_and_checkpoints_from_a_subfolder(monkeypatch, capsys):
    monkeypatch.chdir(ROOT / "compare" / "scenes")
    study, found = study_cli.locate(get_study("full"))
    assert found and study.folder == ROOT / "reports" / "paper"
    assert study.checkpoints == ROOT / "reports" / "out" / "study"
    assert study_cli.cli(["status"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0] == f"data in {ROOT / 'reports' / 'paper'}"
    base = next(line for line in out if line.startswith("base   particle"))
    assert int(base.split()[2]) > 0             # rows present, not "0 of 20"


def test_status_says_it_found_no_data_in_an_empty_folder(tmp_path, capsys):
    assert study_cli.cli(["status", "--out", str(tmp_path)]) == 1
    out = capsys.readouterr().out.strip()
    assert out.count("\n") == 0
    assert out.startswith(f"no study data in {tmp_path}") and "--out" in out


def test_outside_a_repository_one_line_says_where_it_looked(nowhere, capsys):
    assert study_cli.cli(["status"]) == 1
    out = capsys.readouterr().out.strip()
    assert out.count("\n") == 0 and out.startswith("no study data found: looked for ")
    assert str(nowhere) in out and "--out FOLDER" in out
    assert study_cli.cli(["render"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "no study data found" in err


def test_calibrate_reads_the_repositorys_points_from_a_subfolder(monkeypatch, capsys):
    read = []

    def stop(path, *args, **kwargs):
        read.append(Path(path))
        # the repository's table: the full study's plan rows only (--study's default)
        assert kwargs.get("keys"), kwargs
        raise UsageError("stopped after finding the table")

    monkeypatch.setattr(cal, "read_points", stop)
    monkeypatch.chdir(ROOT / "docs")
    assert cli.main(["calibrate", "--quiet"]) == 2
    assert read == [ROOT / "reports" / "paper" / "points.csv"]
    assert "stopped after finding the table" in capsys.readouterr().err


def test_calibrate_outside_a_repository_says_where_it_looked(nowhere, capsys):
    assert cli.main(["calibrate", "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0
    assert "no points table: looked for reports/paper/points.csv in " in err
    assert str(nowhere) in err and "compare calibrate POINTS.csv" in err


def test_the_physics_pages_regenerate_line_works_for_a_user_scene(tmp_path):
    import subprocess
    import sys

    from compare.base.scene import load_scene
    from reports import physics

    scene = load_scene("quick").updated({"name": "myerosion", "aggregates.rule": "erosion",
                                         "aggregates.gamma": 9.0})
    page = physics.main(tmp_path / "out", scene)
    line = next(ln for ln in page.read_text().splitlines() if "regenerate:" in ln)
    command = line.split("`")[1]
    assert command.startswith("python -m reports.physics ")
    _, _, module, arg, out = command.split()
    assert arg != "myerosion" and load_scene(arg) == scene    # this very scene
    page.unlink()
    proc = subprocess.run([sys.executable, "-m", module, arg, out], cwd=ROOT,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert page.exists() and "myerosion" in page.read_text()
    # a shipped scene unchanged is named as it is
    from reports.pages import scene_argument

    assert scene_argument(load_scene("quick"), tmp_path) == "quick"
