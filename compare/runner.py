"""Running the models on a scene and writing their results with the scene attached."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from compare.io import write_dataset
from compare.scene import Scene

MIN_REALIZATIONS = 3


def realizations_needed(alphas, target: float, minimum: int = MIN_REALIZATIONS) -> int | None:
    """The first R >= minimum at which the standard error of the mean of alphas[:R] is at
    most target times that mean (None: not within the given values)."""
    a = np.asarray(alphas, float)
    for R in range(max(2, minimum), a.size + 1):
        m = a[:R].mean()
        if a[:R].std(ddof=1) / np.sqrt(R) <= target * abs(m):
            return R
    return None


def run_particle(scene: Scene, *, realizations: int | None = None, progress: bool = True,
                 checkpoint_dir: Path | None = None) -> list:
    """One particle run per flow realization, seeds run.seed, run.seed + 1, ...

    With run.target_error > 0 the runs stop once alpha_inf over the realizations so far
    has a relative standard error at most run.target_error (`realizations_needed`; at
    least 3 runs, at most `realizations` or run.realizations): the runs made are the
    first ones of the full set, seed for seed."""
    import particle_model

    n = realizations or scene.run.realizations
    target = scene.run.target_error
    out, alphas = [], []
    for i in range(n):
        seed = scene.run.seed + i
        ckpt = None if checkpoint_dir is None else Path(checkpoint_dir) / f"particle_{seed}.ckpt"
        out.append(particle_model.run(scene, seed=seed, progress=progress, checkpoint=ckpt))
        if target > 0:
            alphas.append(_alpha(out[-1], scene))
            if i + 1 < n and realizations_needed(alphas, target) == i + 1:
                if progress:
                    a = np.asarray(alphas)
                    print(f"particle {scene.name}: alpha_inf {a.mean():.4g} ± "
                          f"{a.std(ddof=1) / np.sqrt(a.size):.2g} after {i + 1} of {n} "
                          f"realizations: within run.target_error = {target:g}, the rest "
                          f"skipped", flush=True)
                break
    return out


def _alpha(ds, scene: Scene) -> float:
    import warnings

    from compare import observables as ob

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ob.NotSteadyWarning)
        return ob.alpha_inf(ds, window=scene.run.window).value


def run_smoluchowski(scene: Scene):
    import smoluchowski_model

    return smoluchowski_model.solve(scene)


def run_models(scene: Scene, *, models: str, out_dir: Path, realizations: int | None = None,
               progress: bool = True) -> list[Path]:
    """Run `models` ("particle", "smoluchowski" or "both") and write netCDF files."""
    out_dir = Path(out_dir)
    paths = []
    tag = scene.content_hash()
    if models in ("particle", "both"):
        for ds in run_particle(scene, realizations=realizations, progress=progress,
                               checkpoint_dir=out_dir / "checkpoints"):
            seed = int(ds.attrs["seed"])
            paths.append(write_dataset(ds, out_dir / f"particle_{tag}_seed{seed}.nc"))
    if models in ("smoluchowski", "both"):
        ds = run_smoluchowski(scene)
        paths.append(write_dataset(ds, out_dir / f"smoluchowski_{tag}.nc"))
    return paths


def quick(scene: Scene, out_dir: Path, *, progress: bool = True) -> Path:
    """The main job: both models on the scene, the agreement table and the figures."""
    from reports import quick as quick_report

    return quick_report.main(out_dir, scene, progress=progress)
