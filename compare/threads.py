"""Thread settings, made by the entry points (the `compare` command line, the benchmarks,
the paper study, the test suite), never at import.

- One thread per process (`ONE_THREAD`): the settings that pin Numba, OpenMP, OpenBLAS, MKL
  and XLA to a single thread each. Used where the parallelism is the processes themselves
  (the dask workers of a sweep or of the paper study, one realization or solve each) and by
  the benchmarks, whose two sides must run on the same number of threads. The variables
  take effect only in a process that has not yet loaded numpy, Numba or jax: give
  `one_thread_env()` to a child process, or call `pin_one_thread()` first thing in a
  program's entry point.
- How idle OpenMP threads wait (`set_wait_policy`, `wait_policy`).
"""

from __future__ import annotations

import os
import time

ONE_THREAD = {
    "NUMBA_NUM_THREADS": "1",
    "OMP_NUM_THREADS": "1",
    "OPENBLAS_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
    "XLA_FLAGS": "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1",
}


def one_thread_env(base: dict | None = None) -> dict:
    """The environment `base` (default: this process's, less the wait settings that
    `set_wait_policy` chose here, which a child would take for the user's) with one thread
    for each library."""
    if base is None:
        base = {k: v for k, v in os.environ.items() if k not in _CHOSEN_HERE}
    return {**base, **ONE_THREAD}


def pin_one_thread() -> None:
    """Set the one-thread variables in this process where the user has not set them."""
    for key, value in ONE_THREAD.items():
        os.environ.setdefault(key, value)


# GNU OpenMP (Numba's default threading layer here) lets idle threads spin for work. On a
# shared machine a spinning thread holds a core another process needs, and every parallel
# region then waits for a descheduled thread: about 4x slower on two busy cores. So idle
# threads sleep (OMP_WAIT_POLICY=PASSIVE) unless every thread has a free core: then they spin
# SPIN_IDLE rounds (about a millisecond) before sleeping, so that the next parallel region of
# the step, microseconds later, finds them awake instead of paying a wake-up each (a steady
# window of a `paper` run on two idle cores: 0.6x of one thread sleeping, 1.0-1.1x spinning;
# reports/benchmarks/README.md). A value set by the user wins. OpenMP reads them when its
# layer starts (the first parallel kernel), so an entry point sets them before that.
WAIT_KEYS = ("OMP_WAIT_POLICY", "GOMP_SPINCOUNT")
SPIN_IDLE = 1_000_000
_CHOSEN_HERE: set = set()     # the wait settings set_wait_policy wrote into this process


def runnable_others(samples: int = 3) -> int | None:
    """Tasks runnable on the machine now besides this process (the median of a few reads of
    /proc/loadavg's running count, 5 ms apart); None where that is unknown."""
    counts = []
    try:
        for k in range(samples):
            with open("/proc/loadavg") as fh:
                counts.append(int(fh.read().split()[3].split("/")[0]) - 1)
            if k + 1 < samples:
                time.sleep(0.005)
    except (OSError, ValueError, IndexError):
        return None
    return sorted(counts)[len(counts) // 2]


def wait_policy(env, cores: int, others=runnable_others) -> dict:
    """The OpenMP wait settings to add to `env` (none where the user set either): spin
    briefly when each of the Numba threads has a core nobody else is running on. others()
    gives the tasks running beside (None: unknown); asked only where several threads would
    wait."""
    if any(k in env for k in WAIT_KEYS):
        return {}
    try:
        threads = int(env.get("NUMBA_NUM_THREADS", cores))
    except ValueError:
        threads = cores
    if threads > 1:
        busy = others()
        if busy is not None and busy + threads <= cores:
            return {"OMP_WAIT_POLICY": "PASSIVE", "GOMP_SPINCOUNT": str(SPIN_IDLE)}
    return {"OMP_WAIT_POLICY": "PASSIVE"}


def cores() -> int:
    """The cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def set_wait_policy() -> dict:
    """Write `wait_policy`'s settings into this process's environment where the user has set
    neither (first thing in an entry point, before the first parallel kernel), and return
    them. `one_thread_env` leaves them out of a child's environment, so that the child,
    whose threads and machine differ, chooses its own."""
    if _CHOSEN_HERE:
        return {k: os.environ[k] for k in _CHOSEN_HERE if k in os.environ}
    chosen = wait_policy(os.environ, cores())
    os.environ.update(chosen)
    _CHOSEN_HERE.update(chosen)
    return chosen


def thread_settings() -> str:
    """The thread variables in effect here, for a benchmark page: `KEY=value` or `KEY unset`."""
    return ", ".join(f"{k}={os.environ[k]}" if k in os.environ else f"{k} unset"
                     for k in (*ONE_THREAD, *WAIT_KEYS))


__all__ = ["cores", "ONE_THREAD", "one_thread_env", "pin_one_thread", "runnable_others",
           "set_wait_policy", "SPIN_IDLE", "thread_settings", "wait_policy", "WAIT_KEYS"]
