"""The study's particle rows recomputed under the steady-window rule from their stored <a>(t)."""

import math

import numpy as np
import pytest
from scipy.signal import lfilter

from compare.analysis import observables as ob
from compare.base.scene import load_scene
from reports.study import rewindow as rw
from reports.study.rows import downsample
from reports.study.store import COLUMNS, Store

T_END, DT = 500.0, 0.1


def _run(seed):
    """<a>(t) of a realization: growth to 40 by t ~ 100 (a slow rise, then a plateau), with
    correlated noise."""
    t = np.arange(0.0, T_END + 0.5 * DT, DT)
    rng = np.random.default_rng(seed)
    noise = lfilter([1.0], [1.0, -0.95], rng.normal(0.0, 0.4 * np.sqrt(1 - 0.95**2), t.size))
    return t, 40.0 * (1.0 - np.exp(-t / 25.0)) + noise


def _row(key, alpha, tau):
    row = {c: None for c in COLUMNS}
    row.update(key=key, point="p", scene_hash="h", model="particle", closure="", variant="v",
               rule="large_scale", zeta_threshold="rule", zeta_break=0.0, gamma=8.0,
               N0=1000, df=2.0, dt=0.01, W1=0.1, t_end=T_END, seed=0, alpha_inf=alpha,
               alpha_inf_se=0.1, tau_inf=tau, tau_inf_se=1.0, steady=True, n_aggregates=50.0,
               wall_s=1.0, resumed=False, version="test", finished="", note="")
    return row


def _store(tmp_path, seeds):
    scene = load_scene("quick").updated({"run.t_end": T_END, "run.window": 5.0})
    entries, truth = [], {}
    for seed in seeds:
        t, y = _run(seed)
        # the stored value of an early window that starts in the growth, at t = 25
        alpha = y[t >= 25.0].mean()
        ybar = ob.running_mean(t, y, 5.0)
        tau = float(np.trapezoid(1.0 - ybar / alpha, t))
        ts, ys = downsample(t, y)
        key = f"particle_p_seed{seed}"
        entries.append((_row(key, alpha, tau),
                        {"edges": np.array([0.0, 1.0]), "distribution": np.array([1.0]),
                         "fragments": np.zeros(0, np.int64),
                         "fragment_events": np.zeros(0, np.int64), "time": ts,
                         "mean_size": ys, "scene": scene.to_json()}))
        truth[key] = (t, y, ybar)
    Store(tmp_path).add(entries)
    return truth


def test_rewindow_moves_alpha_to_the_plateau_and_tau_with_it(tmp_path):
    truth = _store(tmp_path, range(4))
    changes = rw.rewindow(tmp_path)
    rows = Store(tmp_path).rows()
    assert len(changes) == 4
    for c in changes:
        t, y, ybar = truth[c["key"]]
        row = rows[c["key"]]
        # the early window was 1.9 % low (40 * 25 e^-1 / 475 = 0.77 below 40); the new one
        # is on the plateau within 3 of its standard errors
        assert c["alpha_before"] < 40.0 * 0.985
        assert abs(row["alpha_inf"] - 40.0) < 3 * row["alpha_inf_se"]
        assert row["steady"]
        # tau from the full-resolution series with the new alpha (Eq. 24)
        tau = float(np.trapezoid(1.0 - ybar / row["alpha_inf"], t))
        assert row["tau_inf"] == pytest.approx(tau, rel=1e-3)
        assert c["tau_after"] == row["tau_inf"] and c["tau_before"] != row["tau_inf"]


def test_rewindow_twice_keeps_the_first_before_values(tmp_path):
    _store(tmp_path, range(2))
    first = rw.rewindow(tmp_path)
    second = rw.rewindow(tmp_path)
    for a, b in zip(first, second):
        assert a["alpha_before"] == b["alpha_before"] and a["tau_before"] == b["tau_before"]
        assert a["alpha_after"] == pytest.approx(b["alpha_after"], rel=1e-12)
    read = rw.read_changes(tmp_path)
    assert [r["key"] for r in read] == [c["key"] for c in second]
    assert all(math.isclose(r["alpha_before"], c["alpha_before"])
               for r, c in zip(read, second))


def test_the_page_says_how_much_the_rule_moved_the_rows(tmp_path):
    _store(tmp_path, range(3))
    changes = rw.rewindow(tmp_path)
    lines = rw.summary_lines(changes)
    da = np.array([c["alpha_after"] / c["alpha_before"] - 1 for c in changes])
    assert f"{np.mean(da):+.2%}" in lines[1]
    assert "3 realizations" in lines[0]
    assert rw.summary_lines(changes, keys=set()) == []
