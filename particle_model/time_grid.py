"""A particle run's time grid: steps of h = run.dt, the output, snapshot and averaging steps
on it."""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["TimeGrid", "whole_steps"]


def whole_steps(length: float, h: float, what: str) -> int:
    """The number of steps h in `length`; ValueError naming `what` unless it is whole."""
    k = int(round(length / h))
    if k < 1 or abs(k * h - length) > 1e-9 * max(length, h):
        raise ValueError(f"{what} = {length!r} is not a whole number of steps run.dt = {h!r}")
    return k


@dataclass(frozen=True)
class TimeGrid:
    """The run's time grid, in steps of h = run.dt."""

    h: float
    n_steps: int
    output_stride: int
    snapshot_stride: int
    average_from: int

    @classmethod
    def from_scene(cls, scene, *, t_end=None, average_from=None, snapshot_interval=None):
        h = scene.run.dt
        t_end = scene.run.t_end if t_end is None else float(t_end)
        n_steps = whole_steps(t_end, h, "t_end")
        out = whole_steps(scene.run.output_interval, h, "run.output_interval")
        if snapshot_interval is None:
            snap = max(out, int(round(n_steps / 20 / out)) * out)
        else:
            snap = whole_steps(snapshot_interval, h, "snapshot_interval")
        if average_from is None:
            avg = n_steps // 2
        else:
            avg = int(round(float(average_from) / h))
            if not 0 <= avg < n_steps:
                raise ValueError(f"average_from = {average_from!r} is out of range: must be in "
                                 f"[0, t_end = {t_end!r})")
        return cls(h=h, n_steps=n_steps, output_stride=out, snapshot_stride=snap,
                   average_from=avg)

    @property
    def t_end(self) -> float:
        return self.n_steps * self.h
