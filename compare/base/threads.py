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
- One core for XLA (`pin_one_core`) and which threads did the work (`affinity`,
  `thread_cpu`, `busy_threads`).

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
import time

ONE_THREAD = {
    "NUMBA_NUM_THREADS": "1",
    "OMP_NUM_THREADS": "1",
    "OPENBLAS_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
    "XLA_FLAGS": "--xla_cpu_multi_thread_eigen=false",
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


__all__ = ["affinity", "busy_threads", "cores", "ONE_THREAD", "one_thread_env",
           "pin_one_core", "pin_one_thread", "runnable_others", "set_wait_policy",
           "SPIN_IDLE", "thread_cpu", "thread_settings", "wait_policy", "WAIT_KEYS"]
