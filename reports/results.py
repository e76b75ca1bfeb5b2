"""Results behind the reports: run what is missing (cached by scene hash), load the rest."""

from __future__ import annotations

from pathlib import Path

from compare.analysis.comparison import SceneComparison, compare_scene
from compare.analysis.sweep import DEFAULT_ROOT, load_results, run_tasks, tasks_for
from compare.base.scene import Scene


def comparisons(scenes: list[Scene], *, root: Path | None = None,
                realizations: int | None = None, scheduler: str | None = None,
                workers: int | None = None, local: bool = False, progress: bool = True,
                desc: str = "points") -> list[SceneComparison | None]:
    """Both models on every scene, compared; points already on disk are reused."""
    root = Path(root) if root else DEFAULT_ROOT
    tasks = []
    for scene in scenes:
        tasks += tasks_for(scene, root / "points", realizations=realizations)
    run_tasks(tasks, scheduler=scheduler, workers=workers, local=local, progress=progress,
              desc=desc)
    results = load_results(tasks)
    out = []
    for scene in scenes:
        entry = results[scene.content_hash()]
        # a scene whose particle runs failed has no comparison (None); the reports skip it
        out.append(compare_scene(scene, entry["particle"], entry.get("smoluchowski"))
                   if entry["particle"] else None)
    return out
