"""One thread per process: the environment given to workers and benchmarks."""

from __future__ import annotations

import subprocess
import sys

from compare.threads import ONE_THREAD, one_thread_env, pin_one_thread, thread_settings


def test_the_environment_pins_every_library_and_keeps_the_rest():
    env = one_thread_env({"PATH": "/bin", "OMP_NUM_THREADS": "8"})
    assert env["PATH"] == "/bin"
    for key in ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS",
                "MKL_NUM_THREADS"):
        assert env[key] == "1"
    assert "intra_op_parallelism_threads=1" in env["XLA_FLAGS"]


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
