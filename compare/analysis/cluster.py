"""Running many calls at once: in this process, on a local dask cluster of single-threaded
workers (one per core), or on an existing cluster at a scheduler's address. The sweeps and
the study hand their points to `compute`."""

from __future__ import annotations

import os

from compare.base.threads import ONE_THREAD

__all__ = ["compute", "LOCAL_CLUSTER_CONFIG", "CAUGHT", "configure_worker"]


# Two of dask's defaults cost a local cluster's workers time the points need. Its
# MALLOC_TRIM_THRESHOLD_ = 65536 (memory handed back to the OS) also fixes glibc's mmap
# threshold at 128 KiB, so the engine's large temporary arrays are mapped, faulted in and
# unmapped afresh at every step: 38 000 page faults a second in a paper run, which took
# 1.16x the CPU time of the same run without it (reports/benchmarks/README.md). Its statistical
# profiler wakes every 10 ms and takes the GIL from the run: about 5 % of a core per worker.
# Neither serves runs of minutes each. Nor do the event loops' fast timers (a tick every
# 20 ms, system and memory monitors every 0.5 and 0.1 s, work stealing every 0.1 s): with
# them the local cluster's own process took 4-5.4 % of a core while two workers ran, 0.8 %
# with the slower ones below (a worker's memory limit is still checked every second).
# A cluster at `--scheduler` keeps its own settings.
LOCAL_CLUSTER_CONFIG = {"distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None,
                        "distributed.worker.profile.enabled": False,
                        "distributed.admin.tick.interval": "1s",
                        "distributed.admin.system-monitor.interval": "5s",
                        "distributed.worker.memory.monitor-interval": "1s",
                        "distributed.scheduler.work-stealing": False}


def _client(scheduler: str | None, workers: int | None):
    import dask
    from dask.distributed import Client, LocalCluster

    if scheduler:
        return Client(scheduler), None
    n = workers or len(os.sched_getaffinity(0))
    # one thread per worker and per numba/jax: the points themselves are the parallelism
    with dask.config.set(LOCAL_CLUSTER_CONFIG):
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                               dashboard_address=None, env=dict(ONE_THREAD))
    return Client(cluster), cluster


CAUGHT = (RuntimeError, ValueError, FloatingPointError)  # a point's own failure, reported


def configure_worker() -> None:
    """What an entry point sets, made on each dask worker before its first task: the mean
    field's compilation cache (the workers' threads are pinned by their environment)."""
    from smoluchowski_model.cache import enable_compilation_cache

    enable_compilation_cache()


def compute(fn, calls: list[tuple], *, keys: list[str] | None = None,
            scheduler: str | None = None, workers: int | None = None, local: bool = False,
            caught: tuple = CAUGHT):
    """fn(*args) for every args in `calls`, yielding (index, result, exception) as each
    finishes: in this process (`local`; an exception other than `caught` propagates), on a
    local cluster, or on the cluster at `scheduler`. The calls start in the order given
    (earlier ones have the higher dask priority). No cluster is started for no calls."""
    if not calls:
        return
    if local:
        for i, args in enumerate(calls):
            try:
                yield i, fn(*args), None
            except caught as exc:
                yield i, None, exc
        return
    from dask.distributed import as_completed

    client, cluster = _client(scheduler, workers)
    try:
        client.run(configure_worker)
        futures = {client.submit(fn, *args, pure=False, priority=len(calls) - i,
                                 **({"key": keys[i]} if keys else {})): i
                   for i, args in enumerate(calls)}
        for fut in as_completed(list(futures)):
            exc = fut.exception()
            result = None if exc is not None else fut.result()
            fut.release()  # the result is here now: the cluster need not hold it
            yield futures[fut], result, exc
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
