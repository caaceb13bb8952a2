"""Large models: the modes of long chains below a band edge, with time and memory.

A chain of ``n`` rigid bodies (mstmm.random_systems, ``chain=True``: every body hangs
from the previous one, the first from the ground) is solved for its modes below a band
edge that holds about 60 modes.  Printed per size: the number of modes, the wall time of
``natural_frequencies`` (oracle included) and of the oracle alone, determinant
evaluations per mode, the size of the sparse characteristic matrix, and the peak memory
(tracemalloc, Python allocations incl. numpy) of the solve.

Run: ``python benchmarks/bench_large.py [N ...]`` (default 100 300 1000).  Not a test.
"""

from __future__ import annotations

import platform
import resource
import sys
import time
import tracemalloc
import warnings

import numpy as np

from mstmm.eigen import natural_frequencies
from mstmm.expanded import ExpandedMatrix
from mstmm.global_form import GlobalModel
from mstmm.random_systems import random_system


def run(n: int, n_modes: int = 60):
    s = random_system(1000 + n, n, n_loops=0, chain=True)
    # the band edge: a little above the n_modes-th mode of a first, cheap look
    t = time.perf_counter()
    o = GlobalModel(s).frequencies_hz(fmax_hz=None)
    t_oracle_all = time.perf_counter() - t
    o = o[o > 0]
    fmax = float(np.sqrt(o[n_modes - 1] * o[n_modes])) if o.size > n_modes else 1.1 * o.max()
    tracemalloc.start()
    t = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = natural_frequencies(s, fmax)
    dt = time.perf_counter() - t
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    t = time.perf_counter()
    GlobalModel(s).frequencies_hz(fmax_hz=fmax * 1.05)
    t_oracle = time.perf_counter() - t
    want = o[o <= fmax]
    err = np.max(np.abs(res.frequencies_hz - want) / want) if len(res) == want.size else np.nan
    n_ex = ExpandedMatrix(s).n
    print(f"{n:5d} bodies: {len(res):3d} modes below {fmax:8.2f} Hz in {dt:7.2f} s "
          f"(oracle {t_oracle:6.2f} s; all {o.size} modes by the oracle {t_oracle_all:6.2f} s), "
          f"{res.evaluations / max(len(res), 1):.1f} evaluations/mode, matrix {n_ex} x {n_ex}, "
          f"peak {peak / 2**20:7.1f} MiB, {res.path}, verified={res.verified}, "
          f"max error vs all-mode oracle {err:.1e}", flush=True)


def main(sizes):
    print(f"machine: {platform.machine()} python {platform.python_version()}")
    for n in sizes:
        run(n)
    print(f"process max RSS {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MiB")


if __name__ == "__main__":
    main([int(x) for x in sys.argv[1:]] or [100, 300, 1000])
