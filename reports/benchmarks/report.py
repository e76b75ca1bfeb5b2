"""The benchmark page: run time against error for both models, the stress-test table and
what every skip saves, in reports/out/benchmarks/report.md (issue 6).

    compare report benchmarks
    python -m reports.benchmarks.report [--fast] [--rerun] [--slow] [--out DIR]

Each half reuses the study its module saved last (`particle_accuracy_runs.json`,
`smoluchowski_accuracy.json`, same plan and scene) and runs it only when there is none
(the particle study: about an hour on 2 cores; `--fast` runs the few-minute plans instead;
`--rerun` runs both again). The stress tests (tests/stress, and the bad-input tests of the
scene schema and the command line) are run every time through pytest, `--slow` with the
long cases; the table lists each with its result and time.
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import time
import xml.etree.ElementTree as ET
from pathlib import Path

from compare.analysis.places import OUT_ROOT
from compare.base.io import write_text

OUT = OUT_ROOT / "benchmarks"
STRESS = ("tests/stress", "tests/test_scene.py", "tests/test_cli.py")


# ------------------------------------------------------------------------------ markdown
def sections(md: str) -> dict[str, str]:
    """'## Title' -> its text (up to the next '## '), of a page written by a study."""
    out, title, buf = {}, None, []
    for line in md.splitlines():
        if line.startswith("## "):
            if title is not None:
                out[title] = "\n".join(buf).strip()
            title, buf = line[3:].strip(), []
        elif title is not None:
            buf.append(line)
    if title is not None:
        out[title] = "\n".join(buf).strip()
    return out


def page_section(secs: dict, prefix: str) -> str:
    """The first section of a study page whose title starts with `prefix`."""
    for k, v in secs.items():
        if k.startswith(prefix):
            return v
    return f"(no section '{prefix}' in the study's page)"


# ---------------------------------------------------------------------------- stress tests
def run_stress(out: Path, *, slow: bool, root: Path | None = None) -> dict:
    """Run the stress tests through pytest with a JUnit report; returns the cases. They are
    the test files of a checkout of the repository, looked for in `root` (default: the
    current folder); without them (an installed package), none are run and the page says
    so."""
    root = Path.cwd() if root is None else Path(root)
    missing = [f for f in STRESS if not (root / f.split("::")[0]).exists()]
    if missing:
        return dict(cases=[], wall=0.0, returncode=None, command="(not run)",
                    summary=f"not run: {', '.join(missing)} not found under {root} (run "
                            f"from a checkout of the repository)")
    xml = (out / "stress_junit.xml").resolve()
    xml.unlink(missing_ok=True)          # never read an earlier run's report
    cmd = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
           f"--junitxml={xml}", *STRESS]
    if slow:
        cmd += ["-m", ""]
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=root)
    wall = time.perf_counter() - t0
    cases = parse_junit(xml) if xml.exists() else []
    summary = (proc.stdout.strip().splitlines() or ["(no output)"])[-1]
    return dict(cases=cases, wall=wall, returncode=proc.returncode, summary=summary,
                command=" ".join(["python"] + cmd[1:]))


def parse_junit(path: Path) -> list[dict]:
    cases = []
    for tc in ET.parse(path).getroot().iter("testcase"):
        result = "passed"
        detail = ""
        for child in tc:
            if child.tag in ("failure", "error"):
                result = "failed" if child.tag == "failure" else "error"
                msg = child.get("message") or ""
                detail = msg.splitlines()[0][:160] if msg else ""
            elif child.tag == "skipped":
                msg = child.get("message") or ""
                result = "xfailed" if child.get("type") == "pytest.xfail" else "skipped"
                detail = msg.splitlines()[0][:160] if msg else ""
        module = tc.get("classname", "").split(".")[-1]
        cases.append(dict(module=module, name=tc.get("name", ""), time=float(tc.get("time", 0)),
                          result=result, detail=detail))
    return cases


def _case_title(name: str) -> str:
    """test_df_range[1.2] -> 'df range [1.2]'."""
    m = re.match(r"test_(.*?)(\[.*\])?$", name)
    if not m:
        return name
    return m.group(1).replace("_", " ") + (f" {m.group(2)}" if m.group(2) else "")


def stress_table(stress: dict) -> list[str]:
    cases = stress["cases"]
    by_module: dict[str, list] = {}
    for c in cases:
        by_module.setdefault(c["module"], []).append(c)
    lines = [f"Command: `{stress['command']}` ({stress['wall']:.0f} s wall; pytest: "
             f"{stress['summary']}).", ""]
    lines += ["| file | cases | passed | other | time [s] |", "|---|---|---|---|---|"]
    for mod, cs in by_module.items():
        other = [c for c in cs if c["result"] != "passed"]
        kinds = ", ".join(f"{sum(c['result'] == k for c in other)} {k}"
                          for k in sorted({c["result"] for c in other})) or "-"
        lines.append(f"| {mod} | {len(cs)} | {len(cs) - len(other)} | {kinds} | "
                     f"{sum(c['time'] for c in cs):.1f} |")
    lines += ["", "| case | result | time [s] |", "|---|---|---|"]
    for mod, cs in by_module.items():
        for c in cs:
            res = c["result"] if not c["detail"] else f"{c['result']}: {c['detail']}"
            lines.append(f"| {mod}: {_case_title(c['name'])} | {res} | {c['time']:.2f} |")
    return lines


# ------------------------------------------------------------------------------------ page
def _particle(out: Path, *, fast: bool, rerun: bool):
    from reports.benchmarks import particle_accuracy as pa

    reuse = not rerun and pa.can_reuse(out, fast=fast)
    return pa.main(out, fast=fast, reuse=reuse), reuse


def _smoluchowski(out: Path, *, fast: bool, rerun: bool):
    from reports.benchmarks import smoluchowski_accuracy as sa

    reuse = not rerun and sa.can_reuse(out, fast=fast)
    saved = out / "smoluchowski_accuracy.json"
    if rerun and saved.exists():
        saved.unlink()
    return sa.main(out, fast=fast, reuse=reuse, progress=not reuse), reuse


def realization_savings(out: Path, targets=(0.05, 0.03, 0.02)) -> list[str]:
    """What run.target_error saves on the particle study's dt settings: the realizations
    `compare.analysis.runner.realizations_needed` stops at, taken in seed order from the saved
    runs."""
    from compare.analysis.runner import realizations_needed
    from compare.base.scene import Scene
    from reports.benchmarks import particle_accuracy as pa

    stored = pa.load_runs(out / pa.SAVED)
    base = Scene.from_json(stored["scene"])
    lines = ["| setting | runs | target | runs needed | CPU-s needed | CPU-s of all | saved |",
             "|---|---|---|---|---|---|---|"]
    for name, runs in stored["results"].items():
        if not name.startswith("dt=") and name != "reference":
            continue
        runs = sorted(runs, key=lambda r: r["seed"])
        alphas = [pa.relax(r, base.run.window)[0] for r in runs]
        cpu = [r["cpu"] for r in runs]
        for X in targets:
            R = realizations_needed(alphas, X)
            used = sum(cpu[:R]) if R else sum(cpu)
            lines.append(f"| {name} | {len(runs)} | {X:.0%} | "
                         f"{R if R else f'> {len(runs)}'} | {used:.0f} | {sum(cpu):.0f} | "
                         f"{1 - used / sum(cpu):.0%} |")
    return lines


def _git_version() -> str:
    try:
        rev = subprocess.run(["git", "describe", "--always", "--dirty"], capture_output=True,
                             text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        rev = "unknown"
    return rev


def recommended(A: dict, S: dict) -> list[str]:
    """Recommended settings of both models, from the two studies."""
    import math

    import numpy as np

    from reports.benchmarks import smoluchowski_rows as rows_of

    lines = []
    ch = A["cheapest"]
    for X in (0.05, 0.01):
        p = ch.get((X, "alpha", True))
        if p is not None:
            lines.append(f"- particle engine, alpha_inf within {X:.0%} (error + 2 s.e., "
                         f"measured): {p.setting} with {p.R} realizations, {p.cost:.0f} "
                         f"CPU-s (alpha {100 * p.e_alpha:.1f} ± {100 * p.s_alpha:.1f} %).")
            continue
        got = A["predicted"].get(("alpha", "power", X)) or \
            A["predicted"].get(("alpha", "sqrt", X))
        if got is None:
            lines.append(f"- particle engine, alpha_inf within {X:.0%}: no measured setting "
                         f"shows it and the fit predicts none for dt >= 1e-5.")
            continue
        dt, R, cost, bias = got
        lines.append(f"- particle engine, alpha_inf within {X:.0%}: no measured setting "
                     f"shows it at two standard errors (one realization scatters by "
                     f"{100 * A['spread']['alpha']:.1f} %); predicted from the fitted dt bias "
                     f"and that spread: dt = {dt:.2g} with {R} realizations, {cost:.0f} CPU-s "
                     f"(bias {100 * bias:.1f} %).")
    i01 = int(np.argmin(np.abs(A["dts"] - 0.01)))
    a01, se01 = A["alpha"][i01], A["alpha_se"][i01]
    a0, a0_se = A["a0"]
    lines.append(f"- particle engine, dt = {A['dts'][i01]:g} (the paper's): alpha_inf "
                 f"{100 * (a01 / a0 - 1):+.1f} ± {100 * math.hypot(se01, a0_se) / a0:.1f} % "
                 f"from the dt -> 0 fit: not converged at 5 %.")
    rows = S["rows"]
    for X in (0.05, 0.01, 1e-4):
        r = rows_of.cheapest(rows, "all", X)
        if r is not None:
            lines.append(f"- Smoluchowski solver, alpha_inf, tau_inf and distribution within "
                         f"{X:.2%}: {r['name']}, {r['run_s']:.2f} s per new scene (errors "
                         f"{r['e_alpha']:.1e}, {r['e_tau']:.1e}, TV {r['tv']:.1e}).")
    d = next((q for q in rows if q["name"] == "rtol=1e-08"), None)
    if d is not None and math.isfinite(d.get("build_s", math.nan)):
        lines.append(f"- Smoluchowski solver, the scene's defaults: {d['run_s']:.2f} s per new "
                     f"scene at errors {d['e_alpha']:.1e} / {d['e_tau']:.1e} / TV "
                     f"{d['tv']:.1e}; building the model (ghost-flux kernel, crossing "
                     f"closure) alone, timed separately, takes {d['build_s']:.2f} s "
                     f"({100 * d['build_s'] / d['run_s']:.0f} % of a call), so the tolerance "
                     f"and grid knobs can save little more.")
    r = rows_of.cheapest([q for q in rows if q["method"] == "steady_state"], "alpha", 0.01)
    if r is not None and math.isfinite(r["run_s"]):
        lines.append(f"- Smoluchowski solver, alpha_inf and distribution only: {r['name']}, "
                     f"{r['run_s']:.2f} s (error {r['e_alpha']:.1e}, TV {r['tv']:.1e}).")
    return lines


def model_error(A: dict, S: dict) -> list[str]:
    """Both references of the same scene side by side: how far the mean field is from the
    particles, next to how far each model's settings are from its own reference."""
    ref_p, ref_m = A["ref"], S["reference"]
    base = next((r for r in S["rows"] if r["name"] == "rtol=1e-08"), None)
    d_alpha = ref_m["alpha"] / ref_p.alpha - 1
    d_tau = ref_m["tau"] / ref_p.tau - 1
    lines = [
        f"Same scene ({S['scene_name']}): particle reference alpha_inf = {ref_p.alpha:.3f} ± "
        f"{ref_p.alpha_se:.3f}, tau_inf = {ref_p.tau:.2f} ± {ref_p.tau_se:.2f} "
        f"({ref_p.R} realizations); mean-field reference alpha_inf = {ref_m['alpha']:.4f}, "
        f"tau_inf = {ref_m['tau']:.3f}. The mean field is {100 * d_alpha:+.1f} % "
        f"({d_alpha * ref_p.alpha / ref_p.alpha_se:+.1f} standard errors) from the "
        f"particles in alpha_inf and {100 * d_tau:+.1f} % "
        f"({d_tau * ref_p.tau / ref_p.tau_se:+.1f} s.e.) in tau_inf."]
    if base is not None:
        lines.append(f"Its numerical error at the default settings is {base['e_alpha']:.1e} "
                     f"(alpha_inf) and {base['e_tau']:.1e} (tau_inf): the disagreement is "
                     f"the model's (kernel and closure), not the solver's.")
    return lines


