"""`run`: one particle simulation of a scene, as an xarray Dataset."""

from __future__ import annotations

import time
from pathlib import Path

import xarray as xr

from . import checkpoint as ckpt
from .engine import Simulation, Skips
from .output import to_dataset

__all__ = ["run", "Skips"]


def run(scene, *, seed=None, t_end=None, progress=False, checkpoint=None, average_from=None,
        snapshot_interval=None, checkpoint_every: float = 300.0, skips: Skips = Skips(),
        initial="uniform") -> xr.Dataset:
    """Run the particle model on `scene` and return its Dataset (`output.to_dataset`).

    seed: flow realization and every other random draw (default scene.run.seed);
    t_end: run length in tau_f (default scene.run.t_end; a whole number of steps run.dt);
    progress: show a tqdm progress bar;
    checkpoint: path of a checkpoint file: resumed from when it exists (and belongs to this
        scene, seed and time grid; `CheckpointError` otherwise), written every `checkpoint_every`
        seconds of wall time and at the end; the result is identical to an uninterrupted run;
    average_from: start of the window of the time-averaged size distribution (default
        t_end / 2); snapshot_interval: spacing of the size snapshots (default about t_end/20,
        a multiple of run.output_interval);
    skips: the work the engine may skip (`Skips`: all on; off costs time, changes nothing);
    initial: "uniform", "separated" (no overlaps) or arrays x, a (, v) (`Simulation`).
    """
    sim = Simulation(scene, seed=seed, t_end=t_end, average_from=average_from,
                     snapshot_interval=snapshot_interval, skips=skips, initial=initial)
    path = Path(checkpoint) if checkpoint is not None else None
    if path is not None and path.exists():
        ckpt.load(path, sim)
    bar = None
    if progress:
        from compare.progress import bar as progress_bar

        bar = progress_bar(sim.time_grid.n_steps, initial=sim.step, unit="step",
                           desc=f"particle {scene.name}")
    last_save = [time.monotonic()]

    def on_step(s):
        if bar is not None and s.step % max(1, s.time_grid.output_stride) == 0:
            bar.set_postfix(N=s.n_live, mean_size=f"{s.N0 / s.n_live:.3g}", refresh=False)
        if path is not None and time.monotonic() - last_save[0] >= checkpoint_every:
            ckpt.save(s, path)
            last_save[0] = time.monotonic()

    try:
        sim.advance(progress=bar, on_step=on_step)
    finally:
        if bar is not None:
            bar.close()
    if path is not None:
        ckpt.save(sim, path)
    return to_dataset(sim)
