"""Exploratory robustness run: many random spatial systems against the global M/K.

Systems as in issue 8 (mstmm.random_systems): 3-30 rigid bodies with full inertia
tensors, masses 5-200 kg, hinges with rotated frames, k 1e5-1e7 N/m, kr 1e4-1e6
N m/rad, random trees plus 0-3 loop-closing hinges, hinges to ground (so parts that meet
only at the ground occur), and one in ten free-floating.  Each is solved for all its
modes (band up to 1.1 x the highest) and compared with ``eigh`` on the global M/K.

Printed: how many were solved / refused / wrong, the worst relative frequency error,
the time per system (median, 95 %, max), the evaluations per mode, and the five slowest
systems timed again (minimum of 3 runs of ``natural_frequencies``, its own oracle
inside, as in the run).

Run: ``python benchmarks/explore_random.py [N] [SEED]`` (default 500, 2026).
"""

from __future__ import annotations

import platform
import sys
import time
import warnings

import numpy as np

from mstmm.eigen import natural_frequencies
from mstmm.global_form import GlobalModel
from mstmm.random_systems import random_system


def main(n_systems=500, seed=2026):
    rng = np.random.default_rng(seed)
    print(f"machine: {platform.machine()} python {platform.python_version()}; "
          f"{n_systems} systems, seed {seed}")
    times, evals, errs, paths, parts = [], [], [], {}, []
    refused, wrong = [], []
    cases = []
    for k in range(n_systems):
        n = int(rng.integers(3, 31))
        loops = int(rng.integers(0, 4))
        grounded = rng.random() > 0.1
        s_seed = int(rng.integers(0, 2 ** 31))
        try:
            s = random_system(s_seed, n, n_loops=loops, grounded=grounded)
            o = GlobalModel(s).frequencies_hz()
            o = o[o > 0]
            t = time.perf_counter()
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                r = natural_frequencies(s, 1.1 * o.max())
            dt = time.perf_counter() - t
        except Exception as exc:                      # a refusal is a finding
            refused.append((s_seed, n, loops, f"{type(exc).__name__}: {exc}"))
            continue
        f = r.frequencies_hz
        parts.append(len(s.topology.roots))
        paths[r.path] = paths.get(r.path, 0) + 1
        times.append(dt)
        cases.append((dt, s_seed, n, loops, grounded, f.size))
        if f.size != o.size or not r.verified:
            wrong.append((s_seed, n, loops, f"{f.size} modes, M/K {o.size}", r.notes[-1:]))
            continue
        e = float(np.max(np.abs(f - o) / o))
        errs.append(e)
        evals.append(r.evaluations / f.size)
        if e > 1e-8:
            wrong.append((s_seed, n, loops, f"error {e:.2e}"))
        if (k + 1) % 50 == 0:
            print(f"  {k + 1} done, worst error so far {max(errs):.2e}", flush=True)
    t = np.array(times)
    parts = np.array(parts)
    print(f"solved {len(times)}, refused {len(refused)}, wrong (missed/spurious/>1e-8) "
          f"{len(wrong)}; paths {paths}")
    print(f"systems with parts meeting only at the ground: {np.count_nonzero(parts > 1)}")
    print(f"worst relative error vs M/K {max(errs):.2e} (median {np.median(errs):.1e})")
    print(f"time per system: median {np.median(t):.3f} s, 95% {np.percentile(t, 95):.3f} s, "
          f"max {t.max():.3f} s; evaluations per mode: median {np.median(evals):.2f}, "
          f"max {max(evals):.2f}")
    for x in refused + wrong:
        print("  ", x)
    # a slow system on a shared machine may be the machine: time the slowest again
    print("slowest systems, timed again (minimum of 3 runs):")
    for dt, s_seed, n, loops, grounded, nm in sorted(cases, reverse=True)[:5]:
        s = random_system(s_seed, n, n_loops=loops, grounded=grounded)
        fmax = 1.1 * GlobalModel(s).frequencies_hz().max()
        best = np.inf
        for _ in range(3):
            t = time.perf_counter()
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                natural_frequencies(s, fmax)
            best = min(best, time.perf_counter() - t)
        print(f"  seed {s_seed}: {n} bodies, {loops} loops, grounded={grounded}, {nm} modes: "
              f"{dt:.3f} s in the run, {best:.3f} s again")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 500,
         int(sys.argv[2]) if len(sys.argv) > 2 else 2026)
