"""The default thread count follows the cores other processes leave free."""

import os
import subprocess
import sys

import numba
import pytest

from particle_lattice import threads


def test_a_spinning_process_counts_as_one_busy_core():
    spinner = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    try:
        busy = threads.busy_cores(0.3)
    finally:
        spinner.kill()
        spinner.wait()
    if busy != busy:
        pytest.skip("no /proc/stat on this platform")
    assert busy > 0.6


def test_choose_threads_leaves_the_busy_core_alone(monkeypatch):
    monkeypatch.setattr(threads, "busy_cores", lambda seconds=0.05: 1.0)
    monkeypatch.delenv("PLM_NUM_THREADS", raising=False)
    before = numba.get_num_threads()
    try:
        n = threads.choose_threads()
        assert n == max(1, numba.config.NUMBA_NUM_THREADS - 1)
        assert numba.get_num_threads() == n
        monkeypatch.setattr(threads, "busy_cores", lambda seconds=0.05: 0.1)
        assert threads.choose_threads() == numba.config.NUMBA_NUM_THREADS
    finally:
        numba.set_num_threads(before)


def test_the_environment_overrides_and_is_validated():
    env = dict(os.environ, PLM_NUM_THREADS="1")
    out = subprocess.run(
        [sys.executable, "-c", "import particle_lattice as p, numba; print(p.THREADS)"],
        env=env, capture_output=True, text=True, check=True,
    )  # fmt: skip
    assert out.stdout.strip() == "1"
    env["PLM_NUM_THREADS"] = "zero"
    bad = subprocess.run([sys.executable, "-c", "import particle_lattice"], env=env,
                         capture_output=True, text=True)  # fmt: skip
    assert bad.returncode != 0
    assert "PLM_NUM_THREADS must be an integer >= 1" in bad.stderr
