"""Checkpoints of a particle run: one .npz file, written atomically (temp file + rename).

The file holds the state at a step boundary (x, v, a for every slot, the OU amplitudes), the
contact-search state (candidate list and drifts since its build), the step index and every
tally; the per-step random streams are re-derived
from (seed, step), so a resumed run continues bit for bit. A format tag and version, the
scene hash, the seed, the time grid and a SHA-256 digest of the arrays guard against
resuming from a corrupt file or from another run's.
"""

from __future__ import annotations

import hashlib
import json
import zipfile
from pathlib import Path

import numpy as np

from compare.base.io import atomic_open

from . import cells, neighbours
from .tallies import PairTally, Tallies

__all__ = ["CheckpointError", "StaleCheckpoint", "save", "load", "FORMAT", "FORMAT_VERSION"]

FORMAT = "particle_model.checkpoint"
FORMAT_VERSION = 5  # bump with every change of the array layout below
# older versions also read: 4 lacks the listed pairs' distances (nb_gap), so a run resumed
# from it tests every listed pair until its next build (the same contacts, at more cost)
OLDER_READ = (4,)
SINCE = {"nb_gap": 5}   # arrays required from a version on
KEYS = ("x", "v", "a", "v_hat", "acc_e", "xref", "dyn", "dyn_list", "nb_start", "nb_zkey",
        "nb_pairs_i", "nb_pairs_j", "nb_R", "count", "exposure", "last", "breakups",
        "fragments_per_event", "collision_keys", "collision_counts", "fragment_keys",
        "fragment_counts", "record_steps", "record_n", "snapshot_steps", "snapshot_lengths",
        "snapshot_sizes", "snapshot_counts", "exposure_from", "fam", "sibling_undone")
# pair tallies kept as (keys, counts): the run's own and, once the averaging window has
# started, their values at its start (prefix "window_")
PAIRS = Tallies.PAIRS


class CheckpointError(RuntimeError):
    """A checkpoint file is corrupt, of another format, or of another run."""


class StaleCheckpoint(CheckpointError):
    """A sound checkpoint of another engine version, scene, seed or time grid: to be
    replaced by a fresh run, not a damaged file."""


def _time_grid_dict(tg) -> dict:
    """The time grid as stored (under the key \"plan\", the name of earlier versions)."""
    return dict(h=tg.h, n_steps=tg.n_steps, output_stride=tg.output_stride,
                snapshot_stride=tg.snapshot_stride, average_from=tg.average_from)


def content_digest(arrays: dict) -> str:
    sha = hashlib.sha256()
    for key in sorted(arrays):
        arr = np.ascontiguousarray(arrays[key])
        sha.update(key.encode())
        sha.update(str(arr.dtype).encode())
        sha.update(str(arr.shape).encode())
        sha.update(arr.tobytes())
    return sha.hexdigest()


