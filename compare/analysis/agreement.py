"""Where the two models agree, as statistical tests with a verdict.

- Scalars (alpha_inf, tau_inf): z = (a - b) / sqrt(se_a^2 + se_b^2) from the realization
  spread; agree when |z| < z_agree, disagree when |z| >= z_agree.
- Distributions: the total-variation distance between the particle model's steady size
  distribution and the mean-field one, on shared radius bins. Its sampling null is drawn by a
  parametric bootstrap (multinomial samples of the particle model's effective size from the
  mean-field distribution); the p-value is the fraction of null distances at least as large as
  the observed one. A bootstrap of the particle counts gives the distance's confidence
  interval.
- Not steady: a run that never reached a steady window
  (`compare.analysis.observables.steady_window`): its values are not steady ones, so neither "agree"
  nor "disagree" is said.
- Undecided: fewer than `min_aggregates` aggregates behind the particle statistics (paper
  Sec. 3.5: high d_f leaves few aggregates).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from compare.analysis.observables import Estimate

AGREE, DISAGREE, UNDECIDED, NOT_STEADY = "agree", "disagree", "undecided", "not steady"


@dataclass(frozen=True)
class Verdict:
    quantity: str
    particle: str
    meanfield: str
    statistic: str
    verdict: str
    note: str = ""

    def row(self) -> str:
        cells = (self.quantity, self.particle, self.meanfield, self.statistic,
                 f"**{self.verdict}**", self.note)
        return "| " + " | ".join(md_cell(c) for c in cells) + " |"


def md_cell(text) -> str:
    """Text for one cell of a Markdown table: pipes escaped (`|z| < 2` would split the
    cell), line breaks as spaces."""
    return str(text).replace("|", "\\|").replace("\n", " ")


TABLE_HEADER = ("| quantity | particle model | mean field | statistic | verdict | note |\n"
                "|---|---|---|---|---|---|")


def compare_scalars(name: str, particle: Estimate, meanfield: Estimate, *,
                    z_agree: float = 2.0, n_aggregates: float | None = None,
                    min_aggregates: int = 30) -> Verdict:
    """z-test of two estimates; the mean-field one usually has zero error."""
    se = float(np.hypot(particle.stderr, meanfield.stderr))
    diff = particle.value - meanfield.value
    z = diff / se if se > 0 else (0.0 if diff == 0 else np.inf * np.sign(diff))
    rel = diff / meanfield.value if meanfield.value else np.nan
    stat = f"z = {z:+.2f} (relative difference {rel:+.1%})"
    if not particle.steady or not meanfield.steady:
        who = " and ".join(m for m, e in (("particle model", particle),
                                          ("mean field", meanfield)) if not e.steady)
        return Verdict(name, f"{particle}", f"{meanfield}", stat, NOT_STEADY,
                       f"{who}: no steady window")
    if n_aggregates is not None and n_aggregates < min_aggregates:
        return Verdict(name, f"{particle}", f"{meanfield}", stat, UNDECIDED,
                       f"only {n_aggregates:.0f} aggregates")
    if particle.n < 2 and particle.stderr == 0:
        return Verdict(name, f"{particle}", f"{meanfield}", stat, UNDECIDED,
                       "no error estimate")
    verdict = AGREE if abs(z) < z_agree else DISAGREE
    return Verdict(name, f"{particle}", f"{meanfield}", stat, verdict,
                   f"|z| < {z_agree} agrees")


def total_variation(p: np.ndarray, q: np.ndarray) -> float:
    """Total-variation distance between two histograms (each normalised first)."""
    p = np.asarray(p, float)
    q = np.asarray(q, float)
    return 0.5 * float(np.abs(p / p.sum() - q / q.sum()).sum())


@dataclass(frozen=True)
class DistributionTest:
    distance: float
    ci: tuple[float, float]
    p_value: float
    n_effective: float


def compare_distributions(particle_counts, meanfield_counts, *, n_effective: float,
                          n_boot: int = 2000, seed: int = 0,
                          level: float = 0.95) -> DistributionTest:
    """Total-variation distance with its bootstrap CI and a parametric-bootstrap p-value.

    `n_effective` is the number of independent aggregates behind the particle histogram
    (aggregates per snapshot times independent snapshots); the null draws that many.
    """
    p = np.asarray(particle_counts, float)
    q = np.asarray(meanfield_counts, float)
    if p.shape != q.shape:
        raise ValueError(f"histograms on different bins: {p.shape} against {q.shape}")
    if not (np.isfinite(p).all() and np.isfinite(q).all()):
        raise ValueError("a histogram with NaN or infinite counts cannot be compared")
    if p.sum() <= 0 or q.sum() <= 0:
        raise ValueError("an empty histogram cannot be compared")
    # the mean field's round-off negatives (|n| ~ 1e-20) are zeros
    for name, h in (("particle", p), ("mean-field", q)):
        if h.min() < -1e-9 * h.sum():
            raise ValueError(f"the {name} histogram has negative counts ({h.min():.3g})")
    p, q = np.clip(p, 0.0, None), np.clip(q, 0.0, None)
    rng = np.random.default_rng(seed)
    n = max(1, int(round(n_effective)))
    d_obs = total_variation(p, q)
    q_norm = q / q.sum()
    p_norm = p / p.sum()
    null = np.array([total_variation(rng.multinomial(n, q_norm), q) for _ in range(n_boot)])
    boot = np.array([total_variation(rng.multinomial(n, p_norm), q) for _ in range(n_boot)])
    lo, hi = np.quantile(boot, [(1 - level) / 2, (1 + level) / 2])
    p_value = (1 + np.count_nonzero(null >= d_obs)) / (n_boot + 1)
    return DistributionTest(d_obs, (float(lo), float(hi)), float(p_value), float(n))


def distribution_verdict(name: str, test: DistributionTest, *, alpha: float = 0.01,
                         min_aggregates: int = 30, steady: bool = True) -> Verdict:
    """The verdict of a distribution test; `steady = False` (a particle run without a steady
    window, so its distribution is not a steady one) says "not steady"."""
    stat = (f"TV = {test.distance:.3f} [{test.ci[0]:.3f}, {test.ci[1]:.3f}], "
            f"p = {test.p_value:.3g}")
    if not steady:
        return Verdict(name, f"n_eff = {test.n_effective:.0f}", "", stat, NOT_STEADY,
                       "particle model: no steady window")
    if test.n_effective < min_aggregates:
        return Verdict(name, "", "", stat, UNDECIDED,
                       f"only {test.n_effective:.0f} effective aggregates")
    verdict = AGREE if test.p_value >= alpha else DISAGREE
    return Verdict(name, f"n_eff = {test.n_effective:.0f}", "", stat, verdict,
                   f"p >= {alpha} agrees")


def table(verdicts: list[Verdict]) -> str:
    return "\n".join([TABLE_HEADER, *(v.row() for v in verdicts)])
