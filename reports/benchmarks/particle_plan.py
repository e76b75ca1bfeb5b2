"""The particle accuracy study's definition: its scene, the settings it runs (`FULL`, and
`FAST` for a quick look), and how one run is read (`relax`), shared by the study
(`particle_accuracy`), its page, the skip benchmark and the benchmark report."""

from __future__ import annotations

from dataclasses import dataclass, field

from compare.analysis import observables as ob
from compare.base.scene import Scene, load_scene
from reports.benchmarks import accuracy

BASE_DT = 0.01


def accuracy_scene() -> Scene:
    """The `quick` scene at a quarter of its primaries and the same volume fraction."""
    return load_scene("quick").updated({
        "name": "quick_accuracy", "particles.N0": 5000, "particles.r1": 0.02 * 4 ** (1 / 3),
        "run.t_end": 100.0, "run.dt": BASE_DT})


def _volume_fraction_r1(N0: int) -> float:
    return 0.02 * (20000 / N0) ** (1 / 3)


@dataclass(frozen=True)
class RunSetting(accuracy.Setting):
    """A setting and the realizations it is run for: seeds first_seed, first_seed + 1, ..."""
    runs: int
    first_seed: int = 0


@dataclass(frozen=True)
class Plan:
    reference: RunSetting
    settings: tuple
    skip_t_end: float
    skip_seed: int = 0
    skip_repeats: int = 3
    t_end: float = 100.0
    extra: dict = field(default_factory=dict)


def _dt(dt, runs):
    return RunSetting(f"dt={dt:g}", "dt", {"run.dt": dt}, runs)


def _knob(knob, value, runs, **changes):
    return RunSetting(f"{knob}={value:g}", knob, {"run.dt": BASE_DT, **changes}, runs)


FULL = Plan(
    reference=RunSetting("reference", "reference", {"run.dt": 0.000625}, 12, first_seed=1000),
    settings=(_dt(0.1, 8), _dt(0.05, 8), _dt(0.02, 8), _dt(0.01, 8), _dt(0.005, 8),
              _dt(0.0025, 8), _dt(0.00125, 8),
              _knob("kmax2", 1, 4, **{"flow.kmax2": 1}),
              _knob("kmax2", 2, 4, **{"flow.kmax2": 2}),
              _knob("kmax2", 6, 4, **{"flow.kmax2": 6}),
              _knob("N0", 2500, 4, **{"particles.N0": 2500,
                                      "particles.r1": _volume_fraction_r1(2500)}),
              _knob("N0", 10000, 4, **{"particles.N0": 10000,
                                       "particles.r1": _volume_fraction_r1(10000)})),
    skip_t_end=30.0)

FAST = Plan(
    reference=RunSetting("reference", "reference", {"run.dt": 0.005}, 4, first_seed=1000),
    settings=(_dt(0.05, 3), _dt(0.02, 3), _dt(0.01, 3),
              _knob("kmax2", 2, 2, **{"flow.kmax2": 2}),
              _knob("N0", 2500, 2, **{"particles.N0": 2500,
                                      "particles.r1": _volume_fraction_r1(2500)})),
    skip_t_end=10.0)



def relax(run, window):
    """A run's alpha_inf, its standard error, tau_inf and whether it was steady
    (`compare.analysis.observables.relaxation` on its <a>(t))."""
    alpha, alpha_se, tau, _, win = ob.relaxation(run["t"], run["mean_size"], window=window,
                                                 warn=False)
    return alpha, alpha_se, tau, win.steady


def estimate_cost(est):
    """What an estimate cost (CPU seconds summed over its runs)."""
    return est.cost