def save(sim, path) -> Path:
    """Write the state and tallies of `sim` (at a step boundary) to path, atomically."""
    path = Path(path)
    tal = sim.tallies
    tal.collisions.compact()
    tal.breakup_fragments.compact()
    K = tal.a_max + 1
    snap_sizes = [s for s, _ in tal.snapshots]
    snap_counts = [c for _, c in tal.snapshots]
    n = sim.n
    arrays = {
        "x": sim.x[:n].copy(), "v": sim.v[:n].copy(), "a": sim.a[:n].copy(),
        "v_hat": sim.v_hat.copy(),
        # contact-search state: the candidate list of the last build and the drifts since
        "acc_e": sim.acc_e[:n].copy(), "xref": sim.xref[:n].copy(),
        "dyn": sim.dyn[:n].copy(), "dyn_list": sim.dyn_list[:sim.n_dyn].copy(),
        "nb_start": sim.nb.start, "nb_zkey": sim.nb.zkey, "nb_pairs_i": sim.nb.pairs_i,
        "nb_pairs_j": sim.nb.pairs_j, "nb_R": sim.nb.R, "nb_gap": sim.nb.gap,
        "count": tal.count[:K].copy(), "exposure": tal.exposure[:K].copy(),
        "last": tal.last[:K].copy(), "breakups": tal.breakups[:K].copy(),
        "fragments_per_event": tal.fragments_per_event[:K].copy(),
        "collision_keys": tal.collisions.keys, "collision_counts": tal.collisions.counts,
        "fragment_keys": tal.breakup_fragments.keys,
        "fragment_counts": tal.breakup_fragments.counts,
        "record_steps": np.asarray(tal.record_steps, np.int64),
        "record_n": np.asarray(tal.record_n, np.int64),
        "snapshot_steps": np.asarray(tal.snapshot_steps, np.int64),
        "snapshot_lengths": np.asarray([len(s) for s in snap_sizes], np.int64),
        "snapshot_sizes": (np.concatenate(snap_sizes) if snap_sizes
                           else np.zeros(0, np.int64)).astype(np.int64),
        "snapshot_counts": (np.concatenate(snap_counts) if snap_counts
                            else np.zeros(0, np.int64)).astype(np.int64),
        "exposure_from": (tal.exposure_from[:K].copy() if tal.exposure_from is not None
                          else np.zeros(0)),
        "fam": sim.fam[:, :n].copy(), "sibling_undone": tal.sibling_undone[:K].copy(),
    }
    for name in PAIRS[2:]:
        pt = getattr(tal, name).copy()
        arrays[name + "_keys"], arrays[name + "_counts"] = pt.keys, pt.counts
    if tal.window is not None:
        for name in PAIRS:
            arrays["window_" + name + "_keys"] = tal.window[name].keys
            arrays["window_" + name + "_counts"] = tal.window[name].counts
        for name in Tallies.SIZED:
            arrays["window_" + name] = tal.window[name][:K].copy()
    meta = dict(format=FORMAT, version=FORMAT_VERSION, scene_hash=sim.scene.content_hash(),
                scene=sim.scene.to_json(), seed=sim.seed, plan=_time_grid_dict(sim.time_grid),
                step=sim.step, done=sim.done, n=n, n_live=sim.n_live, n_dyn=sim.n_dyn,
                a_max=tal.a_max, fam_next=sim.fam_next,
                counters=sim.counters,
                nb=dict(nc=sim.nb.grid.nc, R_cut=sim.nb.grid.R_cut, life=sim.nb.grid.life,
                        n_build=sim.nb.n_build, first_big=sim.nb.first_big, P=sim.nb.P,
                        steps=sim.nb.steps, pair_cap=sim.nb.pair_cap),
                has_exposure_from=tal.exposure_from is not None, digest=content_digest(arrays))
    arrays["meta"] = np.array(json.dumps(meta))
    with atomic_open(path, "wb") as fh:
        np.savez(fh, **arrays)
    return path


