"""What every scene field means, its unit and where it enters (for `compare show`).

The schema (`compare.base.scene`) holds each field's type, range and one-line doc; this table adds
the unit, the place in the model (equation numbers of Zahnow, Maerz & Feudel, Physica D 2011)
and the meaning of each value of a choice field. `tests/test_cli_help.py` checks that every
field and every choice has an entry here.
"""

from __future__ import annotations

import dataclasses
import re
import tomllib
from pathlib import Path

from compare.base import scene as sc
from compare.base.field_rules import allowed_text

# dotted name: (unit, where it enters)
FIELDS: dict[str, tuple[str, str]] = {
    "particles.N0": ("primaries", "the box L^3 holds N0 primaries (Sec. 2.6); <a> = N0 / N "
                     "(Eq. 23)"),
    "particles.r1": ("l_f", "aggregate radius r_a = a^(1/df) r1 (Eq. 7): contacts (Sec. 2.3) "
                     "and the mean-field kernels"),
    "particles.St1": ("1 (response time / tau_f)", "St_a (Eqs. 2, 11): inertia in the motion "
                      "Eq. 1"),
    "particles.W1": ("l_f / tau_f", "settling W_a = W1 a^(1 - 1/df) (Eqs. 3, 12) in Eq. 1 and "
                     "the settling kernels"),
    "particles.density_ratio": ("1 (rho_F / rho_1)", "aggregate density rho_a (Eq. 10), hence "
                                "St_a (Eq. 11)"),
    "particles.a0": ("primaries", "the initial state: N0 / a0 aggregates of a0 primaries"),
    "aggregates.df": ("1", "r_a (Eq. 7), rho_a (Eq. 10) and the break-up threshold (Eq. 17)"),
    "aggregates.gamma": ("1 / tau_f (a shear rate)", "break-up threshold S_crit(a) = gamma "
                         "(1 - zeta^2)^(df/3) / (1 - zeta) a^(2/3 - 2/df) (Eq. 17)"),
    "aggregates.rule": ("-", "the fragment sizes (Eq. 19, Sec. 2.4.2)"),
    "aggregates.zeta": ("1 (fraction of r_a)", "the fragment fraction c(zeta) of Eq. 19; the "
                        "threshold Eq. 17 too unless the threshold's own zeta is set "
                        "(below)"),
    "aggregates.sigma_F": ("1 (fraction of a)", "xi ~ N(0, sigma_F^2) in Eq. 19"),
    "aggregates.eq19_prefactor": ("-", "the prefactor of c(zeta) in Eq. 19 (misprinted in the "
                                  "paper)"),
    "aggregates.zeta_threshold": ("1 (fraction of r_a)", "zeta in Eq. 17 and in the largest "
                                  "stable size m*(S)"),
    "flow.L": ("l_f", "the periodic box and its wave vectors 2 pi k / L (Eqs. 20, 22)"),
    "flow.tau_f": ("tau_f", "the relaxation rate 1 / tau_f of the mode amplitudes (Eq. 21)"),
    "flow.mean_shear": ("1 / tau_f", "the constant C of the spectrum (Eq. 22) is set so that "
                        "the mean of S (Eq. 18) is this"),
    "flow.beta": ("1", "the spectrum E(k) ~ k^3 exp(-beta 2 pi k l_f / L) (Eq. 22)"),
    "flow.kmax2": ("1 (|k|^2, k integer)", "the mode set of Eq. 20: k in Z^3, 0 < |k|^2 <= "
                   "kmax2"),
    "run.dt": ("tau_f", "the particle step (Sec. 2.6): motion, contacts and a break-up check "
               "every dt; the crossing closure (F3) checks every dt too"),
    "run.t_end": ("tau_f", "the run length of both models; the end of the integral of "
                  "Eq. 24"),
    "run.seed": ("-", "realization r runs the flow and draws of seed run.seed + r"),
    "run.realizations": ("-", "alpha_inf and tau_inf are means over them, with their errors "
                         "(Figs. 4, 6, 8)"),
    "run.target_error": ("1 (relative)", "compare run / compare quick stop adding "
                         "realizations once alpha_inf is this precise"),
    "run.window": ("tau_f", "the running mean of <a> in Eq. 24 and the steady window of "
                   "alpha_inf (Eq. 25)"),
    "run.output_interval": ("tau_f", "the spacing of <a>(t) (Eq. 23) in both models' results"),
    "run.aggregation": ("-", "contacts merge (Sec. 2.3); the kernel terms of the mean field"),
    "run.fragmentation": ("-", "break-up by Eq. 17; the closure terms of the mean field"),
    "meanfield.kernel": ("-", "the collision kernel K_ij of the Smoluchowski equation"),
    "meanfield.closure": ("-", "the break-up terms of the Smoluchowski equation"),
    "meanfield.grid": ("-", "the sizes the Smoluchowski equation resolves"),
    "meanfield.max_size": ("primaries", "the end of the size grid; mass passing it is booked "
                           "as lost and reported"),
    "meanfield.grid_ratio": ("1", "the sectional grid's pivots a_(k+1) / a_k"),
    "meanfield.discrete_below": ("primaries", "the sectional grid keeps every size below this"),
    "meanfield.renewal_time": ("tau_f", "the renewal closure's (F2) rate P(S > S_crit) / "
                               "renewal_time"),
    "meanfield.shear_cells": ("1 (cells)", "the first_passage closure (F4) only: cells of the "
                              "shear rate S on [0, s_top] per size in the size x shear "
                              "balance"),
    "meanfield.sweeping": ("-", "the first_passage closure (F4) only: the speed-up of each "
                           "size's S process with its settling speed"),
    "meanfield.solver": ("-", "the time integrator of the Smoluchowski equation"),
    "meanfield.rtol": ("1", "the relative tolerance of the time integration and of the "
                       "steady solve"),
    "meanfield.atol": ("1 / l_f^3 (a concentration)", "the absolute tolerance on the "
                       "concentrations"),
    "meanfield.collision_efficiency": ("1 (fraction of collisions)", "the mean field only: "
                                       "K_ij -> collision_efficiency K_ij in the Smoluchowski "
                                       "equation; a correction `compare calibrate` fits to "
                                       "particle runs (1: none)"),
    "meanfield.breakup_rate_factor": ("1 (factor on a rate)", "the mean field only: the "
                                      "break-up rate of existing aggregates (F2, F3, measured) "
                                      "times this; F1 at formation is unchanged; a correction "
                                      "`compare calibrate` fits to particle runs (1: none)"),
}

