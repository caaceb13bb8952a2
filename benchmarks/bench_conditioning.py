"""Conditioning study: is the sign of the characteristic determinant clean around every
root of deep trees?

For chains and random trees of 10, 30 and 100 rigid bodies (mstmm.random_systems), every
root found by the seeded search is probed at ``omega (1 +- d)`` for ``d`` from 1e-15 to
1e-6 (log-spaced, 4 per decade).  The *noise band* of a root is the largest ``d`` at
which the sign is wrong (the same on both sides, or inverted).  Printed per system: the
worst and median noise band, for the expanded matrix (the solver's formulation) and for
the condensed ``U_bar`` of eq. 15 (the earlier formulation), and the time per evaluation.

Run: ``python benchmarks/bench_conditioning.py [--quick]``.  Not a test.
"""

from __future__ import annotations

import argparse
import platform
import time
import warnings

import numpy as np

from mstmm.assembly import Assembler
from mstmm.eigen import RootFinder, natural_frequencies
from mstmm.global_form import GlobalModel
from mstmm.random_systems import random_system

TWO_PI = 2 * np.pi
D = np.geomspace(1e-15, 1e-6, 37)


def noise_band(sign_at, w) -> float:
    """Half the width of the region around root ``w`` in which the sign of det changes
    (relative): 0 for a single clean change (at the probes' resolution, 4 per decade from
    1e-15), ``inf`` if there is no change within +-1e-6."""
    t = np.concatenate([-D[::-1], D])
    sg = sign_at(w * (1 + t))
    ch = np.nonzero(sg[:-1] * sg[1:] < 0)[0]
    if ch.size % 2 == 0:
        return np.inf                     # no net sign change: the root is not resolved
    if ch.size == 1:
        return 0.0
    return float(0.5 * (t[ch[-1] + 1] - t[ch[0]]))


def condensed_signs(asm):
    def f(w):
        return np.sign(np.linalg.slogdet(asm.scaled_matrix(np.asarray(w)))[0])
    return f


def study(system, max_roots=40):
    o = GlobalModel(system).frequencies_hz()
    o = o[o > 0]
    fmax = 1.05 * o.max()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = natural_frequencies(system, fmax)
    roots = [r for r in res.roots if r.multiplicity % 2 == 1]
    pick = roots if len(roots) <= max_roots else \
        [roots[i] for i in np.linspace(0, len(roots) - 1, max_roots).astype(int)]
    finder = RootFinder(system, TWO_PI * fmax, wmin=1e-5 * TWO_PI * fmax)
    t = time.perf_counter()
    exp_bands = [noise_band(lambda x: finder.det_many(x)[0], r.omega) for r in pick]
    t_exp = (time.perf_counter() - t) / (len(pick) * 2 * D.size)
    asm = Assembler(system)
    asm.equilibrate(np.geomspace(1e-3 * TWO_PI * fmax, TWO_PI * fmax, 7))
    t = time.perf_counter()
    con_bands = [noise_band(condensed_signs(asm), r.omega) for r in pick]
    t_con = (time.perf_counter() - t) / (len(pick) * 2 * D.size)
    err = np.max(np.abs(res.frequencies_hz - o) / o) if len(res) == o.size else np.nan
    return dict(modes=len(res), verified=res.verified, err=err, exp=np.array(exp_bands),
                con=np.array(con_bands), t_exp=t_exp, t_con=t_con, n=finder.ex.n,
                n_con=asm.n)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="10 and 30 bodies only")
    args = ap.parse_args()
    print(f"machine: {platform.machine()} {platform.processor() or ''} "
          f"python {platform.python_version()}")
    print("noise band = half-width of the region around a root in which det changes sign "
          "(relative; 0: one clean change, probes 4 per decade from 1e-15; inf: no net "
          "change within +-1e-6)")
    print(f"{'system':28s} {'modes':>5s} {'vs M/K':>8s} | {'expanded: worst':>15s} "
          f"{'median':>8s} {'ms/eval':>7s} | {'condensed: worst':>16s} {'median':>8s} "
          f"{'ms/eval':>7s}")
    sizes = (10, 30) if args.quick else (10, 30, 100)
    for n in sizes:
        for chain in (True, False):
            s = random_system(100 + n, n, n_loops=0 if chain else 2, chain=chain)
            r = study(s)
            name = f"{'chain' if chain else 'tree+2 loops'} {n} bodies"
            print(f"{name:28s} {r['modes']:5d} {r['err']:8.1e} | {r['exp'].max():15.1e} "
                  f"{np.median(r['exp']):8.1e} {1e3 * r['t_exp']:7.2f} | "
                  f"{r['con'].max():16.1e} {np.median(r['con']):8.1e} "
                  f"{1e3 * r['t_con']:7.2f}", flush=True)


if __name__ == "__main__":
    main()
