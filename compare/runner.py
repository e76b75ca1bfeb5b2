"""Running the models on a scene and writing their results with the scene attached."""

from __future__ import annotations

from pathlib import Path

from compare.io import write_dataset
from compare.scene import Scene


def run_particle(scene: Scene, *, realizations: int | None = None, progress: bool = True,
                 checkpoint_dir: Path | None = None) -> list:
    """One particle run per flow realization, seeds run.seed, run.seed + 1, ..."""
    import particle_model

    n = realizations or scene.run.realizations
    out = []
    for i in range(n):
        seed = scene.run.seed + i
        ckpt = None if checkpoint_dir is None else Path(checkpoint_dir) / f"particle_{seed}.ckpt"
        out.append(particle_model.run(scene, seed=seed, progress=progress, checkpoint=ckpt))
    return out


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
