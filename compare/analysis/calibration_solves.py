"""The mean-field solves of a calibration (`compare.analysis.calibrate`): each point's alpha_inf and
tau_inf with their derivatives in the fitted factors, remembered in memory and on disk, so
that an interrupted calibration resumes where it stopped."""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import numpy as np

from compare.base.errors import MassBeyondGrid, NotSteady, RunError
from compare.base.io import os_message, write_text

SOLVES_NAME = "calibration_solves.json"
SOLVES_FORMAT = 1


class Solves:
    """The mean field at each point for factor values theta, with its derivatives
    (`sensitivity`), remembered per theta (least_squares asks for residuals and Jacobian
    at the same point separately) and, with `path`, on disk: each solve is added to the
    file as it finishes (atomically), and a calibration run again after an interruption
    reads the solves it finished instead of repeating them (the fit asks for the same
    factors in the same order)."""

    def __init__(self, scenes, parameters, targets, progress, path: Path | None = None):
        self.scenes = scenes
        self.parameters = tuple(parameters)
        self.targets = tuple(targets)
        self.progress = progress
        self.cache: dict = {}
        self.evaluations = 0
        self.reused = 0
        self.failures: list = []
        self.path = None if path is None else Path(path)
        self.stored: dict = read_solves(self.path) if self.path is not None else {}

    def _key(self, scene) -> str:
        """A solve's name on disk: its scene (factors included) and what it differentiates."""
        return (f"{scene.content_hash()}:{','.join(self.parameters)}:"
                f"{','.join(self.targets)}")

    def __call__(self, theta, which):
        """(values [point, target], derivatives [point, target, parameter]) at theta for
        the points `which` (indices)."""
        from smoluchowski_model import SolverError
        from smoluchowski_model.sensitivity import sensitivity

        theta = tuple(float(v) for v in theta)
        vals = np.zeros((len(which), len(self.targets)))
        ders = np.zeros((len(which), len(self.targets), len(self.parameters)))
        for row, i in enumerate(which):
            key = (theta, int(i))
            if key not in self.cache:
                scene = self.scenes[i].updated(dict(zip(self.parameters, theta)))
                name = self._key(scene)
                if name in self.stored:
                    values, derivatives = self.stored[name]
                    self.cache[key] = (np.asarray(values, float),
                                       np.asarray(derivatives, float))
                    self.reused += 1
                    vals[row], ders[row] = self.cache[key]
                    continue
                try:
                    with warnings.catch_warnings():
                        warnings.simplefilter("ignore", RuntimeWarning)
                        ds = sensitivity(scene, list(self.parameters))
                except (NotSteady, MassBeyondGrid, SolverError) as exc:
                    # no steady state at these factors (runaway growth, mass past the
                    # grid, a solve that gave up): a trial step the fit must reject
                    self.failures.append(f"point {i} at factors {theta}: {exc}")
                    nan = np.full(len(self.targets), np.nan)
                    self.cache[key] = (nan, np.zeros((len(self.targets),
                                                      len(self.parameters))))
                else:
                    self.cache[key] = (np.array([float(ds[t]) for t in self.targets]),
                                       np.array([ds[f"d_{t}"].values for t in self.targets]))
                self.evaluations += 1
                self._store(name, *self.cache[key])
                if self.progress is not None:
                    self.progress(int(i), theta, self.cache[key][0])
            vals[row], ders[row] = self.cache[key]
        return vals, ders



    def _store(self, name: str, values, derivatives) -> None:
        if self.path is None:
            return
        self.stored[name] = ([float(v) for v in values],
                             [[float(d) for d in row] for row in derivatives])
        try:
            write_text(self.path, json.dumps({"format": SOLVES_FORMAT,
                                              "solves": self.stored}))
        except OSError as exc:
            raise RunError(os_message(exc, f"writing {self.path}")) from None


def read_solves(path: Path) -> dict:
    """The solves a `Solves` file holds ({} where there is none, or one of another format)."""
    try:
        data = json.loads(Path(path).read_text())
    except FileNotFoundError:
        return {}
    except (OSError, ValueError) as exc:
        raise RunError(f"the calibration's solves {path} cannot be read ({exc}): delete it "
                       f"(rm '{path}') to solve again") from None
    if not isinstance(data, dict) or data.get("format") != SOLVES_FORMAT:
        return {}
    return dict(data.get("solves", {}))
