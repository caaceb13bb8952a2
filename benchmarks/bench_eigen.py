"""Benchmark: MSTMM eigen search vs. scipy.linalg.eigh on the global formulation.

Model: a random 20-body tree of rigid bodies and hinges, closed by two extra hinges
(two loops), with one Euler-Bernoulli beam hanging from it.  Figures printed:

* wall time for all modes below 2 kHz (MSTMM search incl. verification),
* cost per frequency point of building and of factorising ``U_bar`` (batched),
* ``scipy.linalg.eigh`` on the global M, K of the same model (beam as 24 FE elements),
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
from mstmm.assembly import Assembler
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


def main():
    system = build()
    topo = system.topology
    print(f"machine: {platform.node()} {platform.machine()} {platform.processor() or ''} "
          f"cpus={os.cpu_count()} python={platform.python_version()} numpy={np.__version__} "
          f"scipy={scipy.__version__}")
    print(f"model: {len(system.bodies)} bodies, {len(system.hinges)} hinges, "
          f"{len(topo.cuts)} cuts, reduced U_bar {topo.n_rows} x {topo.n_unknowns}")
    t = time.perf_counter()
    res = natural_frequencies(system, fmax_hz=2000.0)
    t_mstmm = time.perf_counter() - t
    print(f"MSTMM: {len(res)} modes below 2 kHz in {t_mstmm:.3f} s "
          f"(verified={res.verified}, independent count {res.expected_count}, "
          f"grid {res.grid_points})")
    asm = Assembler(system)
    w = np.linspace(1.0, 2 * np.pi * 2000, 2048)
    t = time.perf_counter()
    U = asm.matrix(w)
    t_build = (time.perf_counter() - t) / w.size
    t = time.perf_counter()
    np.linalg.slogdet(U)
    t_lu = (time.perf_counter() - t) / w.size
    t = time.perf_counter()
    np.linalg.svd(U, compute_uv=False)
    t_svd = (time.perf_counter() - t) / w.size
    print(f"per frequency point (batched, 2048 points): build {t_build * 1e6:.1f} us, "
          f"LU/slogdet {t_lu * 1e6:.1f} us, SVD {t_svd * 1e6:.1f} us")
    t = time.perf_counter()
    gm = GlobalModel(system, beam_elements=24)
    t_asm = time.perf_counter() - t
    t = time.perf_counter()
    ev = scipy.linalg.eigh(gm.K, gm.M, eigvals_only=True)
    t_eigh = time.perf_counter() - t
    f_glob = np.sqrt(np.clip(ev, 0, None)) / (2 * np.pi)
    n_glob = int(np.sum(f_glob <= 2000.0))
    print(f"global formulation: n = {gm.M.shape[0]} dof, assembly {t_asm:.3f} s, "
          f"scipy.linalg.eigh {t_eigh * 1e3:.2f} ms, {n_glob} modes below 2 kHz")
    f_m = res.frequencies_hz
    k = min(f_m.size, n_glob)
    print(f"max relative difference of the first {k} frequencies: "
          f"{np.max(np.abs(f_m[:k] - f_glob[:k]) / f_glob[:k]):.2e} (beam FE error included)")
    print(f"ratio MSTMM search / eigh: {t_mstmm / t_eigh:.0f}x")


if __name__ == "__main__":
    main()
