"""What each skip of the particle engine saves: runs of the accuracy scene with one skip
turned off at a time (inertialess motion, the shear bound, list reuse; aggregation and
fragmentation off), timed by stage, and the page's table of the savings. Part of
`reports.benchmarks.particle_accuracy`.
"""

from __future__ import annotations

import time

import numpy as np

from compare.base.scene import Scene


def skip_run(variant: str, scene_json: str, seed: int) -> dict:
    """One run of the skip study with the skip `variant` turned off (or "base")."""
    from particle_model.engine import Simulation, Skips

    variant, _, tag = variant.partition("@")
    scene = Scene.from_json(scene_json)
    if tag:  # strong aggregates: the shear-bound skip at work
        scene = scene.updated({"aggregates.gamma": STRONG_GAMMA})
    if variant == "aggregation_off":
        scene = scene.updated({"run.aggregation": False})
    if variant == "fragmentation_off":
        scene = scene.updated({"run.fragmentation": False})
    off = {"inertialess_off": "inertialess", "shear_bound_off": "shear_bound",
           "list_reuse_off": "list_reuse"}.get(variant)
    tally_cost = [0.0]

    def histogram(s):  # the per-step tally the engine does not keep
        start = time.process_time()
        np.bincount(s.a[: s.n][s.a[: s.n] > 0], minlength=s.N0 + 1)
        tally_cost[0] += time.process_time() - start

    sim = Simulation(scene, seed=seed, skips=Skips(**({off: False} if off else {})))
    live = []
    cpu = time.process_time()
    sim.advance(on_step=(histogram if variant == "base" else
                         lambda s: live.append(s.n_live)))
    cpu = time.process_time() - cpu - tally_cost[0]
    steps = sim.time_grid.n_steps
    return dict(variant=variant + ("@" + tag if tag else ""), cpu=cpu,
                timers=dict(sim.timers), steps=steps,
                shear_points=sim.counters["shear_points"], builds=sim.counters["builds"],
                n_live_mean=(float(np.mean(live)) if live else float("nan")),
                tally_cost=tally_cost[0],
                inertialess_up_to=int(np.flatnonzero(sim.tables.inertial[1:] == 0).max(initial=-1)
                                      + 1))


STRONG_GAMMA = 20.0
SKIP_VARIANTS = ("base", "inertialess_off", "shear_bound_off", "list_reuse_off",
                 "aggregation_off", "fragmentation_off", "base@strong", "shear_bound_off@strong")


def _best(runs):
    """The least of each time over repeats of one variant (the neighbours' load only adds)."""
    best = dict(runs[0])
    best["cpu"] = min(r["cpu"] for r in runs)
    best["tally_cost"] = min(r["tally_cost"] for r in runs)
    best["timers"] = {k: min(r["timers"][k] for r in runs) for k in runs[0]["timers"]}
    return best


def skip_lines(skips) -> list[str]:
    """The savings table from the skip runs {"skip:VARIANT": [runs]} (the least time of
    each variant's repeats)."""
    by = {r[0]["variant"]: _best(r) for r in skips.values()}
    base = by["base"]
    T = base["timers"]
    total = base["cpu"]
    steps = base["steps"]

    def pct(x, of=total):
        return f"{100 * x / of:.1f} % of the run"

    lines = ["| skip | with the skip | without it | saves |", "|---|---|---|---|"]
    ie = by["inertialess_off"]["timers"]["motion"]
    lines.append(f"| inertialess motion (sizes 1 to {base['inertialess_up_to']}) | motion "
                 f"stage {T['motion']:.2f} s | {ie:.2f} s | {ie - T['motion']:.2f} s "
                 f"({pct(ie - T['motion'])}) |")
    from reports.benchmarks.particle_plan import accuracy_scene

    for tag, label in (("", f"gamma = {accuracy_scene().aggregates.gamma:g}"),
                       ("@strong", f"gamma = {STRONG_GAMMA:g}")):
        b, sb = by["base" + tag], by["shear_bound_off" + tag]
        saved = sb["timers"]["fragmentation"] - b["timers"]["fragmentation"]
        if b["shear_points"] == sb["shear_points"]:
            lines.append(
                f"| S only where S_crit(a) < the box-wide bound of S ({label}) | "
                f"{b['shear_points']} S evaluations | the same | nothing here: the bound "
                f"admitted every size >= 2 present at every step (stage times "
                f"{b['timers']['fragmentation']:.2f} and {sb['timers']['fragmentation']:.2f} s:"
                f" the machine's noise) |")
            continue
        lines.append(
            f"| S only where S_crit(a) < the box-wide bound of S ({label}) | "
            f"{b['shear_points']} S evaluations, break-up stage "
            f"{b['timers']['fragmentation']:.2f} s | {sb['shear_points']} evaluations, "
            f"{sb['timers']['fragmentation']:.2f} s | "
            f"{1 - b['shear_points'] / max(1, sb['shear_points']):.1%} of the evaluations, "
            f"{saved:.2f} s ({pct(saved, b['cpu'])}) |")
    lr = by["list_reuse_off"]
    saved = lr["timers"]["collisions"] - T["collisions"]
    lines.append(f"| candidate-pair list reused between builds | {base['builds']} builds in "
                 f"{steps} steps, contact stage {T['collisions']:.2f} s | {lr['builds']} "
                 f"builds, {lr['timers']['collisions']:.2f} s | {saved:.2f} s "
                 f"({pct(saved)}) |")
    ag = by["aggregation_off"]
    saved = T["collisions"] - ag["timers"]["collisions"]
    lines.append(f"| no contact search when aggregation is off | contact stage "
                 f"{ag['timers']['collisions']:.2f} s (positions wrapped only) | "
                 f"{T['collisions']:.2f} s with aggregation on | {saved:.2f} s "
                 f"({pct(saved)}) |")
    fr = by["fragmentation_off"]
    saved = T["fragmentation"] - fr["timers"]["fragmentation"]
    lines.append(f"| no break-up pass when fragmentation is off | break-up stage "
                 f"{fr['timers']['fragmentation']:.3f} s | {T['fragmentation']:.2f} s with "
                 f"fragmentation on | {saved:.2f} s ({pct(saved)}) |")
    lines.append(f"| size tallies closed at events, not summed every step | O(events) | "
                 f"per-step histogram {base['tally_cost']:.2f} s | {base['tally_cost']:.2f} s "
                 f"({pct(base['tally_cost'])}) |")
    return lines