# meanings that say more than the schema's one-line doc
MEANINGS: dict[str, str] = {
    "meanfield.closure": "fragmentation closure of the mean field (the values below)",
    "meanfield.rtol": "relative tolerance",
}

# the meaning of each allowed value of a choice field
CHOICES: dict[str, dict[str, str]] = {
    "aggregates.rule": {
        "large_scale": "a split into two pieces of similar size (zeta = 0, c = 1/2)",
        "erosion": "a small piece chipped off the surface (zeta = 0.6, c = 0.104)",
        "uniform": "the smaller piece uniform on 1 .. a - 1",
    },
    "aggregates.eq19_prefactor": {
        "volume": "3/4, the cap's volume fraction (c = 1/2 at zeta = 0, as the text says)",
        "printed": "4/3 as printed in the paper (c = 0.889 at zeta = 0)",
    },
    "meanfield.kernel": {
        "shear": "Saffman-Turner, sqrt(8 pi / 15) R^3 S_rms",
        "settling": "differential settling, pi R^2 |W_i - W_j|",
        "additive": "shear + settling",
        "quadrature": "sqrt(shear^2 + settling^2)",
        "ghost": "the exact mean flux of a Gaussian strain plus the settling difference "
                 "(the flow's own strain law)",
        "measured": "tallied in particle runs (compare.analysis.measure; not from a scene file)",
    },
    "meanfield.closure": {
        "none": "no break-up",
        "formation": "F1: an aggregate formed where S > S_crit breaks at once and cascades",
        "renewal": "F2: rate P(S > S_crit(a)) / tau_L, S renewed every tau_L",
        "crossing": "F3: S crosses S_crit between checks every run.dt (rate ~ dt^-1/2)",
        "formation_renewal": "F1 for new aggregates, F2 for the others",
        "formation_crossing": "F1 for new aggregates, F3 for the others: the particle "
                              "model's own mechanism",
        "first_passage": "F4: size x shear balance, break-up when S first passes "
                         "S_crit(a) (checks every run.dt; meanfield.shear_cells cells of S)",
        "measured": "rates and fragments tallied in particle runs (compare.analysis.measure; not "
                    "from a scene file)",
    },
    "meanfield.grid": {
        "discrete": "every size 1 .. max_size",
        "sectional": "every size below discrete_below, then geometric pivots (grid_ratio)",
    },
    "meanfield.sweeping": {
        "passage": "g(W) from a Monte Carlo of the flow: mean first-passage times along "
                   "advected paths settling at W against those at rest "
                   "(smoluchowski_model.speedup)",
        "integral": "the strain's integral time along a straight settling path "
                    "(compare.physics.passage.sweeping_time_factor; overstates at moderate W)",
        "off": "every size's S process as at a fixed point",
    },
    "meanfield.solver": {
        "auto": "the NDF integrator (as ndf)",
        "ndf": "NDF (the BDF family, numerical differentiation formulas) with the analytic "
               "Jacobian and LU reuse",
        "kvaerno5": "diffrax Kvaerno5 (a reference; slower)",
        "kencarp4": "diffrax KenCarp4 (a reference; slower)",
    },
}

