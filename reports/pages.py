"""Markdown report pages that say where every number came from."""

from __future__ import annotations

import datetime as _dt
import platform
import subprocess
from importlib import metadata
from pathlib import Path

from compare.base.io import write_text

PACKAGES = ("numpy", "numba", "scipy", "jax", "diffrax", "xarray", "dask")


def git_version() -> str:
    """The commit the report was made from (with '-dirty' for uncommitted changes)."""
    try:
        top = Path(__file__).resolve().parents[1]
        rev = subprocess.run(["git", "-C", str(top), "describe", "--always", "--dirty"],
                             capture_output=True, text=True, timeout=5)
        return rev.stdout.strip() or "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def versions() -> dict[str, str]:
    out = {"project": git_version(), "python": platform.python_version()}
    for name in PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "absent"
    return out


def scene_argument(scene, out_dir: Path) -> str:
    """The scene as the argument of a regenerate command: its name where it is a shipped
    scene unchanged, else a copy written into out_dir (scene_<hash>.toml), so that the
    command loads this very scene however it was made (a user's file, --set changes)."""
    from compare.base.scene import SceneError, load_scene, scene_names

    if scene.name in scene_names():
        try:
            if load_scene(scene.name) == scene:
                return scene.name
        except SceneError:
            pass
    return str(scene.save(Path(out_dir) / f"scene_{scene.content_hash()}.toml"))


def provenance(scene=None, *, command: str, seeds=None) -> list[str]:
    """Lines naming the scene, seeds, versions and the command that regenerates the page."""
    lines = ["## Provenance", "", f"- regenerate: `{command}`",
             f"- generated: {_dt.datetime.now(_dt.timezone.utc).isoformat(timespec='seconds')}"]
    if scene is not None:
        lines.append(f"- scene: `{scene.name}` (hash `{scene.content_hash()}`)")
    if seeds is not None:
        lines.append(f"- seeds: {', '.join(str(s) for s in seeds)}")
    lines.append("- versions: " + ", ".join(f"{k} {v}" for k, v in versions().items()))
    lines.append(f"- machine: {platform.machine()}, {_cpu_count()} cores")
    return lines


def _cpu_count() -> int:
    import os

    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()


def write_page(path: Path, title: str, body: list[str], footer: list[str],
               scene=None) -> Path:
    """Write a Markdown page atomically; optionally append the scene as TOML."""
    lines = [f"# {title}", "", *body, "", *footer]
    if scene is not None:
        lines += ["", "## Scene", "", "```toml", scene.to_toml().rstrip(), "```"]
    return write_text(path, "\n".join(lines) + "\n")
