"""Pages and figures built on the comparison (`compare report NAME`; `registry` lists them).

`scene_page` (the main job: any scene's agreement page; `compare report quick` is the quick
scene's), `paper` and `fig2`..`fig9` (the paper's
figures with both models), `study` (the paper's study at its own scale, kept as data in
reports/paper/), `physics` (a scene's shared physics), `kernels`, `measured_paper`, and
`benchmarks` (run time against error). Modules starting with `_` are this package's own
helpers.
"""
