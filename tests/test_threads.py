"""One thread per process: the environment given to workers and benchmarks."""

from __future__ import annotations

import subprocess
import sys

from compare.base.threads import ONE_THREAD, one_thread_env, pin_one_thread, thread_settings


def test_the_environment_pins_every_library_and_keeps_the_rest():
    env = one_thread_env({"PATH": "/bin", "OMP_NUM_THREADS": "8"})
    assert env["PATH"] == "/bin"
    for key in ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS",
                "MKL_NUM_THREADS"):
        assert env[key] == "1"
    assert env["XLA_FLAGS"] == "--xla_cpu_multi_thread_eigen=false"


def test_pinning_keeps_what_the_user_set(monkeypatch):
    for key in ONE_THREAD:
        monkeypatch.delenv(key, raising=False)
    monkeypatch.setenv("OMP_NUM_THREADS", "4")
    pin_one_thread()
    assert thread_settings().startswith("NUMBA_NUM_THREADS=1, OMP_NUM_THREADS=4, ")


def test_a_child_with_the_environment_runs_numba_on_one_thread():
    out = subprocess.run([sys.executable, "-c", "import numba; print(numba.get_num_threads())"],
                         env=one_thread_env(), capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "1"


def test_threads_spin_briefly_only_where_each_has_a_free_core():
    from compare.base.threads import SPIN_IDLE, wait_policy

    spin = {"OMP_WAIT_POLICY": "PASSIVE", "GOMP_SPINCOUNT": str(SPIN_IDLE)}
    sleep = {"OMP_WAIT_POLICY": "PASSIVE"}
    assert wait_policy({}, cores=2, others=lambda: 0) == spin          # two idle cores
    assert wait_policy({}, cores=2, others=lambda: 1) == sleep         # one taken
    assert wait_policy({"NUMBA_NUM_THREADS": "2"}, cores=8, others=lambda: 6) == spin
    assert wait_policy({}, cores=4, others=lambda: None) == sleep      # load unknown

    def unasked():
        raise AssertionError("the machine is sampled only where several threads would wait")

    assert wait_policy({"NUMBA_NUM_THREADS": "1"}, cores=8, others=unasked) == sleep
    # what the user set wins, whole
    assert wait_policy({"OMP_WAIT_POLICY": "ACTIVE"}, cores=2, others=unasked) == {}
    assert wait_policy({"GOMP_SPINCOUNT": "10"}, cores=2, others=unasked) == {}


def test_importing_the_engine_sets_no_wait_setting_and_the_entry_point_does():
    """Importing compare.base.jit (Numba) or the engine leaves the environment alone; the entry
    point's set_wait_policy writes the choice where the user has set nothing, keeps the
    user's, and a child's one-thread environment leaves this process's choice out."""
    env = one_thread_env()
    env.pop("OMP_WAIT_POLICY", None)
    env.pop("GOMP_SPINCOUNT", None)     # this process's own choice, when it spins
    code = ("import os, compare.base.jit, particle_model; "
            "print([k for k in ('OMP_WAIT_POLICY', 'GOMP_SPINCOUNT') if k in os.environ]); "
            "from compare.base import threads; chosen = threads.set_wait_policy(); "
            "print(chosen == {k: os.environ[k] for k in chosen}, os.environ['OMP_WAIT_POLICY'],"
            " 'OMP_WAIT_POLICY' in threads.one_thread_env())")
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                         text=True, check=True).stdout.split("\n")
    assert out[0] == "[]"
    assert out[1].split() == ["True", "PASSIVE", "False"]
    env["OMP_WAIT_POLICY"] = "ACTIVE"
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                         text=True, check=True).stdout.split("\n")
    assert out[0] == "['OMP_WAIT_POLICY']"
    assert out[1].split() == ["True", "ACTIVE", "True"]


def test_importing_the_library_changes_no_setting():
    """Importing the models, the comparison, the command line and the report modules writes
    nothing into the environment, picks no matplotlib backend and leaves JAX's compilation
    cache off (JAX's 64-bit mode is the one setting made at import: smoluchowski_model)."""
    modules = ("compare.base.jit", "compare.cli", "compare.analysis.runner",
               "compare.analysis.calibrate", "compare.analysis.sweep", "particle_model",
               "smoluchowski_model", "reports.plots", "reports.figures", "reports.physics",
               "reports.scene_page", "reports.kernels", "reports.study",
               "reports.benchmarks.smoluchowski")
    # the libraries' own import-time settings (jax sets TF_CPP_MIN_LOG_LEVEL) come first
    code = ("import os, jax, matplotlib, numba, numpy; before = dict(os.environ); "
            f"[__import__(m) for m in {modules!r}]; "
            "print(sorted(set(os.environ.items()) ^ set(before.items()))); "
            "print(matplotlib.rcParams._get_backend_or_none()); "
            "print(jax.config.jax_compilation_cache_dir)")
    env = {k: v for k, v in one_thread_env().items()
           if k not in ("OMP_WAIT_POLICY", "GOMP_SPINCOUNT", "MPLBACKEND")
           and not k.startswith("JAX_")}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                         text=True, check=True).stdout.split("\n")
    assert out[:3] == ["[]", "None", "None"]


_XLA_POOL = ("import os, sys, jax, jax.numpy as jnp; "
             "from compare.base.threads import pin_one_core; "
             "core = pin_one_core() if sys.argv[1] == 'pin' else None; "
             "jax.jit(lambda a: jnp.sin(a).sum())(jnp.ones((100, 100))).block_until_ready(); "
             "print(sum(open(f'/proc/self/task/{t}/comm').read().strip() == 'tf_XLAEigen' "
             "for t in os.listdir('/proc/self/task')), len(os.sched_getaffinity(0)))")


def test_one_core_holds_xla_to_one_thread_where_the_variables_do_not():
    """XLA's intra-op pool (the threads that run compiled loops) has a thread per core the
    process may use, whatever XLA_FLAGS says; pinned to one core, it has one."""
    import os

    if not hasattr(os, "sched_setaffinity") or not os.path.isdir("/proc/self/task"):
        import pytest

        pytest.skip("needs Linux CPU affinity and /proc")
    run = [sys.executable, "-c", _XLA_POOL]
    pinned = subprocess.run(run + ["pin"], env=one_thread_env(), capture_output=True,
                            text=True, check=True).stdout.split()
    assert pinned == ["1", "1"]
    if len(os.sched_getaffinity(0)) > 1:
        free = subprocess.run(run + ["free"], env=one_thread_env(), capture_output=True,
                              text=True, check=True).stdout.split()
        assert int(free[0]) > 1