def main(out_dir=None, *, fast: bool = False, rerun: bool = False, slow: bool = False) -> Path:
    out = Path(out_dir) if out_dir is not None else OUT
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    A, p_reused = _particle(out, fast=fast, rerun=rerun)
    S, s_reused = _smoluchowski(out, fast=fast, rerun=rerun)
    stress = run_stress(out, slow=slow)
    p_secs = sections((out / "particle_accuracy.md").read_text())
    s_secs = sections(Path(S["page"]).read_text())
    p_head = (out / "particle_accuracy.md").read_text().split("\n## ")[0]
    s_head = Path(S["page"]).read_text().split("\n## ")[0]
    text = "\n".join([
        "# Benchmarks: run time against error, stress tests, skips", "",
        f"Regenerate: `compare report benchmarks` (or `python -m reports.benchmarks.report"
        f"{' --fast' if fast else ''}`). Code version {_git_version()}; "
        f"{os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f}; this page took "
        f"{time.perf_counter() - t0:.0f} s"
        f"{' (the particle study reused from its saved runs)' if p_reused else ''}"
        f"{' (the Smoluchowski study reused from its saved rows)' if s_reused else ''}. "
        "Details: [particle_accuracy.md](particle_accuracy.md), "
        f"[{Path(S['page']).name}]({Path(S['page']).name}).", "",
        "## Recommended settings", "", *recommended(A, S), "",
        "## Numerical error against model error", "", *model_error(A, S), "",
        "## Particle engine: error against run time", "",
        "\n".join(line for line in p_head.splitlines()[1:] if line.strip()), "",
        "### Cheapest settings", "", page_section(p_secs, "Cheapest"), "",
        "### dt dependence", "", page_section(p_secs, "dt dependence"), "",
        "## Smoluchowski solver: error against run time", "",
        "\n".join(line for line in s_head.splitlines()[1:] if line.strip()), "",
        "### Cheapest settings", "", page_section(s_secs, "Cheapest"), "",
        "## What the skips save", "",
        "### Particle engine", "", page_section(p_secs, "What the skips save"), "",
        "run.target_error (stop adding realizations once alpha_inf's standard error over "
        "them is within the target, at least 3), replayed on the particle study's runs in "
        "seed order:", "", *realization_savings(out), "",
        "### Smoluchowski solver", "", page_section(s_secs, "What the skips save"), "",
        "## Stress tests", "", *stress_table(stress), ""])
    page = write_text(out / "report.md", text)
    if stress["returncode"] is None:
        print(f"stress tests {stress['summary']}", file=sys.stderr)
    elif stress["returncode"] != 0:
        print(f"stress tests failed: {stress['summary']}", file=sys.stderr)
    return page


def _cli(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--fast", action="store_true", help="the few-minute plans of both studies")
    p.add_argument("--rerun", action="store_true", help="run both studies again")
    p.add_argument("--slow", action="store_true", help="include the slow stress tests")
    p.add_argument("--out", type=Path, default=None, help=f"output folder ({OUT})")
    a = p.parse_args(argv)
    from reports.benchmarks import configure

    configure()
    print(f"wrote {main(a.out, fast=a.fast, rerun=a.rerun, slow=a.slow)}")


if __name__ == "__main__":
    _cli()
