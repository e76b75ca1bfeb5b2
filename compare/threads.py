"""One thread per process: the settings that pin Numba, OpenMP, OpenBLAS, MKL and XLA to a
single thread each.

Used where the parallelism is the processes themselves (the dask workers of a sweep or of
the paper study, one realization or solve each) and by the benchmarks, whose two sides must
run on the same number of threads. The variables take effect only in a process that has not
yet loaded numpy, Numba or jax: give `one_thread_env()` to a child process, or call
`pin_one_thread()` first thing in a program's entry point.

XLA is not held to one thread by any variable. `--xla_cpu_multi_thread_eigen=false` makes
only its Eigen matrix products single-threaded; the compiled loops themselves run on the CPU
client's intra-op pool (threads named `tf_XLAEigen`), which has one thread per core the
process may run on, and no XLA flag sizes it (`intra_op_parallelism_threads` is a
TensorFlow session option: in XLA_FLAGS, without `--`, it is passed over unread). Measured:
`integrate()` with a dense kernel at K = 1000 under these variables spread its work evenly
over two such threads on a 2-core machine. Only the CPU affinity sizes the pool:
`pin_one_core()`, before jax makes its first array, gives one thread
(reports/benchmarks/README.md#array-kernels-on-the-fast-path). A benchmark that claims one
thread pins its process so; the workers of a sweep are left free to use any core (pinned,
two workers might share one).
"""

from __future__ import annotations

import os

ONE_THREAD = {
    "NUMBA_NUM_THREADS": "1",
    "OMP_NUM_THREADS": "1",
    "OPENBLAS_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
    "XLA_FLAGS": "--xla_cpu_multi_thread_eigen=false",
}


def one_thread_env(base: dict | None = None) -> dict:
    """The environment `base` (default: this process's) with one thread for each library."""
    return {**(os.environ if base is None else base), **ONE_THREAD}


def pin_one_thread() -> None:
    """Set the one-thread variables in this process where the user has not set them."""
    for key, value in ONE_THREAD.items():
        os.environ.setdefault(key, value)


# how idle OpenMP threads wait (set by compare.jit where the user has not)
WAIT_KEYS = ("OMP_WAIT_POLICY", "GOMP_SPINCOUNT")


def pin_one_core() -> int | None:
    """Restrict this process, and the threads it starts from now on, to one of the cores it
    may run on (the lowest); returns it, or None where the platform has no CPU affinity.
    Call it before jax makes its first array: XLA sizes its thread pool then."""
    if not hasattr(os, "sched_setaffinity"):
        return None
    core = min(os.sched_getaffinity(0))
    os.sched_setaffinity(0, {core})
    return core


def affinity() -> str:
    """The cores this process may run on, for a benchmark page."""
    if not hasattr(os, "sched_getaffinity"):
        return "cores: unknown"
    cores = sorted(os.sched_getaffinity(0))
    return f"cores {','.join(map(str, cores))} of {os.cpu_count()}"


def thread_cpu() -> dict:
    """{thread id: (name, CPU seconds)} of this process's threads (Linux; {} elsewhere):
    which threads did a computation's work, whatever the machine's load."""
    out = {}
    try:
        tids = os.listdir("/proc/self/task")
    except OSError:
        return out
    tick = os.sysconf("SC_CLK_TCK")
    for tid in tids:
        try:
            with open(f"/proc/self/task/{tid}/stat") as f:
                stat = f.read()
        except OSError:
            continue
        name = stat[stat.index("(") + 1 : stat.rindex(")")]
        fields = stat[stat.rindex(")") + 2 :].split()
        out[tid] = (name, (int(fields[11]) + int(fields[12])) / tick)   # utime + stime
    return out


def busy_threads(before: dict, after: dict, share: float = 0.05) -> list:
    """[(name, CPU seconds)] of the threads that did at least `share` of the CPU time
    between two `thread_cpu()` readings, busiest first."""
    used = [(after[t][0], after[t][1] - before.get(t, ("", 0.0))[1]) for t in after]
    total = sum(c for _, c in used)
    return sorted(((n, c) for n, c in used if total > 0 and c >= share * total),
                  key=lambda nc: -nc[1])


def thread_settings() -> str:
    """The thread variables in effect here, for a benchmark page: `KEY=value` or `KEY unset`."""
    return ", ".join(f"{k}={os.environ[k]}" if k in os.environ else f"{k} unset"
                     for k in (*ONE_THREAD, *WAIT_KEYS))


__all__ = ["ONE_THREAD", "one_thread_env", "pin_one_thread", "pin_one_core", "affinity",
           "thread_cpu", "busy_threads", "thread_settings"]
