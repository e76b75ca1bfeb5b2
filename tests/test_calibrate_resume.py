"""An interrupted calibration resumes from disk: the solves it finished are kept in the output
folder as they finish, a rerun reads them instead of solving again and reaches the same fit,
and the file goes once the calibration is written. The mean field is replaced by a closed
form (power laws in the factors) so that the fit is exact and fast; the count of its calls is
what the test measures."""

import csv
import importlib

import numpy as np
import pytest

from compare import cli
from compare.analysis import calibrate as cal
from compare.analysis.calibration_solves import SOLVES_NAME, read_solves
from compare.base.scene import load_scene

sens = importlib.import_module("smoluchowski_model.sensitivity")
TRUE = (0.7, 1.4)                  # collision_efficiency, breakup_rate_factor
GAMMAS = (3.0, 3.5, 4.0, 4.5)


def _law(gamma, ce, br):
    """(alpha, tau, d alpha / d (ce, br), d tau / d (ce, br)) of the closed form."""
    alpha = gamma * ce ** 0.5 * br ** -0.3
    tau = 10.0 / gamma * ce ** -1.0 * br ** -0.2
    return alpha, tau, (0.5 * alpha / ce, -0.3 * alpha / br), (-tau / ce, -0.2 * tau / br)


class _Array:
    def __init__(self, values):
        self.values = np.asarray(values, float)


class FakeSensitivity:
    """Stands in for smoluchowski_model.sensitivity.sensitivity; counts its calls and
    raises KeyboardInterrupt at call `stop_at` (1-based), as Ctrl-C would."""

    def __init__(self, stop_at=None):
        self.calls = 0
        self.stop_at = stop_at

    def __call__(self, scene, fields):
        self.calls += 1
        if self.stop_at is not None and self.calls == self.stop_at:
            raise KeyboardInterrupt
        mf = scene.meanfield
        a, t, da, dt = _law(scene.aggregates.gamma, mf.collision_efficiency,
                            mf.breakup_rate_factor)
        return {"alpha_inf": a, "tau_inf": t, "d_alpha_inf": _Array(da),
                "d_tau_inf": _Array(dt)}


@pytest.fixture
def points(tmp_path):
    base = load_scene("quick")
    path = tmp_path / "points.csv"
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["model", "rule", "gamma", "alpha_inf", "alpha_inf_se", "tau_inf",
                    "tau_inf_se", "steady"])
        for g in GAMMAS:
            a, t, _, _ = _law(g, *TRUE)
            w.writerow(["particle", base.aggregates.rule, g, a, 0.01 * a, t, 0.01 * t,
                        "true"])
    return path


def _run(points, out, monkeypatch, fake):
    monkeypatch.setattr(sens, "sensitivity", fake)
    return cli.main(["calibrate", str(points), "--scene", "quick", "--holdout-every", "4",
                     "--quiet", "--out", str(out)])


def test_an_interrupted_calibration_resumes_from_the_solves_on_disk(points, tmp_path,
                                                                    monkeypatch, capsys):
    whole = FakeSensitivity()
    assert _run(points, tmp_path / "whole", monkeypatch, whole) == 0
    reference = (tmp_path / "whole" / "calibration.csv").read_text()
    assert not (tmp_path / "whole" / SOLVES_NAME).exists()     # gone once written
    assert whole.calls > 8

    out = tmp_path / "cut"
    stop = whole.calls // 2
    assert _run(points, out, monkeypatch, FakeSensitivity(stop_at=stop)) == 130
    assert "run the same command again" in capsys.readouterr().err
    kept = read_solves(out / SOLVES_NAME)
    assert len(kept) == stop - 1                   # every solve finished before the stop
    assert not (out / "calibration.csv").exists()

    again = FakeSensitivity()
    assert _run(points, out, monkeypatch, again) == 0
    assert again.calls == whole.calls - (stop - 1)  # the kept ones are not solved again
    assert (out / "calibration.csv").read_text() == reference
    assert "solves read from" in (out / "calibration.md").read_text()
    assert not (out / SOLVES_NAME).exists()


def test_the_fit_recovers_the_factors_of_the_closed_form(points, monkeypatch):
    monkeypatch.setattr(sens, "sensitivity", FakeSensitivity())
    obs = cal.read_points(points).observations
    result = cal.calibrate(obs, load_scene("quick"), held_out=cal.holdout_mask(obs, every=4))
    np.testing.assert_allclose(result.fitted, TRUE, rtol=1e-6)


def test_a_damaged_solves_file_is_one_line_naming_it(points, tmp_path, monkeypatch, capsys):
    out = tmp_path / "o"
    out.mkdir()
    (out / SOLVES_NAME).write_text("{not json")
    assert _run(points, out, monkeypatch, FakeSensitivity()) == 1
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and SOLVES_NAME in err and "delete it" in err