PREAMBLE = ("Lengths in l_f (the flow scale), times in tau_f (the flow correlation time); "
            "equations of Zahnow, Maerz & Feudel, Physica D 2011.")


def scene_file(name_or_path: str | Path) -> Path | None:
    """The TOML file `load_scene` reads for this argument (None if there is none)."""
    path = Path(str(name_or_path))
    if path.is_file():
        return path
    candidate = sc.SCENES_DIR / f"{name_or_path}.toml"
    return candidate if candidate.is_file() else None


def given_fields(name_or_path: str | Path) -> set[str] | None:
    """The dotted fields the scene's file sets, and "name" if it names the scene (None: no
    file to read)."""
    path = scene_file(name_or_path)
    if path is None:
        return None
    try:
        data = tomllib.loads(path.read_text())
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError):
        return None
    return ({f"{section}.{key}" for section, table in data.items() if isinstance(table, dict)
             for key in table} | ({"name"} if "name" in data else set()))


def _allowed(dotted: str, meta) -> list[str]:
    if meta["choices"] is not None:
        notes = CHOICES.get(dotted, {})
        return [f"{c!r}: {notes.get(c, '')}".rstrip(": ") for c in meta["choices"]]
    return [allowed_text(meta)]


def describe(scene: sc.Scene, *, given: set[str] | None = None,
             changed: set[str] = frozenset(), source: str | None = None) -> str:
    """Every field of `scene`: value, meaning, unit, allowed values and where it enters.
    given: the fields the scene's file sets (the others are marked as defaults); changed:
    the fields set on the command line."""
    head = f"scene {scene.name!r} (hash {scene.content_hash()})"
    lines = [head + (f" from {source}" if source else ""), PREAMBLE, ""]
    for key, cls in sc.SECTIONS.items():
        section = getattr(scene, key)
        doc = re.sub(r"\s*\(MODEL\.md[^)]*\)", "", (cls.__doc__ or "").strip())
        lines.append(f"[{key}]  {doc}")
        for f in dataclasses.fields(section):
            dotted = f"{key}.{f.name}"
            value = getattr(section, f.name)
            tag = ""
            if dotted in changed:
                tag = "   (set by --set)"
            elif given is not None and dotted not in given:
                tag = "   (default: not in the file)"
            shown = "unset" if value is None else repr(value)
            meaning = MEANINGS.get(dotted, f.metadata["doc"])
            lines.append(f"  {f.name} = {shown}{tag}   # {meaning}")
            unit, enters = FIELDS.get(dotted, ("?", "?"))
            allowed = _allowed(dotted, f.metadata)
            if len(allowed) == 1:
                lines.append(f"      unit {unit}; allowed: {allowed[0]}")
            else:
                lines.append(f"      unit {unit}; allowed:")
                lines += [f"        {a}" for a in allowed]
            lines.append(f"      enters: {enters}")
        lines.append("")
    agg = scene.aggregates
    lines.append(f"zeta used: {agg.zeta_value} in the fragment sizes (Eq. 19), "
                 f"{agg.zeta_break} in the break-up threshold (Eq. 17)")
    return "\n".join(lines)


def commented_toml(scene: sc.Scene) -> str:
    """The scene as an editable TOML file: every field with its meaning, unit and allowed
    values as comments (`compare show NAME --toml`). `Scene.from_toml` of it is `scene`;
    an unset optional field (TOML has no null) is a commented-out line saying so."""
    lines = [f"# scene {scene.name!r} (hash {scene.content_hash()}): every field, with its "
             f"meaning, unit and allowed values.",
             f"# {PREAMBLE}",
             "# Edit and run it: compare run FILE.toml (a field left out takes the schema's "
             "default, the paper scene's).",
             f"# name: {sc.NAME_RULE}",
             f"name = {sc.toml_value(scene.name)}", ""]
    for key, cls in sc.SECTIONS.items():
        section = getattr(scene, key)
        lines.append(f"[{key}]")
        lines.append(f"# {(cls.__doc__ or '').strip().splitlines()[0]}")
        for f in dataclasses.fields(section):
            dotted = f"{key}.{f.name}"
            value = getattr(section, f.name)
            unit, _ = FIELDS.get(dotted, ("?", "?"))
            meaning = MEANINGS.get(dotted, f.metadata["doc"])
            allowed = _allowed(dotted, f.metadata)
            lines.append(f"# {f.name}: {meaning}" + ("" if unit == "-" else f" [unit {unit}]"))
            if len(allowed) == 1:
                lines.append(f"#   allowed: {allowed[0]}")
            else:
                lines.append("#   allowed:")
                lines += [f"#     {a}" for a in allowed]
            if value is None:
                lines.append(f"# {f.name} =    (unset; write a value to set it)")
            else:
                lines.append(f"{f.name} = {sc.toml_value(value)}")
        lines.append("")
    return "\n".join(lines)
