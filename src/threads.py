"""How many numba threads to use: the cores that are actually free.

Every parallel loop of the step ends in a barrier; on a machine where another process holds a
core, a second thread is descheduled at random and each barrier waits for it: a 2-thread step
can then run several times slower than a 1-thread one. So when `particle_lattice` is imported
it counts the cores other processes keep busy (a short look at ``/proc/stat``, less this
process's own CPU time) and sets numba's thread count to the cores left, at least one
(`choose_threads`).

Overrides: ``PLM_NUM_THREADS=N`` sets N threads (no measurement); ``NUMBA_NUM_THREADS`` caps
numba itself; `numba.set_num_threads` later changes it for the calling thread, as the
benchmarks do. Off Linux (no ``/proc/stat``) numba's default is kept.
"""

from __future__ import annotations

import os
import time

import numba

__all__ = ["busy_cores", "choose_threads"]

#: How long `busy_cores` looks at the machine [s].
SAMPLE_SECONDS = 0.05
#: Cores counted busy when other processes use more than this fraction of one.
BUSY_FRACTION = 0.5


def _stat() -> tuple[float, float]:
    """(busy CPU seconds of the whole machine, CPU seconds of this process)."""
    with open("/proc/stat", encoding="ascii") as fh:
        fields = [int(v) for v in fh.readline().split()[1:8]]
    busy = sum(fields) - fields[3] - fields[4]  # minus idle and iowait
    t = os.times()
    return busy / os.sysconf("SC_CLK_TCK"), t.user + t.system


def busy_cores(seconds: float = SAMPLE_SECONDS) -> float:
    """Cores kept busy by other processes over the next ``seconds`` [cores] (NaN off Linux)."""
    try:
        b0, m0 = _stat()
        w0 = time.perf_counter()
        time.sleep(seconds)
        b1, m1 = _stat()
    except (OSError, ValueError):
        return float("nan")
    wall = time.perf_counter() - w0
    return max(0.0, ((b1 - b0) - (m1 - m0)) / wall)


def choose_threads() -> int:
    """Set numba's thread count to the free cores (or ``PLM_NUM_THREADS``); return it."""
    top = numba.config.NUMBA_NUM_THREADS
    env = os.environ.get("PLM_NUM_THREADS")
    if env is not None:
        try:
            wanted = int(env)
        except ValueError:
            raise ValueError(f"PLM_NUM_THREADS must be an integer >= 1, got {env!r}") from None
        if wanted < 1:
            raise ValueError(f"PLM_NUM_THREADS must be an integer >= 1, got {env!r}")
        count = min(wanted, top)
    else:
        others = busy_cores()
        if others != others:  # NaN: cannot tell, keep numba's default
            return numba.get_num_threads()
        count = max(1, min(top, top - int(others + 1.0 - BUSY_FRACTION)))
    numba.set_num_threads(count)
    return count
