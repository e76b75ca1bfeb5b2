"""`run`: one particle simulation of a scene, as an xarray Dataset (`realization.run`, the
one loop every caller runs a realization with)."""

from __future__ import annotations

from .engine import Skips
from .realization import run

__all__ = ["run", "Skips"]