def load(path, sim) -> None:
    """Restore `sim` (a fresh Simulation of the same scene, seed and time grid) from path."""
    path = Path(path)
    try:
        loaded = np.load(path, allow_pickle=False)
        if not isinstance(loaded, np.lib.npyio.NpzFile):
            raise ValueError("a single array, not an archive of arrays")
        with loaded as f:
            arrays = {key: f[key] for key in f.files}
        meta = json.loads(str(arrays.pop("meta")))
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile,
            json.JSONDecodeError) as exc:
        raise CheckpointError(f"checkpoint {path} is corrupt or not a checkpoint: "
                              f"{exc}") from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise CheckpointError(f"checkpoint {path} is not a {FORMAT} file")
    version = meta.get("version")
    reads = (FORMAT_VERSION, *OLDER_READ)
    if version not in reads:
        raise StaleCheckpoint(f"checkpoint {path} has format version {version}; this engine "
                              f"reads versions {', '.join(map(str, reads))}")
    needed = set(KEYS) | {k for k, since in SINCE.items() if version >= since}
    missing = sorted(needed - set(arrays))
    if missing:
        raise CheckpointError(f"checkpoint {path} lacks the arrays {', '.join(missing)}: it "
                              f"was not written by this engine")
    if meta.get("digest") != content_digest(arrays):
        raise CheckpointError(f"checkpoint {path} is corrupt: its arrays do not match "
                              f"their digest")
    if meta["scene_hash"] != sim.scene.content_hash():
        raise StaleCheckpoint(f"checkpoint {path} belongs to another scene (hash "
                              f"{meta['scene_hash']}, this run {sim.scene.content_hash()})")
    if meta["seed"] != sim.seed:
        raise StaleCheckpoint(f"checkpoint {path} belongs to seed {meta['seed']}, not "
                              f"{sim.seed}")
    if meta["plan"] != _time_grid_dict(sim.time_grid):
        raise StaleCheckpoint(f"checkpoint {path} was written for another time grid "
                              f"{meta['plan']} (this run {_time_grid_dict(sim.time_grid)}): "
                              f"t_end, average_from and snapshot_interval must match")
    n, K = int(meta["n"]), int(meta["a_max"]) + 1
    sim.n = n
    sim.n_live = int(meta["n_live"])
    sim.x[:n] = arrays["x"]
    sim.v[:n] = arrays["v"]
    sim.a[:n] = arrays["a"]
    sim.acc_e[:n] = arrays["acc_e"]
    sim.xref[:n] = arrays["xref"]
    sim.dyn[:] = 0
    sim.dyn[:n] = arrays["dyn"]
    sim.n_dyn = int(meta["n_dyn"])
    sim.dyn_list[:sim.n_dyn] = arrays["dyn_list"]
    g = meta["nb"]
    sim.nb = neighbours.NeighbourList(
        grid=cells.ColumnGrid(nc=int(g["nc"]), R_cut=float(g["R_cut"]), L=sim.L,
                              life=int(g["life"])),
        start=arrays["nb_start"].copy(), zkey=arrays["nb_zkey"].copy(),
        n_build=int(g["n_build"]), first_big=int(g["first_big"]),
        pairs_i=arrays["nb_pairs_i"].copy(), pairs_j=arrays["nb_pairs_j"].copy(),
        R=arrays["nb_R"].copy(), gap=arrays["nb_gap"].copy() if "nb_gap" in arrays else None,
        P=float(g["P"]), steps=int(g["steps"]), capacity=sim.x.shape[0],
        pair_cap=int(g["pair_cap"]))
    sim.counters.update({k: int(v) for k, v in meta["counters"].items()})
    sim.v_hat = arrays["v_hat"].copy()
    sim.step = int(meta["step"])
    sim.done = bool(meta["done"])
    tal = Tallies.start(sim.N0, 1)
    for name in ("count", "exposure", "last", "breakups", "fragments_per_event"):
        getattr(tal, name)[:] = 0
        getattr(tal, name)[:K] = arrays[name]
    tal.collisions = PairTally(sim.N0 + 1, arrays["collision_keys"],
                               arrays["collision_counts"])
    tal.breakup_fragments = PairTally(sim.N0 + 1, arrays["fragment_keys"],
                                      arrays["fragment_counts"])
    tal.record_steps = arrays["record_steps"].tolist()
    tal.record_n = arrays["record_n"].tolist()
    tal.snapshot_steps = arrays["snapshot_steps"].tolist()
    ends = np.cumsum(arrays["snapshot_lengths"])
    starts = ends - arrays["snapshot_lengths"]
    tal.snapshots = [(arrays["snapshot_sizes"][s:e].copy(), arrays["snapshot_counts"][s:e].copy())
                     for s, e in zip(starts, ends)]
    if meta["has_exposure_from"]:
        tal.exposure_from = np.zeros(sim.N0 + 1)
        tal.exposure_from[:K] = arrays["exposure_from"]
    for name in PAIRS[2:]:
        setattr(tal, name, PairTally(sim.N0 + 1, arrays[name + "_keys"],
                                     arrays[name + "_counts"]))
    tal.sibling_undone[:K] = arrays["sibling_undone"]
    if "window_breakups" in arrays:
        tal.window = {name: PairTally(sim.N0 + 1, arrays["window_" + name + "_keys"],
                                      arrays["window_" + name + "_counts"]) for name in PAIRS}
        for name in Tallies.SIZED:
            full = np.zeros(sim.N0 + 1, np.int64)
            full[:K] = arrays["window_" + name]
            tal.window[name] = full
    sim.fam[:, :n] = arrays["fam"]
    sim.fam_next = int(meta["fam_next"])
    tal.a_max = K - 1
    sim.tallies = tal
