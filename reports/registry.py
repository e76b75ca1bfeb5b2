"""Report names for `compare report NAME`: each maps to a module with `main(out_dir, ...)`."""

from __future__ import annotations

import importlib
from pathlib import Path

from compare.analysis.places import OUT_ROOT
from compare.base.errors import UsageError

REPORTS = {
    "paper": "reports.paper",
    "quick": "reports.scene_page",      # the quick scene's page
    "physics": "reports.physics",
    "fig2": "reports.fig2_mean_size",
    "fig3": "reports.fig3_fragments",
    "fig4": "reports.fig4_gamma",
    "fig5": "reports.fig5_distributions_gamma",
    "fig6": "reports.fig6_N0",
    "fig7": "reports.fig7_distributions_N0",
    "fig8": "reports.fig8_df",
    "fig9": "reports.fig9_distributions_df",
    "kernels": "reports.kernels",
    "benchmarks": "reports.benchmarks.report",
    "study": "reports.study",
}
SCALED = {"paper", "fig2", "fig3", "fig4", "fig5", "fig6", "fig7", "fig8", "fig9", "kernels"}


def run_report(name: str, *, out_dir: Path | None = None, scheduler: str | None = None,
               scale: str = "reduced") -> Path:
    if name not in REPORTS:
        raise UsageError(f"report {name!r} is unknown: must be one of " + ", ".join(REPORTS))
    if name == "study" or (name == "paper" and scale == "full"):
        # the paper's report at its own scale is the study, kept as data in reports/paper/:
        # fill what is missing, then render
        from reports import study

        return study.main(out_dir, scheduler=scheduler,
                          study="tiny" if scale == "tiny" else "full")
    module = importlib.import_module(REPORTS[name])
    out = Path(out_dir) if out_dir else OUT_ROOT / (
        f"{name}_{scale}" if name in SCALED else name)
    if name in SCALED:
        return module.main(out, scale=scale, scheduler=scheduler)
    return module.main(out)
