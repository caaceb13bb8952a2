"""Benchmark: MSTMM eigen search vs. scipy.linalg.eigh on the global formulation.

Model: a random 20-body tree of rigid bodies and hinges, closed by two extra hinges
(two loops), with one Euler-Bernoulli beam hanging from it.  Figures printed:

* wall time for all modes below 2 kHz (MSTMM search incl. its oracle and checks, the
  minimum of 3 runs), determinant evaluations per mode, and the full search for
  comparison,
* the cost of one determinant evaluation (sparse matrix and LU),
* ``scipy.linalg.eigh`` on the global M, K of the same model (beam as 24 FE elements),
  on one BLAS thread (a multi-threaded eigh on a loaded machine swung 10 ms - 3.7 s),
  the minimum of 20 runs,
* the ratio of the two in wall time and in CPU time (on a loaded machine the long
  search is preempted far more often than the short eigh, so the wall ratio is biased
  against the search; the CPU ratio is not) and the load average,
* the machine it ran on.

Run: ``python benchmarks/bench_eigen.py``.  Not a test: timings on shared machines are
noisy; compare the ratios printed in one run.
"""

from __future__ import annotations

import os
import platform
import time

import numpy as np
import scipy.linalg

from mstmm import Beam, Hinge, RigidBody, System
from mstmm.assembly import beam_segments_for
from mstmm.expanded import ExpandedMatrix
from mstmm.eigen import natural_frequencies
from mstmm.global_form import GlobalModel


def build(n_bodies=20, seed=7) -> System:
    rng = np.random.default_rng(seed)
    els = []
    for i in range(n_bodies):
        Q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        J = Q @ np.diag(rng.uniform(1.0, 2.0, 3)) @ Q.T
        els.append(RigidBody(i + 1, f"body {i + 1}", mass=rng.uniform(5, 50),
                             cm=rng.uniform(-1, 1, 3), inertia=J))
    hid = 100
    for i in range(n_bodies):
        parent = "ground" if i == 0 else int(rng.integers(1, i + 1))
        els.append(Hinge(hid, (i + 1, parent), at=rng.uniform(-1, 1, 3),
                         k=rng.uniform(1e6, 1e8, 3), kr=rng.uniform(1e5, 1e7, 3)))
        hid += 1
    for a, b in ((5, 17), (9, 20)):                      # two loops
        els.append(Hinge(hid, (a, b), at=rng.uniform(-1, 1, 3),
                         k=rng.uniform(1e6, 1e8, 3), kr=rng.uniform(1e5, 1e7, 3)))
        hid += 1
    start = np.array([0.0, 0.0, 1.5])
    els.append(Hinge(hid, (12, 300), at=start, k=[1e8] * 3, kr=[1e7] * 3))
    els.append(Beam(300, "beam", start=start, end=start + [0.0, 0.0, 0.6], E=2.1e11,
                    G=8.1e10, rho=7850, A=1.2e-3, Iy=2.5e-7, Iz=1.6e-7, J=3e-7))
    return System(tuple(els), name="bench tree")


CPU = {}


def _best(fn, repeat=3, key=None):
    """Minimum wall time of ``repeat`` runs (and the last result); the minimum CPU time
    of this process is kept in ``CPU[key]`` (a loaded machine preempts a 0.5 s search far
    more often than a 5 ms eigh, which inflates the wall-time ratio; CPU time is what
    each computation itself costs)."""
    best, cpu, out = np.inf, np.inf, None
    for _ in range(repeat):
        t, c = time.perf_counter(), time.process_time()
        out = fn()
        best = min(best, time.perf_counter() - t)
        cpu = min(cpu, time.process_time() - c)
    if key:
        CPU[key] = cpu
    return best, out


def main():
    system = build()
    print(f"machine: {platform.node()} {platform.machine()} {platform.processor() or ''} "
          f"cpus={os.cpu_count()} python={platform.python_version()} numpy={np.__version__} "
          f"scipy={scipy.__version__}")
    ex = ExpandedMatrix(system, segments=beam_segments_for(system, 2 * np.pi * 2000))
    print(f"model: {len(system.bodies)} bodies, {len(system.hinges)} hinges, "
          f"{len(system.topology.cuts)} cuts; sparse characteristic matrix {ex.n} x {ex.n}, "
          f"{ex.nnz} nonzeros")
    t_mstmm, res = _best(lambda: natural_frequencies(system, fmax_hz=2000.0), key="mstmm")
    print(f"MSTMM: {len(res)} modes below 2 kHz in {t_mstmm:.3f} s (min of 3; "
          f"{res.path}, verified={res.verified}, independent count {res.expected_count}), "
          f"{res.evaluations} determinant evaluations = {res.evaluations / len(res):.2f} "
          f"per mode (+{res.count_evaluations} complex for the argument count)")
    t_full, full = _best(lambda: natural_frequencies(system, fmax_hz=2000.0, seeded=False),
                         repeat=1)
    print(f"full search (the fallback): {t_full:.3f} s, {full.evaluations} evaluations; "
          f"max difference to the seeded roots "
          f"{np.max(np.abs(full.frequencies_hz - res.frequencies_hz) / res.frequencies_hz):.1e}")
    w = np.linspace(1.0, 2 * np.pi * 2000, 400)
    with single_threaded_ctx():
        t = time.perf_counter()
        ex.slogdet_many(w)
        t_eval = (time.perf_counter() - t) / w.size
    print(f"one determinant evaluation (build + sparse LU): {t_eval * 1e3:.3f} ms")
    gm = GlobalModel(system, beam_elements=24)
    with single_threaded_ctx():
        t_eigh, ev = _best(lambda: scipy.linalg.eigh(gm.K, gm.M, eigvals_only=True),
                           repeat=20, key="eigh")
    f_glob = np.sqrt(np.clip(ev, 0, None)) / (2 * np.pi)
    n_glob = int(np.sum(f_glob <= 2000.0))
    print(f"global formulation: n = {gm.M.shape[0]} dof, scipy.linalg.eigh (one BLAS "
          f"thread, min of 20) {t_eigh * 1e3:.2f} ms, {n_glob} modes below 2 kHz")
    f_m = res.frequencies_hz
    k = min(f_m.size, n_glob)
    print(f"max relative difference of the first {k} frequencies: "
          f"{np.max(np.abs(f_m[:k] - f_glob[:k]) / f_glob[:k]):.2e} (beam FE error included)")
    print(f"ratio MSTMM search / eigh: {t_mstmm / t_eigh:.0f}x wall, "
          f"{CPU['mstmm'] / CPU['eigh']:.0f}x CPU (search {CPU['mstmm']:.3f} s, eigh "
          f"{CPU['eigh'] * 1e3:.2f} ms of CPU)  (target <= 100x)")
    print(f"load average during the run: {os.getloadavg()[0]:.2f} on {os.cpu_count()} cpus")


def single_threaded_ctx():
    from threadpoolctl import threadpool_limits
    return threadpool_limits(limits=1, user_api="blas")


if __name__ == "__main__":
    main()
